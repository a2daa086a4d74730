"""The streams the native steps read hold the numbers of the per-point generators, bit for bit."""

import numpy as np

from cosim.core.faults import NoiseStream
from cosim.core.ground import (
    STEP_TIME_TOL,
    Chirp,
    Sine,
    Steps,
    VCFloor,
    coming_times,
)
from cosim.core.ground_base import raised_cosine

# --- the signals as they were evaluated one point at a time (the reference) --------------


def _sine(s, t):
    w = 2 * np.pi * s.f
    arg = w * t + s.phase
    return s.A * np.sin(arg), s.A * w * np.cos(arg)


def _chirp(s, t):
    k = (s.f1 - s.f0) / s.T
    tc = min(t, s.T)
    theta = 2 * np.pi * (s.f0 * tc + 0.5 * k * tc * tc + s.f1 * max(t - s.T, 0.0))
    freq = s.f0 + k * tc
    return s.A * np.sin(theta), s.A * 2 * np.pi * freq * np.cos(theta)


#: The VC floor's reference: a second instance, each time evaluated alone (its node blocks
#: computed and cached in another order); tests/test_vc_floor.py checks it against the
#: multisine itself.
_VC_ALONE = VCFloor("VC-A", 0.3, seed=3)


def _vc(s, t):
    return _VC_ALONE(t)


def _rise(s, t):
    u, du = raised_cosine(np.full(6, float(t)), s.time, s.rise_time)
    return s.amplitude * u, s.amplitude * du


CASES = [
    (Sine(np.linspace(1e-4, 6e-4, 6), [1.0, 2.0, 5.0, 10.0, 0.5, 0.0], np.arange(6.0)), _sine),
    (Chirp(np.full(6, 1e-4), 0.5, 100.0, 2.0), _chirp),
    (VCFloor("VC-A", 0.3, seed=3), _vc),
    (Steps(time=(0.5, 0.5, 0.75, 1.0, 1.5, 2.0), rise_time=0.02), _rise),
]


def test_block_evaluation_is_the_per_point_one_bit_for_bit():
    """The times a master reaches (grid and accumulated, past the chirp's end, inside and
    around the fades and rises), a block of 1024 at a time: each row as that point alone."""
    h = 2.5e-4
    times = np.concatenate([coming_times(0.0, 0.0, h), coming_times(0.0, 1.99, h),
                            np.cumsum(np.full(300, h)) + 0.49,
                            [STEP_TIME_TOL, 1e-12, 7.0, 3600.0]])
    for sig, ref in CASES:
        q, dq = sig.block(times)
        for k, t in enumerate(times):
            rq, rdq = ref(sig, float(t))
            assert q[k].tobytes() == np.asarray(rq).tobytes(), (type(sig).__name__, t)
            assert dq[k].tobytes() == np.asarray(rdq).tobytes(), (type(sig).__name__, t)
        rows = sig.stream_rows(times[:1024])
        assert rows.tobytes() == np.hstack(sig.block(times[:1024])).tobytes()


def test_coming_times_are_the_masters_times_after_each_step():
    h, t0 = 2.5e-4, 0.125
    keys = coming_times(t0, (t0 + 9 * h) + h, h, 50)
    assert keys[0] == (t0 + 9 * h) + h
    np.testing.assert_array_equal(keys[1:], [(t0 + k * h) + h for k in range(10, 59)])
    # a master that adds h step after step: the same sums in the same order
    t = 0.0
    for _ in range(7):
        t += h
    keys = coming_times(0.0, t + 1e-13, h, 20)       # not on the grid: accumulated
    acc = [t + 1e-13]
    for _ in range(19):
        acc.append(acc[-1] + h)
    np.testing.assert_array_equal(keys, acc)


def test_noise_stream_holds_one_draw_per_point_in_order():
    """Blocks of rows are the draws of one standard_normal(16) per point, with the fault
    noise's point 0 at zero; the generators' state replays to the one-draw-per-point one."""
    scale, fault = np.linspace(1.0, 2.0, 16), np.linspace(0.0, 3.0, 16)
    a, b = np.random.default_rng(5), np.random.default_rng(6)
    ra, rb = np.random.default_rng(5), np.random.default_rng(6)
    stream = NoiseStream([(a, scale, 0), (b, fault, 1)], cap=7)
    expect = [np.concatenate([scale * ra.standard_normal(16), np.zeros(16)])]
    for _ in range(30):
        expect.append(np.concatenate([scale * ra.standard_normal(16),
                                      fault * rb.standard_normal(16)]))
    for p in range(31):
        assert stream.current().tobytes() == expect[p].tobytes(), p
        st = stream.state()
        assert st[0][1] == ra_state(5, p + 1) and st[1][1] == ra_state(6, p)
        stream.advance()
    # a state restored: the same continuation
    st = stream.state()
    twin = NoiseStream([(np.random.default_rng(0), scale, 0),
                        (np.random.default_rng(0), fault, 1)], cap=3)
    twin.set_state(st)
    for _ in range(10):
        stream.advance()
        twin.advance()
        assert stream.current().tobytes() == twin.current().tobytes()


def ra_state(seed, draws):
    """A generator's state after ``draws`` calls of standard_normal(16)."""
    g = np.random.default_rng(seed)
    for _ in range(draws):
        g.standard_normal(16)
    return g.bit_generator.state
