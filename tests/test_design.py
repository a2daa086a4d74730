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
from cosim.design.synthesis import certify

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


@pytest.mark.parametrize("name", ["noninteracting", "its"])
def test_lmi_design_certified(designed, spec, name):
    g = designed[name]
    c = g.certificate
    poles = np.array([complex(*p) for p in c["poles"]])
    assert poles.size == 18
    assert np.all(spec.region.contains(poles, tol=1e-6)), spec.region.margins(poles)
    # LMI bound at least the true norm and within 1 % (tightness of the analysis LMI)
    assert g.gamma_bound >= c["hinf"]
    assert g.gamma_bound <= 1.01 * c["hinf"]
    # the synthesis bound is a bound too, if a looser one
    assert c["gamma_synthesis"] >= c["hinf"]
    assert c["sampled_spectral_radius"] < 1.0
    assert c["certified"] is True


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


def test_poles_reported_match_eigenvalues(model, designed):
    for g in designed.values():
        eig = np.linalg.eigvals(closed_loop(model, g).A)
        rep = np.array([complex(*p) for p in g.certificate["poles"]])
        np.testing.assert_allclose(np.sort_complex(rep), np.sort_complex(eig), rtol=1e-9)


def test_noninteracting_decoupled_below_1e9(designed):
    c = designed["noninteracting"].certificate
    assert c["decoupling_r_to_Y"] < 1e-9
    assert c["decoupling_ground_to_Y_feedforward"] < 1e-9
    # without feedforward the springs still couple ground to the tilts (README "Theory")
    assert c["decoupling_ground_to_Y_no_feedforward"] > 0.1


def test_its_visibly_coupled(designed):
    c = designed["its"].certificate
    assert c["decoupling_r_to_Y"] > 1e-3
    assert c["decoupling_ground_to_Y_no_feedforward"] > 0.1


def test_paper_presets_stable_with_notes_figures(designed):
    """README "Theory": printed gains are stable; r->Y coupling ~0.5 % (32) and ~17 % (35)."""
    pn, pi = designed["paper-noninteracting"].certificate, designed["paper-its"].certificate
    for c in (pn, pi):
        assert c["stable"] and c["sampled_spectral_radius"] < 1.0
        assert np.isfinite(c["hinf"])
    assert 0.003 < pn["decoupling_r_to_Y"] < 0.007
    assert 0.14 < pi["decoupling_r_to_Y"] < 0.20
    assert designed["paper-noninteracting"].gamma_bound is None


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


def test_design_on_other_parameters():
    """Stiffness per spring is a parameter; the design follows it and stays decoupled."""
    from cosim import AvisParameters, design_all
    k = np.full((4, 3), 14180.0)
    k[0] *= 1.5
    model = AvisModel(AvisParameters(spring_stiffness=k, m=320.0))
    sets, _ = design_all(model)
    ni = sets[0].certificate
    assert ni["certified"] and ni["decoupling_r_to_Y"] < 1e-9
    assert ni["decoupling_ground_to_Y_feedforward"] < 1e-9


def test_objective_separates_designs(model, spec, designed):
    """The design channel ranks designs: the printed gains, and an LMI design detuned by
    a tighter pole region, score clearly worse than the default LMI design. (With the
    effort weighed at DC every design with integral action scored rho alike.)"""
    best = designed["noninteracting"].certificate["hinf"]
    assert designed["paper-noninteracting"].certificate["hinf"] > 1.5 * best
    detuned_spec = DesignSpec(region=PoleRegion(15.0, 400.0, 0.7))
    detuned = certify(model, design_noninteracting(model, detuned_spec), spec, strict=False)
    assert detuned.certificate["hinf"] > 1.2 * best
    # the ranking is the isolation's: the detuned set transmits more at 5 Hz on every axis
    from cosim.design.analysis import transmissibility
    T = [np.abs(np.diagonal(transmissibility(closed_loop(model, g), [5.0])[0]))
         for g in (designed["noninteracting"], detuned)]
    assert np.all(T[1] > T[0])


def test_decoupling_worst_case_is_the_peak(model, designed):
    """The reported worst case is the worst case to 1e-6: a 600-point grid alone misses
    the narrow resonance of the printed ITS gains (211.27 there, against 211.41)."""
    from cosim.design.closedloop import closed_loop, decoupling_ratio, freqresp, worst_decoupling
    cl = closed_loop(model, designed["paper-its"], feedforward=False)
    ss = cl.ground_ss()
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
    """Fast or tight regions design and certify without error: a loose or unfinished
    analysis LMI is a note, the norm stays the certified figure, and `certified`
    means every check passed."""
    from cosim.design.lmi import PoleRegion
    from cosim.design.synthesis import DesignSpec, design_all
    spec = DesignSpec(PoleRegion(alpha, omega_max, zeta_min))
    sets, _ = design_all(model, spec)
    for g in sets[:2]:
        c = g.certificate
        poles = np.array([complex(*p) for p in c["poles"]])
        assert np.all(spec.region.contains(poles, tol=1e-6)), (g.name, c["pole_region_margins"])
        if g.gamma_bound is not None:
            assert g.gamma_bound >= c["hinf"] * (1 - 1e-7)
        else:
            assert any("no LMI bound" in n for n in c["notes"])
        assert c["certified"] == (not c["failed_checks"])
    for g in sets[2:]:                 # the printed gains: honest about the region
        c = g.certificate
        outside = not c["in_pole_region"]
        assert outside == any("outside the region" in m for m in c["failed_checks"])
        assert c["certified"] == (not c["failed_checks"])
