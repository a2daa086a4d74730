"""The positioning bound of the discrete design, checked by python-control simulations.

The bench's positioning scenario steps the references one axis after the other, 1 s
apart, and judges the peak actuator force (``f = Ba⁺ U``) against 1000 N and the 2 %
settling time against 0.5 s. Here the loop is rebuilt without the design code: the
plant by ``control.c2d`` (zero-order hold: the plant FMU's exact step for held forces,
the ground at rest), the controller FMU's law ``U_k = -F X_k + G v_k``, ``v_k+1 = v_k + h
(r_k - Y_k)`` and one step of delay, interconnected and simulated by python-control.
"""

import control
import numpy as np
import pytest

from cosim.design.discrete_design import design_noninteracting_discrete
from cosim.design.spec import DesignSpec

pytestmark = pytest.mark.slow

STEP = 1e-3          # the bench's [settling] step [m or rad]
SPACING = 1.0        # its reference steps come 1 s apart
H = 2.5e-4


def _reference_to_force_and_pose(model, g, h):
    """``r -> [f; Y]``: actuator forces through ``Ba⁺`` and the pose, python-control."""
    names = [f"x{i}" for i in range(12)]
    plant = control.c2d(control.ss(model.A, model.B, np.eye(12), 0), h, method="zoh")
    plant = control.ss(plant.A, plant.B, plant.C, plant.D, dt=h,
                       inputs=[f"d{i}" for i in range(6)], outputs=names, name="plant")
    C = np.asarray(model.C)
    ctrl = control.ss(np.eye(6), np.hstack([-h * C, h * np.eye(6)]), g.G,
                      np.hstack([-g.F, np.zeros((6, 6))]), dt=h,
                      inputs=names + [f"r{i}" for i in range(6)],
                      outputs=[f"u{i}" for i in range(6)], name="ctrl")
    late = control.ss(np.zeros((6, 6)), np.eye(6), np.eye(6), 0, dt=h,
                      inputs=[f"u{i}" for i in range(6)], outputs=[f"d{i}" for i in range(6)],
                      name="late")
    act = control.ss([], [], [], np.asarray(model.Ba_pinv), dt=h,
                     inputs=[f"d{i}" for i in range(6)], outputs=[f"f{j}" for j in range(8)],
                     name="act")
    return control.interconnect([plant, ctrl, late, act], inplist=[f"r{i}" for i in range(6)],
                                outlist=[f"f{j}" for j in range(8)] + names[:6], dt=h)


def bench_sequence(model, g, h):
    """``(peak, settling)`` per axis for the bench's sequence of steps, from python-control:
    axis ``i`` steps by :data:`STEP` at ``i`` seconds (the earlier ones held); its peak is
    the largest ``|f_j|`` over its second, its settling the time from its step to the
    sample after the last one outside 2 % of the step (``inf``: outside at the end)."""
    loop = _reference_to_force_and_pose(model, g, h)
    n_win = int(round(SPACING / h))
    t = np.arange(6 * n_win) * h
    r = np.array([np.where(np.arange(t.size) >= i * n_win, STEP, 0.0) for i in range(6)])
    out = control.forced_response(loop, T=t, U=r).outputs
    f, y = np.abs(out[:8]), out[8:]
    peak, settling = np.empty(6), np.empty(6)
    for i in range(6):
        win = slice(i * n_win, (i + 1) * n_win)
        peak[i] = f[:, win].max()
        outside = np.flatnonzero(np.abs(y[i, win] - STEP) > 0.02 * STEP)
        settling[i] = (0.0 if outside.size == 0 else np.inf if outside[-1] == n_win - 1
                       else (outside[-1] + 1) * h)
    return peak, settling


def test_default_set_meets_the_bench_positioning_limits(model, designed, spec):
    """The default set (0.25 ms): every actuator stays within 1000 N and every axis settles
    within 0.5 s for the bench's 1 mm / 1 mrad steps; the bound binds (the peak is within
    1 % of the limit: the design trades the rest for isolation); the certificate's figures
    are these (to 1e-6: the same loop, computed by other code)."""
    g = designed["noninteracting"]
    peak, settling = bench_sequence(model, g, H)
    assert spec.reference_force_limit == 1000.0 and spec.reference_step == STEP
    assert peak.max() <= 1000.0, peak
    assert peak.max() >= 990.0, peak
    assert settling.max() <= 0.5, settling
    c = g.certificate
    np.testing.assert_allclose(c["reference_peak_force_per_axis"], peak, rtol=1e-6)
    np.testing.assert_allclose(c["reference_settling_time_per_axis"], settling,
                               atol=0.5 * H)
    assert c["certified"] is True


def test_without_the_bound_the_default_design_fails_the_bench(model):
    """The check can fail: the same design without the bound (the design before it) asks
    several times the limit of an actuator for a 1 mm step."""
    g = design_noninteracting_discrete(model, DesignSpec(reference_force_limit=np.inf,
                                                         reference_settling_time=np.inf))
    peak, _ = bench_sequence(model, g, H)
    assert peak.max() > 5000.0, peak


def test_a_smaller_limit_is_met(model):
    """``reference_force_limit`` is what the design meets: 500 N for the same steps (the
    loop is linear, so 500 N per 1 mm is 1000 N per 2 mm)."""
    spec = DesignSpec(reference_force_limit=500.0)
    g = design_noninteracting_discrete(model, spec)
    peak, settling = bench_sequence(model, g, H)
    assert 490.0 <= peak.max() <= 500.0, peak
    assert settling.max() <= spec.reference_settling_time
    g2 = design_noninteracting_discrete(model, DesignSpec(reference_force_limit=1000.0,
                                                          reference_step=2e-3))
    np.testing.assert_allclose(g2.F, g.F, rtol=1e-9)
    np.testing.assert_allclose(g2.G, g.G, rtol=1e-9)


def test_1ms_set_meets_the_bench_positioning_limits(model):
    """At 1 ms (``cosim design --controller-step 1e-3``) the bound holds too."""
    g = design_noninteracting_discrete(model, DesignSpec(controller_step=1e-3))
    peak, settling = bench_sequence(model, g, 1e-3)
    assert 990.0 <= peak.max() <= 1000.0, peak
    assert settling.max() <= 0.5, settling


def test_command_line_options(capsys):
    """``cosim design --reference-force-limit inf`` turns the bound off; 0 is refused with
    the option's name."""
    from cosim.cli import build_parser
    from cosim.cli.commands import _spec
    args = build_parser().parse_args(["design", "--out", "d", "--reference-force-limit", "inf",
                                      "--reference-step", "2e-3"])
    spec = _spec(args)
    assert spec.reference_force_limit == np.inf and spec.reference_step == 2e-3
    assert _spec(build_parser().parse_args(["design", "--out", "d"])) == DesignSpec()
    with pytest.raises(SystemExit):
        build_parser().parse_args(["design", "--out", "d", "--reference-force-limit", "0"])
    assert "argument --reference-force-limit: '0' is not a positive number or inf" in \
        capsys.readouterr().err
