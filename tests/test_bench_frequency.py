"""The bench's sine rows against an independent steady-state frequency response of the
sampled loop (scipy), and its broadband H1 curves against the same response."""

import json

import numpy as np
import pytest
from scipy.linalg import expm

from cosim.apps.bench import load_requirements, run_bench
from cosim.core.model import AvisModel

pytestmark = [pytest.mark.integration, pytest.mark.slow]

AXES = ("x", "y", "z", "phi_x", "phi_y", "phi_z")


def _plant_map(model, h):
    """``x+ = Phi x + Gf f + Gq q_b + Gv v_b`` for ``x = (q, dq)``: forces held, the ground
    ramped from its pose and rate at t_k (augmented matrix exponential, independent of the
    plant's own discretisation)."""
    A = np.array(model.A)
    Bf = np.array(model.Ba_state)
    Bq, Bv = np.array(model.Bg)[:, :6], np.array(model.Bg)[:, 6:]
    B = np.hstack([Bf, Bq, Bv])
    n, m = A.shape[0], B.shape[1]
    Z = np.zeros((n + m + 6, n + m + 6))
    Z[:n, :n], Z[:n, n:n + m], Z[:n, n + m:] = A, B, Bq
    Z[n + m:, n + 14:n + 20] = np.eye(6)          # s' = v_b: the ramp's q_b(tau) - q_b,k
    E = expm(Z * h)
    return E[:n, :n], E[:n, n:n + 8], E[:n, n + 8:n + 14], E[:n, n + 14:n + 20]


def sampled_response(model, gains, h, axis, f_hz, controlled=True):
    """|pose[axis] / ground[axis]| in steady state of the sampled loop: the controller
    reads the sensors at t_k and its force is applied from t_k+1 (one step of delay)."""
    Phi, Gf, Gq, Gv = _plant_map(model, h)
    i = AXES.index(axis)
    w = 2 * np.pi * f_hz
    g = np.zeros(12, complex)
    g[i], g[6 + i] = 1.0, 1j * w                   # q_b = e^{jwt}, v_b = jw e^{jwt}
    z = np.exp(1j * w * h)
    Gg = np.hstack([Gq, Gv])
    if not controlled:
        x = np.linalg.solve(z * np.eye(12) - Phi, Gg @ g)
        return abs(x[i])
    R = np.array(model.R)
    Rp = np.linalg.pinv(R)
    Bp = np.linalg.pinv(np.array(model.Ba))
    F, G, Kff = (np.array(gains[k]) for k in ("F", "G", "Kff"))
    if not gains["ground_feedforward"]:
        Kff = 0 * Kff
    C = np.zeros((12, 12))                         # the estimates R+ d, R+ s of (q, dq)
    C[:6, :6] = Rp @ R
    C[6:, 6:] = Rp @ R
    n = 12 + 8 + 6
    Acl = np.zeros((n, n))
    Acl[:12, :12], Acl[:12, 12:20] = Phi, Gf
    Acl[12:20, :12], Acl[12:20, 20:] = -Bp @ F @ C, Bp @ G
    Acl[20:, :12], Acl[20:, 20:] = -h * C[:6, :], np.eye(6)
    Bcl = np.zeros((n, 12))
    Bcl[:12], Bcl[12:20] = Gg, Bp @ Kff
    assert max(abs(np.linalg.eigvals(Acl))) < 1            # the loop is stable
    x = np.linalg.solve(z * np.eye(n) - Acl, Bcl @ g)
    return abs(x[i])


def test_reference_response_is_the_exact_steady_state():
    """The reference's passive map against a brute-force simulation of the same ramps."""
    from .reference import quad_step
    model = AvisModel()
    h = 1e-3
    Phi, Gf, Gq, Gv = _plant_map(model, h)
    rng = np.random.default_rng(1)
    x, f, qb, vb = (rng.standard_normal(k) for k in (12, 8, 6, 6))
    np.testing.assert_allclose(Phi @ x + Gf @ f + Gq @ qb + Gv @ vb,
                               quad_step(model, x, qb, vb, f, h), rtol=1e-9, atol=1e-14)


@pytest.fixture(scope="module", params=["NoninteractingController", "ItsController"])
def sine_bench(request, fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param)
    rep = run_bench(fmu_dir / f"{request.param}.fmu", fmu_dir, out, scenarios=["sine"],
                    faults=False, noise=False, progress=False)
    gains = json.loads((fmu_dir / "gains.json").read_text())
    key = "noninteracting" if request.param.startswith("Non") else "its"
    return rep, gains[key]


def test_sine_rows_agree_with_the_sampled_frequency_response(sine_bench):
    """Every attenuation row within 0.3 dB of the independent steady state (measured:
    within 0.01 dB), and the passive and controlled points within 0.1 dB."""
    rep, gains = sine_bench
    model = AvisModel()
    req = load_requirements()["attenuation"]
    rows = {c.requirement: c for c in rep.checks if c.scenario == "sine"}
    assert len(rows) == 1 + len(req["axes"]) * len(req["frequencies_hz"])
    for axis in req["axes"]:
        d = rep.sine[axis]
        assert d["freqs"] == req["frequencies_hz"]
        for k, f in enumerate(req["frequencies_hz"]):
            tp = sampled_response(model, gains, 2.5e-4, axis, f, controlled=False)
            tc = sampled_response(model, gains, 2.5e-4, axis, f)
            [row] = [c for name, c in rows.items() if f", {axis}, {f:g} Hz" in name]
            measured = float(row.value.split(" dB")[0])
            assert abs(measured - 20 * np.log10(tp / tc)) <= 0.3, (axis, f, row.value)
            assert abs(d["passive_dB"][k] - 20 * np.log10(tp)) <= 0.1
            assert abs(d["controlled_dB"][k] - 20 * np.log10(tc)) <= 0.1
    # the passive figures at 2 Hz (a 30 s run): x 18.19 dB, z 13.30 dB amplification
    assert rep.sine["x"]["passive_dB"][1] == pytest.approx(18.19, abs=0.02)
    assert rep.sine["z"]["passive_dB"][1] == pytest.approx(13.30, abs=0.02)


def test_broadband_curves_follow_the_sampled_frequency_response(fmu_dir, tmp_path):
    """The H1 curves of our noninteracting controller and of the passive table within
    1 dB of the independent response away from the passive resonance (the estimate's
    0.125 Hz resolution and 7 averages; measured within 0.7 dB), with coherence >= 0.9
    there; the curves cover 0.25-100 Hz on all six axes."""
    rep = run_bench(fmu_dir / "NoninteractingController.fmu", fmu_dir, tmp_path,
                    scenarios=["transmissibility"], faults=False, noise=False, progress=False)
    gains = json.loads((fmu_dir / "gains.json").read_text())["noninteracting"]
    model = AvisModel()
    curves = rep.transmissibility
    assert set(curves) - {"_meta"} == set(AXES)
    for axis in ("x", "z"):
        c = curves[axis]
        f = np.asarray(c["f"])
        assert f[0] == pytest.approx(0.25) and f[-1] == pytest.approx(100.0)
        for target in (1.0, 5.0, 10.0, 20.0):
            k = int(np.argmin(np.abs(f - target)))
            for key, controlled in (("controlled", True), ("passive", False)):
                ref = 20 * np.log10(sampled_response(model, gains, 2.5e-4, axis, f[k],
                                                     controlled))
                assert abs(c[f"{key}_dB"][k] - ref) <= 1.0, (axis, f[k], key)
                assert c[f"{key}_coherence"][k] >= 0.9
    assert (tmp_path / "bench_transmissibility.png").stat().st_size > 20_000
