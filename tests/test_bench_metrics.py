"""The bench's measurements against closed forms: steady-state sines, H1 spectra, settling
time, noise levels, rows that never disappear, requirements files and close matches."""

import numpy as np
import pytest

from cosim.apps.bench_checks import Rows, pose_text
from cosim.apps.bench_interface import BenchError, close_to
from cosim.apps.bench_requirements import load_requirements, noise_levels
from cosim.run.frequency import h1_estimate, steady_sine
from cosim.run.metrics import settling_time

H = 1e-3


def _t(T):
    return np.arange(int(round(T / H))) * H


def test_steady_sine_recovers_amplitudes_of_a_multisine():
    t = _t(6.0)
    y = 2e-3 * np.sin(2 * np.pi * t + 0.3) + 5e-4 * np.cos(2 * np.pi * 5 * t) + 1e-3
    est = steady_sine(t, y, [1.0, 5.0], window_s=2.0)
    np.testing.assert_allclose([e.amplitude for e in est], [2e-3, 5e-4], rtol=1e-10)
    assert all(e.settled and not e.below_noise and e.window_s == 2.0 for e in est)


def test_a_decaying_transient_is_not_settled():
    """A transient of 10 % at 1.9 Hz decaying at 0.5/s: after 4 s the two 2 s windows
    differ by far more than 0.02 dB, and the amplitude is off; after 30 s both are right
    to the tolerance."""
    def y(t):
        return np.sin(2 * np.pi * 2 * t) + 0.1 * np.exp(-0.5 * t) * np.sin(2 * np.pi * 1.9 * t)
    t = _t(8.0)
    [est] = steady_sine(t, y(t), [2.0], window_s=2.0, noisy=False)
    assert not est.settled and abs(est.change_dB) > 0.02
    t = _t(30.0)
    [est] = steady_sine(t, y(t), [2.0], window_s=2.0, noisy=False)
    assert est.settled and abs(20 * np.log10(est.amplitude)) < 0.02


def test_noise_gives_a_standard_error_and_a_floor():
    """White noise of sigma on n samples: the amplitude's standard error is
    sigma * sqrt(2 / n) (to the spread of a spectral estimate over 14 bins, 30 %); a
    sine far below it is flagged below the noise floor."""
    rng = np.random.default_rng(3)
    t = _t(8.0)
    sigma = 1e-3
    y = 1e-2 * np.sin(2 * np.pi * 5 * t) + sigma * rng.standard_normal(t.size)
    [est] = steady_sine(t, y, [5.0], window_s=4.0)
    assert est.stderr == pytest.approx(sigma * np.sqrt(2 / 4000), rel=0.3)
    assert est.settled and not est.below_noise
    assert est.amplitude == pytest.approx(1e-2, abs=4 * est.stderr)
    y = 1e-7 * np.sin(2 * np.pi * 5 * t) + sigma * rng.standard_normal(t.size)
    [est] = steady_sine(t, y, [5.0], window_s=4.0)
    assert est.below_noise


def test_steady_sine_needs_two_windows():
    with pytest.raises(ValueError, match="shorter than two windows of 2 s"):
        steady_sine(_t(3.0), np.zeros(3000), [1.0], window_s=2.0)


def test_h1_recovers_a_known_mimo_response_and_coherence():
    """Two independent inputs through known filters, white noise of variance 0.25 on
    the second output: H1 gives each filter's response (scipy.signal.freqz), the
    noise-free output to 1 % and coherence 1, the noisy one within five of its standard
    errors sqrt(0.25 / (2 n_avg)) and with coherence |h|^2 / (|h|^2 + 0.25)."""
    from scipy.signal import freqz, lfilter
    rng = np.random.default_rng(0)
    n, fs = 2 ** 16, 1000.0
    x = rng.standard_normal((n, 2))
    b1, a1 = [0.2], [1.0, -0.8]
    b2, a2 = [0.5, 0.5], [1.0]
    y = np.column_stack([lfilter(b1, a1, x[:, 0]) + lfilter(b2, a2, x[:, 1]),
                         lfilter(b2, a2, x[:, 0]) + 0.5 * rng.standard_normal(n)])
    f, Hm, coh, n_avg = h1_estimate(x, y, fs, 1024)
    assert n_avg == 2 * n // 1024 - 1
    _, h1 = freqz(b1, a1, worN=f, fs=fs)
    _, h2 = freqz(b2, a2, worN=f, fs=fs)
    band = f < 400
    np.testing.assert_allclose(Hm[band, 0, 0], h1[band], atol=0.01 * np.abs(h1).max())
    np.testing.assert_allclose(Hm[band, 0, 1], h2[band], atol=0.01)
    se = np.sqrt(0.25 / (2 * n_avg))
    np.testing.assert_allclose(Hm[band, 1, 0], h2[band], atol=5 * se)
    assert np.abs(Hm[band, 1, 1]).max() < 5 * se
    assert coh[band, 0].min() > 0.999
    # output 1: |h2|^2 over |h2|^2 + 0.25 (white noise of variance 0.25)
    expected = np.abs(h2) ** 2 / (np.abs(h2) ** 2 + 0.25)
    mid = (f > 10) & (f < 300)
    # the estimate's spread: sqrt(2) gamma (1 - gamma^2) / sqrt(n_avg), 0.022 here
    spread = np.sqrt(2 * expected[mid]) * (1 - expected[mid]) / np.sqrt(n_avg)
    assert np.all(np.abs(coh[mid, 1] - expected[mid]) <= 5 * spread)
    assert abs(np.mean(coh[mid, 1] - expected[mid])) < 0.01


def test_settling_time_closed_form():
    """x = 1 - exp(-t / tau) from t = 1: inside a 2 % band from tau ln 50."""
    t = _t(3.0)
    x = np.where(t >= 1.0, 1 - np.exp(-(t - 1.0) / 0.1), 0.0)
    ts = settling_time(t, x, 1.0, 0.02, 1.0, 2.0)
    assert ts == pytest.approx(0.1 * np.log(50), abs=H)
    assert settling_time(t, x, 1.0, 1e-9, 1.0, 2.0) == float("inf")
    assert settling_time(t, np.ones_like(t), 1.0, 0.02, 1.0, 2.0) == 0.0


def test_noise_levels_from_densities():
    """White noise of one-sided density S up to the Nyquist frequency 1/(2h): a standard
    deviation S sqrt(1 / (2h)) per sample."""
    req = load_requirements()
    lv = noise_levels(req, 2.5e-4)
    assert lv["sensor_noise_d"] == pytest.approx(1e-10 * np.sqrt(2000.0))
    assert lv["sensor_noise_s"] == pytest.approx(2e-9 * np.sqrt(2000.0))


def test_rows_never_disappear():
    rows = Rows("s")
    rows.declare("a", "first", "<= 1")
    rows.declare("b", "second", "<= 2")
    rows.judge("a", "0.5 m (x)", True)
    out = rows.close("diverged at t = 1 s")
    assert [(c.requirement, c.verdict, c.value) for c in out] == [
        ("first", "pass", "0.5 m (x)"), ("second", "n/a", "diverged at t = 1 s")]


def test_pose_text_states_unit_and_axis():
    P = np.zeros((3, 6))
    P[1, 4] = -2e-5
    assert pose_text(P) == (2e-5, "2e-05 rad (phi_y)")
    P[2, 0] = 3e-5
    assert pose_text(P)[1] == "3e-05 m (x)"


def test_requirements_realtime_and_checks(tmp_path):
    p = tmp_path / "r.toml"
    p.write_text("[realtime]\nmax_miss_fraction = 0.0\nmax_lateness_s = 0.001\n")
    req = load_requirements(p)
    assert req["realtime"] == {"max_miss_fraction": 0.0, "max_lateness_s": 0.001}
    p.write_text("[attenuation]\nfrequencies_hz = [1.0, 2.0]\nmin_dB = [10.0]\n")
    with pytest.raises(BenchError, match="frequencies_hz has 2 entries and min_dB 1"):
        load_requirements(p)
    p.write_text("[vc]\nseeds = 0\n")
    with pytest.raises(BenchError, match=r"\[vc\] seeds = 0; expected a whole number >= 1"):
        load_requirements(p)


def test_close_matches():
    assert close_to("force_cmd8", ["force_cmd_8", "force_cmd_1", "x_b"]) == \
        " (did you mean 'force_cmd_8'?)"
    assert close_to("zzz", ["force_cmd_8"]) == ""


def test_vc_verdict_only_when_the_seeds_agree():
    """The issue's seeds: 4.11, 3.41, 3.63 µm/s are all VC-D; against VC-C they pass,
    against VC-D too; 3.06 and 3.41 straddle VC-E (3.12): undecided, and a VC-E
    requirement is not judged; 20 and 30 µm/s both fail VC-C."""
    from cosim.apps.bench_scenarios import vc_verdict
    cls, text, ok = vc_verdict([4.11e-6, 3.41e-6, 3.63e-6], "VC-C")
    assert (cls, ok) == ("VC-D", True) and text.startswith("VC-D (worst band 4.11, 3.41, 3.63")
    assert vc_verdict([4.11e-6, 3.41e-6], "VC-D")[2] is True
    cls, text, ok = vc_verdict([3.06e-6, 3.41e-6], "VC-E")
    assert cls == "undecided" and ok is None and "VC-E / VC-D" in text
    assert "straddle VC-E" in text
    assert vc_verdict([3.06e-6, 3.41e-6], "VC-C")[1:] == (
        "undecided: VC-E / VC-D over seeds (worst band 3.06, 3.41 µm/s)", True)
    assert vc_verdict([20e-6, 30e-6], "VC-C")[2] is False
