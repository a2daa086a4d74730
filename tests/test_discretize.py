"""Exact discretisation against an independent ODE integration in (q, dq)."""

import numpy as np
import pytest
from scipy.linalg import expm

from cosim import ParameterError, PlantDiscretizer, PlantStepper

from .reference import ode_step


def test_step_sequence_matches_independent_ode(model):
    """Arbitrary forces, ramps, ground jumps and step sizes.

    The reference integrates in (q, dq) and applies a ground jump Δq_b as the
    damper impulse dq += M^-1 D Δq_b, derived from the momentum balance, not
    from the plant's w-coordinates. DOP853 at rtol 1e-13 bounds the agreement
    at about 1e-10 of the signal.
    """
    rng = np.random.default_rng(7)
    stepper = PlantStepper(model)
    q, dq = np.zeros(6), np.zeros(6)
    qb_prev_end = np.zeros(6)
    Minv_D = np.linalg.solve(model.M, model.D)
    scale = 0.0
    for k, h in enumerate([1e-3, 1e-3, 5e-4, 2e-3, 1e-3, 3e-4, 1e-3, 1e-3]):
        qb = qb_prev_end + (rng.normal(size=6) * 1e-3 if k in (2, 5) else 0.0)  # jumps
        vb = rng.normal(size=6) * 1e-2
        f = rng.normal(size=8) * 50.0
        # the outputs come from the state: the rate before the jump (no feedthrough)
        q_out, dq_out = stepper.outputs()
        np.testing.assert_allclose(q_out, q, rtol=0, atol=1e-10 * max(scale, 1e-6))
        np.testing.assert_allclose(dq_out, dq, rtol=0, atol=1e-10 * max(np.abs(dq).max(), 1e-6))
        dq = dq + Minv_D @ (qb - qb_prev_end)            # impulse of the jump
        q, dq = ode_step(model, q, dq, qb, vb, f, h)
        stepper.step(h, f, qb, vb)
        qb_prev_end = qb + vb * h
        scale = max(scale, np.abs(q).max())
    q_out, dq_out = stepper.outputs()
    np.testing.assert_allclose(q_out, q, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(dq_out, dq, rtol=0, atol=1e-10 * np.abs(dq).max())


def test_homogeneous_part_is_expm(model):
    d = PlantDiscretizer(model)(1e-3)
    np.testing.assert_allclose(d.Phi, expm(np.array(model.A) * 1e-3), rtol=1e-13, atol=1e-15)


def test_vertical_axis_closed_form(model):
    """z alone is a damped oscillator: compare the free response with its formula."""
    p = model.params
    k, c = 4 * 14180.0, 4 * 100.0
    wn, zeta = np.sqrt(k / p.m), c / (2 * np.sqrt(k * p.m))
    wd = wn * np.sqrt(1 - zeta ** 2)
    stepper = PlantStepper(model)
    stepper.reset(q0=[0, 0, 1e-3, 0, 0, 0])
    h, n = 1e-3, 500
    zero6, zero8 = np.zeros(6), np.zeros(8)
    for _ in range(n):
        stepper.step(h, zero8, zero6, zero6)
    t = n * h
    z = 1e-3 * np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
    assert stepper.outputs()[0][2] == pytest.approx(z, rel=1e-11)


def test_cache_tolerates_jitter(model):
    disc = PlantDiscretizer(model)
    a = disc(1e-3)
    assert disc(1e-3 * (1 + 4e-16)) is a            # same step, jittered last digits
    assert disc(0.001000000000000001) is a
    b = disc(5e-4)                                   # a step that changes size
    assert b is not a and b.h == 5e-4
    assert disc(1e-3) is a


@pytest.mark.parametrize("h", [0.0, -1e-3, float("nan"), float("inf")])
def test_bad_step_rejected(model, h):
    with pytest.raises(ParameterError, match="step size h must be positive and finite"):
        PlantDiscretizer(model)(h)
