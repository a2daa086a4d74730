"""The VC floor: its nodes are the multisine, the Hermite interpolant within its bound, the
same bits in any block, the rate the exact derivative, the class level per band."""

import numpy as np
import pytest

from cosim.core.ground import VC_CLASSES, VCFloor
from cosim.run.metrics import band_rms

EPS = np.finfo(float).eps


def _multisine(s, t):
    """The multisine itself, pose and rate x, y, z (``len(t) x 3``), without fade."""
    arg = s.w * np.asarray(t, float)[:, None, None] + s.phase           # (n, 3, m)
    return ((s.vamp[:, None] / s.w * np.sin(arg)).sum(axis=2),
            (s.vamp[:, None] * np.cos(arg)).sum(axis=2))


@pytest.mark.parametrize("span", [(-1.0, 3.0), (3600.0, 3600.5)])
def test_nodes_are_the_multisine(span):
    """At the nodes the signal is the multisine up to rounding. Both round the angle
    ``w t + phase`` (the nodes as ``w k D`` plus ``w t0 + phase``): at most a few ulp of
    ``max |w t|`` per sinusoid, so the tolerance is ``8 eps max|w t|`` times the sum of
    the amplitudes (plus 1e-14 of it for the sums of 80 terms)."""
    s = VCFloor("VC-B", 0.3, seed=5, fade_time=0.0)
    t = np.arange(*np.round(np.array(span) / s.NODE_STEP)) * s.NODE_STEP
    q, dq = s.block(t)
    Q, V = _multisine(s, t)
    rel = 8 * EPS * s.w.max() * np.abs(t).max() + 1e-14
    np.testing.assert_allclose(q[:, :3], Q, rtol=0, atol=rel * s._qamp.sum(axis=1).max())
    np.testing.assert_allclose(dq[:, :3], V, rtol=0, atol=rel * s.vamp.max() * s.w.size)
    np.testing.assert_array_equal(q[:, 3:], 0.0)
    np.testing.assert_array_equal(dq[:, 3:], 0.0)


def test_hermite_within_its_bound():
    """Between the nodes: within ``A (w D)^4 / 384`` (pose) and ``A w sqrt(3) (w D)^3 /
    216`` (rate) summed over the sinusoids (``hermite_bound``), plus rounding; and not far
    below it (the bound is the error's size: the top band carries it)."""
    s = VCFloor("VC-A", 0.3, seed=1, fade_time=0.0)
    t = np.sort(np.random.default_rng(0).uniform(0.0, 4.0, 200_000))
    q, dq = s.block(t)
    Q, V = _multisine(s, t)
    bq, bv = s.hermite_bound()
    eq, ev = np.abs(q[:, :3] - Q).max(axis=0), np.abs(dq[:, :3] - V).max(axis=0)
    assert np.all(eq <= bq + 1e-12 * s._qamp.sum(axis=1)), (eq, bq)
    assert np.all(ev <= bv + 1e-12 * s.vamp * s.w.size), (ev, bv)
    assert np.all(eq > 0.2 * bq) and np.all(ev > 0.2 * bv), (eq / bq, ev / bv)
    # the bound at 89 Hz (the top band's upper edge), per sinusoid, as the docs state it
    wd = 2 * np.pi * 10 ** 1.95 * s.NODE_STEP
    assert wd ** 4 / 384 == pytest.approx(1.6e-5, rel=0.03)
    assert np.sqrt(3) / 216 * wd ** 3 == pytest.approx(1.8e-4, rel=0.03)


def test_same_bits_in_any_block():
    """Times a master reaches, around the node blocks' edges, negative, far apart (the
    blocks used only), inside the fade: split at random into blocks, each value the bits
    of that time evaluated alone by another instance."""
    rng = np.random.default_rng(3)
    s, alone = VCFloor("VC-A", 0.3, seed=2), VCFloor("VC-A", 0.3, seed=2)
    edge = s.NODE_BLOCK * s.NODE_STEP
    t = np.concatenate([np.arange(4000) * 2.5e-4, edge * 3 + np.arange(-20, 20) * 1e-5,
                        [-0.3, -edge, 0.0, 1.0, 100.0, 3600.0],
                        rng.uniform(-1.0, 2000.0, 200)])
    cuts = np.sort(rng.choice(np.arange(1, t.size), 40, replace=False))
    parts = [s.block(b) for b in np.split(t, cuts)]
    q, dq = np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    for k, tk in enumerate(t):
        rq, rdq = alone(tk)
        assert q[k].tobytes() == rq.tobytes() and dq[k].tobytes() == rdq.tobytes(), tk
    assert np.all(q[t <= 0.0] == 0.0) and np.all(dq[t <= 0.0] == 0.0)   # before the fade


def test_rate_is_the_exact_derivative():
    """The rate is a quadratic on each interval: Simpson's rule over an interval gives the
    pose's increment exactly (up to rounding, 1e-12 of the increment's scale). Across the
    nodes the interpolant is C1: central differences of step 1e-7 s agree with the rate
    within ``h |q''| jump + h^2 |q'''|``, below 1e-6 of the rate's size."""
    s = VCFloor("VC-C", 0.3, seed=4, fade_time=0.0)
    D = s.NODE_STEP
    j = np.arange(2000, 2400)
    q0, v0 = s.block(j * D)
    qm, vm = s.block((j + 0.5) * D)
    q1, v1 = s.block((j + 1) * D)
    scale = s.vamp.max() * s.w.size * D
    np.testing.assert_allclose(q1 - q0, D / 6 * (v0 + 4 * vm + v1), rtol=0, atol=1e-12 * scale)
    h = 1e-7
    for t in (j[::37] * D).tolist() + [1.23456, 7.77]:
        qp, qn, dq = s(t + h)[0], s(t - h)[0], s(t)[1]
        np.testing.assert_allclose((qp - qn) / (2 * h), dq, rtol=0,
                                   atol=1e-6 * np.abs(dq).max())


def test_band_levels_per_band():
    """Each one-third-octave band of a 200 s record (fade-free, 1 kHz): the class level
    vertically and the fraction horizontally; the record's finite length (4 sinusoids
    a band, FFT leakage across the band edges) leaves up to 10 %."""
    s = VCFloor("VC-D", 0.5, seed=7, fade_time=0.0)
    t = np.arange(0, 200.0, 1e-3)
    _, dq = s.block(t)
    for axis, level in ((0, 0.5), (1, 0.5), (2, 1.0)):
        _, b = band_rms(t, dq[:, axis])
        np.testing.assert_allclose(b, level * VC_CLASSES["VC-D"], rtol=0.1)
