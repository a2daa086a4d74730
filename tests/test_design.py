"""LMI designs and their independent certification."""

import numpy as np
import pytest

from cosim import (
    AvisModel,
    DesignError,
    DesignSpec,
    ParameterError,
    PoleRegion,
    SolverOptions,
    closed_loop,
    decoupling_structure,
    design_noninteracting,
    performance_channel,
    relative_degrees,
)
from cosim.design.closedloop import decoupling_ratio, freqresp
from cosim.design.synthesis import design_its

pytestmark = pytest.mark.slow


def test_relative_degrees_eq12(model):
    np.testing.assert_array_equal(relative_degrees(model.A, model.B, model.C), [2] * 6)
    # closed form on a chain of three integrators: degrees 3, 2, 1 for the three states
    A = np.diag([1.0, 1.0], k=1)
    B = np.array([[0.0], [0.0], [1.0]])
    np.testing.assert_array_equal(relative_degrees(A, B, np.eye(3)), [3, 2, 1])


def test_structure_matrices(model):
    st = decoupling_structure(model.A, model.B, model.C)
    np.testing.assert_allclose(st.Delta, np.linalg.inv(model.M), rtol=1e-15)
    np.testing.assert_allclose(st.A_star, (model.C @ model.A @ model.A), rtol=1e-15)
    # S_a = [C_1; C_1 A; ...] is a permutation of I_12 here: W is empty
    assert sorted(np.argmax(st.S_a, axis=1).tolist()) == list(range(12))
    np.testing.assert_array_equal(np.abs(st.S_a).sum(axis=1), 1.0)


def test_noninteracting_law_gives_decoupled_chains(model, designed):
    """With F of Eq. (18): C (A - B F)^2 = -F̄ S_a, i.e. ddY = -F̄ S_a X + Ḡ v."""
    g = designed["noninteracting"]
    st = decoupling_structure(model.A, model.B, model.C)
    Fbar = st.Fbar_from_F(g.F)
    Acl = model.A - model.B @ g.F
    np.testing.assert_allclose(model.C @ Acl @ Acl, -Fbar @ st.S_a,
                               atol=1e-9 * np.abs(Fbar).max())
    # F̄ and Ḡ are diagonal per output (Eq. 24)
    mask = np.zeros_like(Fbar, bool)
    for i, blk in enumerate(st.blocks):
        mask[i, blk] = True
    assert np.all(Fbar[~mask] == 0) or np.abs(Fbar[~mask]).max() < 1e-9 * np.abs(Fbar).max()
    Gbar = st.Delta @ g.G
    np.testing.assert_allclose(Gbar - np.diag(np.diag(Gbar)), 0, atol=1e-12 * Gbar.max())


def test_its_lmi_certified(designed, spec):
    g = designed["its"]
    c = g.certificate
    poles = np.array([complex(*p) for p in c["poles"]])
    assert poles.size == 18
    assert np.all(spec.region.contains(poles, tol=1e-6)), spec.region.margins(poles)
    # the disc fitted to the step stays inside the specification's
    assert c["design_region"]["omega_max"] <= spec.region.omega_max
    # LMI bound at least the true norm and within 1 % (tightness of the analysis LMI)
    assert g.gamma_bound >= c["hinf"]
    assert g.gamma_bound <= 1.01 * c["hinf"]
    # the synthesis bound is a bound too, if a looser one
    assert c["gamma_synthesis"] >= c["hinf"]
    assert c["sampled_spectral_radius"] < 1.0
    assert c["certified"] is True


def test_discrete_design_certified(model, designed, spec):
    """The noninteracting set is judged by the sampled loop it was designed for: its
    poles, from an independent python-control interconnection, decay at alpha and are
    damped at zeta_min (those that decay e-fold per step exempt); no LMI bound."""
    from tests.test_sampled import independent_loop
    g = designed["noninteracting"]
    c = g.certificate
    assert c["design_method"] == "discrete" and g.gamma_bound is None
    z = np.linalg.eigvals(independent_loop(model, g, spec.controller_step, 1).A)
    h = spec.controller_step
    assert np.abs(z).max() <= np.exp(-spec.region.alpha * h)
    slow = z[np.abs(z) > np.exp(-1.0)]
    s = np.log(slow.astype(complex)) / h
    damping = (-s.real / np.abs(s)).min()
    assert damping >= spec.region.zeta_min
    assert damping == pytest.approx(c["sampled_pole_region"]["damping"], rel=1e-6)
    assert c["in_sampled_pole_region"] and c["certified"] is True and c["failed_checks"] == []
    # the continuous loop is stable (the limit of small steps), not designed into the region
    assert c["stable"]


@pytest.mark.parametrize("name", ["noninteracting", "its", "paper-noninteracting", "paper-its"])
def test_hinf_against_frequency_sweep(model, spec, designed, name):
    """Independent of SLICOT: the peak singular value on a dense grid is a lower bound
    that comes within 0.5 % of the reported norm (the grid resolves the peak)."""
    g = designed[name]
    A, Bw, Cz = performance_channel(model, g, spec.effort_weight, spec.effort_corner)
    f = np.logspace(-3, 3.5, 4000)
    H = freqresp(A, Bw, Cz, freqs_hz=f)
    peak = np.linalg.svd(H, compute_uv=False).max()
    hinf = g.certificate["hinf"]
    assert peak <= hinf * (1 + 1e-9)
    assert peak >= 0.995 * hinf


@pytest.mark.parametrize("name", ["noninteracting", "its", "paper-noninteracting", "paper-its"])
def test_hinf_sampled_against_frequency_sweep(model, spec, designed, name):
    """The sampled channel's norm (ab13dd, discrete) against a dense sweep of
    ``C (zI - A)^-1 B`` on the unit circle up to the Nyquist frequency."""
    from cosim.design.certify import sampled_channel
    from cosim.design.sampled_response import sampled_system
    g = designed[name]
    h = spec.controller_step
    A, B, C = sampled_channel(sampled_system(model, g, h, feedforward=False), model,
                              spec.effort_weight, spec.effort_corner)
    z = np.exp(1j * np.pi * np.r_[np.geomspace(1e-7, 1e-2, 1500), np.linspace(0.01, 1, 2500)])
    H = C[None] @ np.linalg.solve(z[:, None, None] * np.eye(A.shape[0]) - A[None], B[None])
    peak = np.linalg.svd(H, compute_uv=False).max()
    hinf = g.certificate["hinf_sampled"]
    assert peak <= hinf * (1 + 1e-9)
    assert peak >= 0.995 * hinf


def test_poles_reported_match_eigenvalues(model, designed):
    for g in designed.values():
        eig = np.linalg.eigvals(closed_loop(model, g).A)
        rep = np.array([complex(*p) for p in g.certificate["poles"]])
        np.testing.assert_allclose(np.sort_complex(rep), np.sort_complex(eig), rtol=1e-9)


def test_noninteracting_decoupled_below_1e9(designed):
    c = designed["noninteracting"].certificate
    assert c["decoupling_r_to_Y"] < 1e-9
    assert c["decoupling_ground_to_Y_feedforward"] < 1e-9
    # without feedforward the springs still couple ground to the tilts (docs/theory.md)
    assert c["decoupling_ground_to_Y_no_feedforward"] > 0.1


def test_its_visibly_coupled(designed):
    c = designed["its"].certificate
    assert c["decoupling_r_to_Y"] > 1e-3
    assert c["decoupling_ground_to_Y_no_feedforward"] > 0.1


def _normalised_r_to_Y(model, g, freqs):
    """r -> Y of the continuous loop by python-control, rotations in metres at the radius
    of gyration sqrt(J/m) (computed here from the parameters)."""
    import control
    cl = closed_loop(model, g)
    p = model.params
    L = np.array([1.0, 1.0, 1.0, np.sqrt(p.Jxx / p.m), np.sqrt(p.Jyy / p.m),
                  np.sqrt(p.Jzz / p.m)])
    H = control.ss(cl.A, cl.Br, cl.Cy, 0)(2j * np.pi * np.asarray(freqs))   # (6, 6, nf)
    return np.moveaxis(H, -1, 0) * (L[:, None] / L[None, :])


def test_paper_presets_stable_with_notes_figures(model, designed):
    """The printed gains are stable; r -> Y cross-coupling, unit-normalised: about 0.13 %
    for (32) and 63 % for (35) (0.5 % and 17 % if rad and m are mixed, docs/design.md),
    checked against an independent dense sweep."""
    pn, pi = designed["paper-noninteracting"].certificate, designed["paper-its"].certificate
    for c in (pn, pi):
        assert c["stable"] and c["sampled_spectral_radius"] < 1.0
        assert np.isfinite(c["hinf"])
    f = np.logspace(-2, 3, 3000)
    for name, c, lo, hi in (("paper-noninteracting", pn, 0.0012, 0.0015),
                            ("paper-its", pi, 0.60, 0.66)):
        H = _normalised_r_to_Y(model, designed[name], f)
        assert decoupling_ratio(H)[0] <= c["decoupling_r_to_Y"] * (1 + 1e-9)
        assert decoupling_ratio(H)[0] >= c["decoupling_r_to_Y"] * (1 - 1e-3)
        assert lo < c["decoupling_r_to_Y"] < hi
    assert designed["paper-noninteracting"].gamma_bound is None


def test_decoupling_figures_do_not_depend_on_units(model, designed):
    """Rotations in mrad instead of rad scale the tilt rows and columns of H by 1000 and
    the lever arms by 1/1000: the normalised ratio is the same (closed form)."""
    from cosim.design.sampled_response import lever_arms, normalised
    H = _normalised_r_to_Y(model, designed["paper-its"], np.logspace(-1, 2, 50))
    L = lever_arms(model)
    raw = H * (L[None, None, :] / L[None, :, None])           # back to m and rad
    u = np.array([1, 1, 1, 1e3, 1e3, 1e3])                      # mrad
    raw_mrad = raw * (u[:, None] / u[None, :])
    a = decoupling_ratio(normalised(raw, L))[0]
    b = decoupling_ratio(normalised(raw_mrad, L / u))[0]
    np.testing.assert_allclose(a, b, rtol=1e-12)
    assert decoupling_ratio(raw)[0] != pytest.approx(decoupling_ratio(raw_mrad)[0], rel=0.1)


def test_decoupling_ratio_closed_form():
    H = np.zeros((2, 2, 2))
    H[:, 0, 0], H[:, 1, 1] = 1.0, 2.0
    H[0, 1, 0] = 0.1      # off-diagonal of column 0 at f0: 0.1 / 1
    H[1, 0, 1] = 0.5      # off-diagonal of column 1 at f1: 0.5 / 2
    assert decoupling_ratio(H) == (0.25, 1)


def test_design_error_reports_status(model):
    spec = DesignSpec(solver=SolverOptions(max_iters=2))
    with pytest.raises(DesignError, match=r"solver CLARABEL returned status '\w+', not "
                                          r"'optimal'; relax the pole region"):
        design_its(model, spec)


def test_infeasible_discrete_design_says_what_to_relax(model):
    """A decay no sampled loop reaches: the error names the axis, the step, the targets."""
    spec = DesignSpec(region=PoleRegion(alpha=3000.0, omega_max=4000.0),
                      controller_step=1e-3)
    with pytest.raises(DesignError, match=r"noninteracting chain x: no gains meet the "
                                          r"requirements at h = 0.001 s with 1 step\(s\) of "
                                          r"delay \(decay >= 3000 rad/s, damping >= 0.7, "
                                          r"delay margin 1 step and gain margin 0.5..2 up to "
                                          r"0.001 s, effort <= 8, a reference step of 0.001 "
                                          r"within 1000 N per actuator and 0.5 s\); relax "
                                          r"the pole region, raise the effort limit or the "
                                          r"reference force limit"):
        design_noninteracting(model, spec)


def test_bad_spec_rejected():
    with pytest.raises(ParameterError, match=r"PoleRegion.alpha must be positive, got -1"):
        PoleRegion(alpha=-1)
    with pytest.raises(ParameterError, match=r"omega_max \(10\) must exceed alpha \(15"):
        PoleRegion(omega_max=10)
    with pytest.raises(ParameterError, match=r"solver must be 'CLARABEL' or 'SCS', got 'MOSEK'"):
        SolverOptions(solver="MOSEK")
    with pytest.raises(ParameterError, match=r"effort_weight must be positive, got 0"):
        DesignSpec(effort_weight=0)
    with pytest.raises(ParameterError, match=r"delay_steps must be an integer >= 1 \(the "
                                             r"controller FMU has one step of computation "
                                             r"delay\), got 0"):
        DesignSpec(delay_steps=0)
    with pytest.raises(ParameterError, match=r"effort_limit must be positive, got -1"):
        DesignSpec(effort_limit=-1)
    with pytest.raises(ParameterError, match=r"isolation_band_hz must be \(low, high\)"):
        DesignSpec(isolation_band_hz=(10.0, 1.0))
    with pytest.raises(ParameterError, match=r"margin_decay must be in \[0, alpha = 15\)"):
        DesignSpec(margin_decay=20.0)
    with pytest.raises(ParameterError, match=r"reference_force_limit must be positive \(inf: "
                                             r"no limit\), got 0"):
        DesignSpec(reference_force_limit=0)
    with pytest.raises(ParameterError, match=r"reference_settling_time must be positive "
                                             r"\(inf: no limit\), got nan"):
        DesignSpec(reference_settling_time=float("nan"))
    with pytest.raises(ParameterError, match=r"reference_step must be positive, got inf"):
        DesignSpec(reference_step=float("inf"))


def test_design_on_other_parameters():
    """Stiffness per spring is a parameter; the design follows it and stays decoupled
    (the noninteracting design, certified as design_all certifies it; the ITS design of
    this coupled table is a 50 s LMI that adds nothing here)."""
    from cosim import AvisParameters
    from cosim.design.certify import certify
    k = np.full((4, 3), 14180.0)
    k[0] *= 1.5
    model = AvisModel(AvisParameters(spring_stiffness=k, m=320.0))
    ni = certify(model, design_noninteracting(model, DesignSpec()), DesignSpec()).certificate
    assert ni["certified"] and ni["decoupling_r_to_Y"] < 1e-9
    assert ni["decoupling_ground_to_Y_feedforward"] < 1e-9


def test_effort_limit_trades_force_for_isolation(model, spec, designed):
    """The discrete design's effort limit is a trade: half the limit gives a lower ideal-step
    peak force (monolithic loop of the FMUs' cores) and worse isolation at 5 Hz on every
    axis (sampled loop): more than 3 times the transmissibility on the tilts, which only
    the effort limit holds, and more than twice on the translations, where the
    positioning bound binds at both limits (7.2 dB, docs/design.md)."""
    from cosim.design.sampled_response import sampled_transmissibility
    from cosim.design.tradeoff import peak_force
    h = spec.controller_step
    tight = design_noninteracting(model, spec.replace(effort_limit=spec.effort_limit / 2))
    T = [np.abs(np.diagonal(sampled_transmissibility(model, g, h, [5.0])[0]))
         for g in (designed["noninteracting"], tight)]
    assert np.all(T[1] > 2 * T[0])
    assert np.all(T[1][3:] > 3 * T[0][3:])
    assert peak_force(model, tight, h, 0.0) < 0.6 * peak_force(model, designed["noninteracting"],
                                                               h, 0.0)


def test_decoupling_worst_case_is_the_peak(model, designed):
    """The reported worst case is the worst case to 1e-6: a 600-point grid alone misses
    the top of the narrow resonance of the printed ITS gains."""
    from cosim.design.closedloop import closed_loop, decoupling_ratio, freqresp, worst_decoupling
    from cosim.design.sampled_response import lever_arms
    cl = closed_loop(model, designed["paper-its"], feedforward=False)
    L = np.diag(lever_arms(model))
    Li = np.linalg.inv(L)
    A, B, C, D = cl.ground_ss()
    ss = (A, B @ Li, L @ C, L @ D @ Li)                 # unit-normalised (certify's)
    worst, f_worst = worst_decoupling(*ss)
    assert designed["paper-its"].certificate["decoupling_ground_to_Y_no_feedforward"] == worst
    coarse = decoupling_ratio(freqresp(*ss[:3], ss[3], freqs_hz=np.logspace(-2, 3, 600)))[0]
    assert worst > coarse * (1 + 1e-4)
    # an independent dense scan: nothing above the reported value, and the reported value
    # reached within 1e-6 around its frequency
    def scan(grid):
        H = np.concatenate([freqresp(*ss[:3], ss[3], freqs_hz=g)
                            for g in np.array_split(grid, 20)])
        mag = np.abs(H)
        off = mag.copy()
        off[:, np.arange(6), np.arange(6)] = 0
        return (off.max(axis=1) / np.diagonal(mag, axis1=1, axis2=2)).max()

    assert scan(np.logspace(-2, 3, 20_000)) <= worst * (1 + 1e-9)
    local = scan(f_worst * np.linspace(0.999, 1.001, 4001))
    assert worst * (1 - 1e-6) <= local <= worst * (1 + 1e-9)
    assert f_worst == pytest.approx(15.185, abs=5e-3)


@pytest.mark.slow
@pytest.mark.parametrize("alpha, omega_max, zeta_min", [(40.0, 800.0, 0.7),
                                                        (5.0, 400.0, 0.5),
                                                        (30.0, 1500.0, 0.8)])
def test_design_at_corners_of_the_pole_region(model, alpha, omega_max, zeta_min):
    """Fast or tight regions design and certify without error: the noninteracting set in
    its sampled region, the ITS in its continuous one; a loose or unfinished analysis LMI
    is a note, the norm stays the certified figure, and `certified` means every check
    passed."""
    from cosim.design.lmi import PoleRegion
    from cosim.design.synthesis import DesignSpec, design_all
    spec = DesignSpec(PoleRegion(alpha, omega_max, zeta_min))
    sets, _ = design_all(model, spec)
    ni, its = (g.certificate for g in sets[:2])
    assert ni["in_sampled_pole_region"]
    assert ni["sampled_pole_region"]["decay"] >= alpha
    assert ni["sampled_pole_region"]["damping"] >= zeta_min
    poles = np.array([complex(*p) for p in its["poles"]])
    assert np.all(spec.region.contains(poles, tol=1e-6)), its["pole_region_margins"]
    if sets[1].gamma_bound is not None:
        assert sets[1].gamma_bound >= its["hinf"] * (1 - 1e-7)
    else:
        assert any("no LMI bound" in n for n in its["notes"])
    for g in sets:
        c = g.certificate
        assert c["certified"] == (not c["failed_checks"])
    for g in sets[2:]:                 # the printed gains: honest about the region
        c = g.certificate
        outside = not c["in_pole_region"]
        assert outside == any("outside the region" in m for m in c["failed_checks"])
