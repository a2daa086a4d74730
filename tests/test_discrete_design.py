"""The delay-aware discrete design (issue 24), checked against independent computations.

Independent means: python-control interconnections of ``control.c2d`` plants, and
steady-state fits of runs of the monolithic loop of the FMUs' cores (the plant FMU's
exact steps, the controller FMU's law) with sine ground motion; not the design's own
matrices.
"""

import control
import numpy as np
import pytest

from cosim.core.ground import Sine
from cosim.core.monolithic import sampled_loop
from cosim.design.continuous import design_noninteracting_continuous
from cosim.design.discrete import Chain, chain_loop, chain_response
from cosim.design.discrete_design import design_noninteracting_discrete
from cosim.design.sampled_response import (
    lever_arms,
    sampled_freqresp,
    sampled_system,
    sampled_transmissibility,
)
from cosim.design.spec import DesignSpec
from tests.test_sampled import meets_targets_independently

pytestmark = pytest.mark.slow

AXES = ("x", "y", "z", "phi_x", "phi_y", "phi_z")


@pytest.fixture(scope="module")
def designed_1ms(model):
    return design_noninteracting_discrete(model, DesignSpec(controller_step=1e-3))


@pytest.fixture(scope="module")
def designed_1ms_unbounded(model):
    """The 1 ms set without the positioning bound (issue 24 predates it)."""
    return design_noninteracting_discrete(model, DesignSpec(
        controller_step=1e-3, reference_force_limit=np.inf, reference_settling_time=np.inf))


@pytest.fixture(scope="module")
def todays(model):
    """The first release's continuous design, the reference of issue 24."""
    return design_noninteracting_continuous(model, DesignSpec())


def sine_transmissibility(model, g, h, axis, f, delay=1, periods=2, settle=0.2):
    """``|q_b -> y|`` of every axis for a sine of the ground along ``axis``, from a run of
    the monolithic loop: least-squares fit of ``a sin + b cos + c`` over whole periods
    after ``settle`` seconds (the loops decay at >= 15 rad/s; the designs here at > 100)."""
    amp = np.zeros(6)
    amp[axis] = 1e-4
    freq = np.full(6, f)
    n_settle, n_fit = int(round(settle / h)), int(round(periods / f / h))
    t, pose, _, _ = sampled_loop(model, g, Sine(amp, freq), h, n_settle + n_fit)
    t, y = t[n_settle + 1:], pose[n_settle + 1:]
    w = 2 * np.pi * f
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    return np.hypot(coef[0], coef[1]) / amp[axis]


def _db(x):
    return 20 * np.log10(np.abs(x))


def test_chain_loop_is_the_axis_loop_of_python_control():
    """One axis: c2d of the spring-mass-damper, the controller and one step of delay,
    interconnected by python-control, has the chain loop's eigenvalues."""
    ch, h = Chain(288.0, 56720.0, 400.0), 1e-3
    gains = np.array([2.7e7, 1.16e5, 2.8e9])
    plant = control.c2d(control.ss([[0, 1], [-ch.k / ch.m, -ch.c / ch.m]], [[0], [1 / ch.m]],
                                   np.eye(2), 0), h, method="zoh")
    ctrl = control.ss([[1.0]], [[-h, 0.0]], [[gains[2]]], [[-gains[0], -gains[1]]], dt=h)
    delay = control.ss([[0.0]], [[1.0]], [[1.0]], 0, dt=h)
    loop = control.feedback(control.series(ctrl, delay, plant), np.eye(2), sign=+1)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(loop.A)),
                               np.sort_complex(np.linalg.eigvals(chain_loop(ch, h, gains, 1)[0])),
                               rtol=1e-9, atol=1e-12)


def test_chain_response_is_the_z_axis_of_the_full_loop(model, designed):
    """z has no cross terms: its chain and the full sampled loop's z-z entry agree."""
    g = designed["noninteracting"]
    c = g.certificate["design_chains"]["z"]
    ch = Chain(float(model.M[2, 2]), float(model.K[2, 2]), float(model.D[2, 2]))
    f = [1.0, 5.0, 50.0, 500.0]
    T, _ = chain_response(ch, 2.5e-4, [c["Fq"], c["Fv"], c["G"]], 1, f)
    H = sampled_transmissibility(model, g, 2.5e-4, f)
    np.testing.assert_allclose(T[0], H[:, 2, 2], rtol=1e-9)


@pytest.mark.parametrize("f", [2.0, 20.0])
def test_sampled_response_is_the_cosimulated_steady_state(model, designed_1ms, f):
    """The sampled loop's frequency response (certificates, tables) is the steady state of
    the FMUs' cores: a 1 ms run with the ground sine along x, every axis, to 1e-6 of the
    largest entry (the fit's residue of the transient is below that after 0.2 s)."""
    H = sampled_transmissibility(model, designed_1ms, 1e-3, [f])[0]
    sim = sine_transmissibility(model, designed_1ms, 1e-3, 0, f)
    np.testing.assert_allclose(sim, np.abs(H[:, 0]), atol=1e-6 * np.abs(H[:, 0]).max())


def test_design_at_1ms_from_the_command_line(model, tmp_path):
    """Issue 24: ``cosim design --controller-step 1e-3`` writes a certified noninteracting
    set (the options as the command line parses them; the trade-off grid left out)."""
    from cosim import load_gains
    from cosim.apps.workflow import run_design
    from cosim.cli import build_parser
    from cosim.cli.commands import _spec
    args = build_parser().parse_args(["design", "--controller-step", "1e-3", "--out",
                                      str(tmp_path)])
    run_design(tmp_path, _spec(args), tradeoff=False)
    c = load_gains(tmp_path / "gains.json")["noninteracting"].certificate
    assert c["certified"] is True and c["failed_checks"] == []
    assert c["controller_step"] == 1e-3 and c["controller_delay_steps"] == 1
    assert c["max_step"] >= 1e-3
    assert "Design time" in (tmp_path / "design.md").read_text()


def test_1ms_loop_tolerates_one_more_step_and_gains_half_to_double(model, designed_1ms):
    """Issue 24: at 1 ms, independently, stable with one extra step of delay and with
    every actuator gain x0.5 .. x2; and so at the certificate's max_step."""
    from cosim.design.certify import certify
    spec = DesignSpec(controller_step=1e-3)
    assert meets_targets_independently(model, designed_1ms, 1e-3, 1)
    g = certify(model, design_noninteracting_discrete(model, spec), spec)
    assert g.certificate["certified"]
    assert meets_targets_independently(model, g, g.certificate["max_step"], 1)


def test_1ms_isolation_within_3dB_of_todays_design(model, designed_1ms_unbounded,
                                                   designed_1ms, todays):
    """Issue 24: the 1 ms set's transmissibility (co-simulated steady state) at 1, 2 and
    5 Hz is no more than 3 dB above today's design sampled at 0.25 ms, on every axis,
    for the set designed as issue 24 asked, without the positioning bound. With the
    bench's bound (1000 N for a 1 mm step) the translations cannot meet it at 1 ms: the
    bounded set is 1.5 / 2.1 / 3.1 dB short at 5 Hz on x / y / z (z also 0.4 and 1.0 dB
    at 1 and 2 Hz: the first release isolates z better than x), measured here so that
    the figures in docs/design.md stay true; the tilts still meet it."""
    f = [1.0, 2.0, 5.0]
    ref = _db(np.diagonal(sampled_transmissibility(model, todays, 2.5e-4, f), axis1=1,
                          axis2=2))
    for axis in range(6):
        new = [_db(sine_transmissibility(model, designed_1ms_unbounded, 1e-3, axis, fi)[axis])
               for fi in f]
        assert np.all(np.array(new) <= ref[:, axis] + 3.0), (AXES[axis], new, ref[:, axis])
    bounded = _db(np.diagonal(sampled_transmissibility(model, designed_1ms, 1e-3, f),
                              axis1=1, axis2=2))
    short = bounded - (ref + 3.0)
    assert np.all(short[:, 3:] <= 0.0), short
    np.testing.assert_allclose(short[2, :3], [1.50, 2.07, 3.12], atol=0.05)


def test_default_design_isolates_x_y_as_z(model, designed):
    """Issue 24: x and y within 0.5 dB of z at 1, 2, 5 and 10 Hz (co-simulated steady
    state, 0.25 ms): each axis is optimised on its own, and x, y, z have the same mass,
    stiffness and damping."""
    g = designed["noninteracting"]
    for f in (1.0, 2.0, 5.0, 10.0):
        T = [_db(sine_transmissibility(model, g, 2.5e-4, axis, f, periods=1)[axis])
             for axis in range(3)]
        assert abs(T[0] - T[2]) <= 0.5 and abs(T[1] - T[2]) <= 0.5, (f, T)


def test_default_design_at_least_as_good_as_todays(model, designed, todays):
    """Issue 24: at 0.25 ms the new set isolates at least as well as today's on every axis
    at 1-10 Hz (both sampled at 0.25 ms)."""
    f = [1.0, 2.0, 5.0, 10.0]
    new, old = (np.abs(np.diagonal(sampled_transmissibility(model, g, 2.5e-4, f), axis1=1,
                                   axis2=2)) for g in (designed["noninteracting"], todays))
    assert np.all(new <= old), _db(new) - _db(old)


def _independent_r_to_Y(model, g, h, delay=1):
    """r -> Y of the sampled loop by python-control: c2d plant, controller, delays."""
    names = [f"x{i}" for i in range(12)]
    plant = control.c2d(control.ss(model.A, model.B, np.eye(12), 0), h, method="zoh")
    plant = control.ss(plant.A, plant.B, plant.C, plant.D, dt=h, inputs=[f"d{i}" for i in
                       range(6)], outputs=names, name="plant")
    C = np.asarray(model.C)
    ctrl = control.ss(np.eye(6), np.hstack([-h * C, h * np.eye(6)]), g.G,
                      np.hstack([-g.F, np.zeros((6, 6))]), dt=h,
                      inputs=names + [f"r{i}" for i in range(6)],
                      outputs=[f"u{i}" for i in range(6)], name="ctrl")
    n = 6 * delay
    A = np.eye(n, k=-6)
    B = np.vstack([np.eye(6), np.zeros((n - 6, 6))])
    Cd = np.hstack([np.zeros((6, n - 6)), np.eye(6)])
    buf = control.ss(A, B, Cd, 0, dt=h, inputs=[f"u{i}" for i in range(6)],
                     outputs=[f"d{i}" for i in range(6)], name="buf")
    return control.interconnect([plant, ctrl, buf], inplist=[f"r{i}" for i in range(6)],
                                outlist=names[:6], dt=h)


@pytest.mark.parametrize("h", [1e-3, 2.5e-4])
def test_sampled_r_to_Y_decoupled_below_one_percent(model, designed, designed_1ms, h):
    """Issue 24: r -> Y cross-coupling of the sampled loop at most 1 % up to 100 Hz,
    unit-normalised (rotations times the radius of gyration), from python-control; the
    certificate's figure is that worst case (it refines the peak: at or above the grid's,
    within 0.1 %)."""
    from cosim.design.certify import certify
    g = designed["noninteracting"] if h == 2.5e-4 else designed_1ms
    if h == 1e-3:
        g = certify(model, g, DesignSpec(controller_step=1e-3))
    f = np.geomspace(0.01, 100.0, 1500)
    loop = _independent_r_to_Y(model, g, h)
    # evaluated by a plain solve: python-control's own evaluation (SLICOT tb05ad) loses
    # the small entries of this badly scaled loop (gains of 1e10 against steps of 1e-10)
    z = np.exp(2j * np.pi * f * h)
    H = loop.C[None] @ np.linalg.solve(z[:, None, None] * np.eye(loop.nstates) - loop.A[None],
                                       np.broadcast_to(loop.B, (f.size,) + loop.B.shape)) \
        + loop.D[None]
    p = model.params
    L = np.array([1, 1, 1, np.sqrt(p.Jxx / p.m), np.sqrt(p.Jyy / p.m), np.sqrt(p.Jzz / p.m)])
    Hn = np.abs(H) * (L[:, None] / L[None, :])
    diag = np.diagonal(Hn, axis1=1, axis2=2)
    off = Hn.copy()
    off[:, np.arange(6), np.arange(6)] = 0
    worst = (off.max(axis=1) / diag).max()
    cert = g.certificate["decoupling_r_to_Y_sampled_below_100Hz"]
    assert worst <= 0.01
    assert worst * (1 - 1e-9) <= cert <= worst * 1.001
    # and reported up to the Nyquist frequency
    assert g.certificate["decoupling_r_to_Y_sampled_at_hz"] <= 0.5 / h * (1 + 1e-9)
    assert g.certificate["decoupling_r_to_Y_sampled"] >= cert


def test_ground_feedforward_one_step_late_in_the_sampled_loop(model, designed):
    """The continuous loop is decoupled from the ground by the feedforward exactly; the
    sampled loop, whose feedforward acts one step late, is not: its figure is reported
    next to the continuous one, larger, and is the co-simulated steady state's (x_b ->
    phi_y at 5 Hz, normalised, to 1e-6 of the diagonal)."""
    g = designed["noninteracting"]
    c = g.certificate
    assert c["decoupling_ground_to_Y_feedforward"] < 1e-9
    assert c["decoupling_ground_to_Y_feedforward_sampled_below_100Hz"] > 1e-3
    L = lever_arms(model)
    sim = sine_transmissibility(model, g, 2.5e-4, 0, 5.0, periods=3)
    H = sampled_transmissibility(model, g, 2.5e-4, [5.0])[0]
    np.testing.assert_allclose(sim[4] * L[4], np.abs(H[4, 0]) * L[4], atol=1e-6 * abs(H[0, 0]))


def test_peak_force_within_the_effort_limit(model, designed, spec):
    """The effort limit holds in the loop as co-simulated: after an ideal 0.01 m step of
    the x and z ground, the generalised force of that axis (Ba f from the monolithic
    loop's actuator forces) peaks at most 0.5 % above effort_limit K_ii 0.01 (the chains
    meet it exactly; the cross terms cancelled one step late add the rest)."""
    from cosim.core.ground import Steps
    g = designed["noninteracting"]
    Ba = np.asarray(model.Ba)
    for axis in (0, 2):
        amp = np.zeros(6)
        amp[axis] = 0.01
        _, _, _, f = sampled_loop(model, g, Steps(time=(0.01,) * 6, amplitude=amp), 2.5e-4,
                                  400)
        U = f @ Ba.T
        limit = spec.effort_limit * model.K[axis, axis] * 0.01
        assert np.abs(U[:, axis]).max() <= 1.005 * limit
        assert np.abs(U[:, axis]).max() >= 0.9 * limit           # the limit is what binds


def test_latency_of_two_steps(model):
    """--delay-steps 2: designed and certified for two steps, and independently stable with
    three and with gains x0.5 .. x2 at two."""
    from cosim.design.certify import certify
    spec = DesignSpec(delay_steps=2)
    g = certify(model, design_noninteracting_discrete(model, spec), spec)
    assert g.certificate["certified"] and g.certificate["controller_delay_steps"] == 2
    assert meets_targets_independently(model, g, 2.5e-4, 2)


def test_its_disc_fitted_to_a_1ms_step(model):
    """The ITS (continuous LMI) at 1 ms: its disc is narrowed until the sampled loop meets
    the targets, and the result is certified."""
    from cosim.design.certify import certify
    from cosim.design.continuous import design_its
    spec = DesignSpec(controller_step=1e-3)
    g = certify(model, design_its(model, spec), spec)
    assert g.certificate["design_region"]["omega_max"] < spec.region.omega_max
    assert g.certificate["certified"]
    assert meets_targets_independently(model, g, 1e-3, 1)


def test_tradeoff_grid_files(model, tmp_path):
    """The rate x latency table: one row per rate and latency, each row's isolation the
    sampled loop's of a design at that rate, written as Markdown and CSV."""
    from cosim.design.tradeoff_grid import grid_markdown, tradeoff_grid, write_grid_csv
    rows = tradeoff_grid(model, DesignSpec(), rates=(1000.0, 4000.0), delays=(1, 2))
    assert [(r.rate_hz, r.delay) for r in rows] == [(1000.0, 1), (4000.0, 1), (1000.0, 2),
                                                      (4000.0, 2)]
    assert all(r.error is None and r.targets_met for r in rows)
    g = design_noninteracting_discrete(model, DesignSpec(controller_step=1e-3))
    T = _db(np.diagonal(sampled_freqresp(sampled_system(model, g, 1e-3), [1.0, 2.0, 5.0,
                                                                         10.0]),
                        axis1=1, axis2=2))
    np.testing.assert_allclose(rows[0].T_dB, T, atol=1e-9)
    assert rows[2].T_dB[0, 0] > rows[0].T_dB[0, 0]            # more latency, less isolation
    text = "\n".join(grid_markdown(rows))
    assert text.count("\n| ") == 5                           # header and four rows
    csv = write_grid_csv(rows, tmp_path / "t.csv").read_text().splitlines()
    assert len(csv) == 5 and csv[0].startswith("rate_hz,delay_steps,T_x_1Hz_dB")


@pytest.mark.parametrize("h", [1e-4, 5e-4, 2e-3])
def test_certified_across_the_step_range(model, h):
    """Issue 24: certified at every step from 0.1 to 2 ms (the ends and one between; 1 and
    0.25 ms above), and independently stable with one more step and gains x0.5 .. x2."""
    from cosim.design.certify import certify
    spec = DesignSpec(controller_step=h)
    g = certify(model, design_noninteracting_discrete(model, spec), spec)
    c = g.certificate
    assert c["certified"] and c["failed_checks"] == [], c["failed_checks"]
    assert c["max_step"] >= max(h, spec.max_step_target)
    assert meets_targets_independently(model, g, h, 1)
