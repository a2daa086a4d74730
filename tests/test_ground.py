"""Ground-motion signals: exact derivatives, closed forms, the VC level, table errors."""

import numpy as np
import pytest

from cosim import ParameterError
from cosim.core.ground import (
    VC_CLASSES,
    Chirp,
    Sine,
    Steps,
    Table,
    VCFloor,
    make_ground_signal,
    step_schedule,
    third_octave_bands,
)


def _fd_check(sig, times, h=1e-7, rtol=1e-6):
    """Central differences of the pose against the reported rate.

    Error O(h^2 |q'''|); with h = 1e-7 s and the signals here far below 1e-6 relative.
    """
    for t in times:
        qp, _ = sig(t + h)
        qm, _ = sig(t - h)
        _, dq = sig(t)
        scale = max(np.abs(dq).max(), 1e-12)
        np.testing.assert_allclose((qp - qm) / (2 * h), dq, rtol=0, atol=rtol * scale)


def test_rates_are_exact_derivatives():
    _fd_check(Steps(rise_time=0.02), [1.005, 1.01, 2.013, 6.0199])
    _fd_check(Sine(np.full(6, 1e-3), np.arange(1.0, 7.0), np.linspace(0, 1, 6)), [0.1, 0.77])
    _fd_check(Chirp(np.full(6, 1e-3), 1.0, 50.0, 2.0), [0.3, 1.7, 2.5])
    _fd_check(VCFloor("VC-A", 0.3, 1), [0.2, 0.5, 3.3])


def test_steps_closed_form():
    q, dq = Steps(rise_time=0.02)(1.01)
    assert q[0] == pytest.approx(0.005, rel=1e-12)
    assert dq[0] == pytest.approx(0.01 * np.pi / 0.04, rel=1e-12)
    q, dq = Steps()(3.0)                           # ideal: on at its time, rate zero
    np.testing.assert_array_equal(q, [0.01, 0.01, 0.01, 0, 0, 0])
    np.testing.assert_array_equal(dq, 0.0)
    q, _ = Steps()(3.0 - 1e-12)                    # within the step-time tolerance
    assert q[2] == 0.01
    t = np.linspace(0, 7, 71)
    qs, _ = step_schedule(t, rise_time=0.02)
    np.testing.assert_allclose(qs[-1], 0.01)


def test_chirp_frequency_law():
    """Phase 2 pi (f0 t + (f1 - f0) t^2 / 2T), then f1; closed forms at two times."""
    c = Chirp(np.ones(6), 1.0, 11.0, 10.0)
    q, dq = c(5.0)                     # phase 35 pi, instantaneous frequency 6 Hz
    np.testing.assert_allclose(q, 0.0, atol=1e-12)
    np.testing.assert_allclose(dq, -2 * np.pi * 6.0, rtol=1e-12)
    q, dq = c(12.0)                    # phase 164 pi, frequency held at 11 Hz
    np.testing.assert_allclose(q, 0.0, atol=1e-12)
    np.testing.assert_allclose(dq, 2 * np.pi * 11.0, rtol=1e-12)


def test_vc_band_levels():
    """Band RMS velocity equals the class level (vertical) and the fraction (horizontal)."""
    sig = VCFloor("VC-B", horizontal_fraction=0.25, seed=2, fade_time=0.0)
    t = np.arange(0, 200.0, 1e-3)
    v = np.array([sig(tk)[1] for tk in t[::10]])             # 20 kHz would be overkill
    fc, lo, hi = third_octave_bands()
    assert fc.size == 20 and fc[0] == pytest.approx(1.0) and fc[-1] == pytest.approx(79.43, 1e-3)
    # total RMS over all bands: sqrt(20) x class level, within the finite-record error
    rms = np.sqrt(np.mean(v ** 2, axis=0))
    assert rms[2] == pytest.approx(np.sqrt(20) * VC_CLASSES["VC-B"], rel=0.05)
    assert rms[0] == pytest.approx(0.25 * rms[2], rel=0.1)
    assert np.all(v[:, 3:] == 0)


def test_vc_deterministic_by_seed():
    a, b, c = VCFloor(seed=1), VCFloor(seed=1), VCFloor(seed=2)
    np.testing.assert_array_equal(a(1.3)[0], b(1.3)[0])
    assert not np.array_equal(a(1.3)[0], c(1.3)[0])


def test_table_interpolation(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("time,x_b,omega_zb\n0,0,0\n0.5,0.001,0.2\n1.5,-0.001,0.2\n")
    tab = Table(p)
    q, dq = tab(1.0)
    assert q[0] == pytest.approx(0.0, abs=1e-18) and dq[0] == pytest.approx(-0.002)
    assert dq[5] == pytest.approx(0.2) and q[5] == pytest.approx(0.05 + 0.1)
    q, dq = tab(5.0)                                # held after the end
    assert q[0] == -0.001 and dq[0] == 0.0


@pytest.mark.parametrize("content, match", [
    ("t,x_b\n0,1\n", r"must start with a header row holding 'time'"),
    ("time,x_b,foo\n0,1,2\n1,2,3\n", r"unknown column\(s\) \['foo'\]"),
    ("time,x_b\n0,1\n1,abc\n", r"holds a non-numeric value"),
    ("time,x_b\n0,1\n", r"needs at least two rows"),
    ("time,x_b\n0,1\n0,2\n", r"time must increase strictly"),
    ("time,x_b\n0,nan\n1,2\n", r"holds NaN or Inf"),
])
def test_table_errors(tmp_path, content, match):
    p = tmp_path / "bad.csv"
    p.write_text(content)
    with pytest.raises(ParameterError, match=match):
        Table(p)


def test_table_unreadable():
    with pytest.raises(ParameterError, match=r"table_file '/no/such.csv' cannot be read"):
        Table("/no/such.csv")


def test_bad_mode_and_parameters():
    with pytest.raises(ParameterError, match=r"mode must be one of .*got 'wind'"):
        make_ground_signal("wind")
    with pytest.raises(ParameterError, match=r"rise_time must be >= 0 s, got -1"):
        Steps(rise_time=-1)
    with pytest.raises(ParameterError, match=r"vc_class must be one of"):
        VCFloor("VC-H")
    with pytest.raises(ParameterError, match=r"frequency must be >= 0"):
        Sine(np.ones(6), -np.ones(6))


def test_table_rate_is_right_continuous_within_the_step_tolerance(tmp_path):
    """The rate jumps at a knot; a master's t_k + h lands on it give or take the last bits,
    so a knot within STEP_TIME_TOL counts as reached (as an ideal step does): every master
    hands the plant the segment that follows, the first knot included."""
    from cosim.core.ground import STEP_TIME_TOL
    p = tmp_path / "m.csv"
    p.write_text("time,x_b\n0,0\n0.26,0.26\n0.52,0\n")
    tab = Table(p)
    for t in (0.0, 0.0 - 0.5 * STEP_TIME_TOL):
        np.testing.assert_allclose(tab(t)[1][0], 1.0, rtol=1e-15)
    for t in (0.26 - 0.5 * STEP_TIME_TOL, 0.26, 0.26 + 1e-12):
        np.testing.assert_allclose(tab(t)[1][0], -1.0, rtol=1e-15)
        np.testing.assert_allclose(tab(t)[0][0], 0.26 - (t - 0.26), rtol=1e-12)
    assert tab(0.26 - 2 * STEP_TIME_TOL)[1][0] == 1.0          # outside the tolerance
    assert tab(0.52 - 0.5 * STEP_TIME_TOL)[1][0] == 0.0        # the end is held
