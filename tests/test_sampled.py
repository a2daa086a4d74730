"""Margins of the sampled loop, recomputed from the certificates with python-control.

The loop is rebuilt here as an interconnection of discrete-time systems (the
plant by ``control.c2d``, the controller, a chain of one-step delays and a
gain), not from :mod:`cosim.design.sampled`'s matrix; only the eigenvalues of the
closed loop are compared.
"""

import control
import numpy as np
import pytest

from cosim.design.defaults import DELAY_MARGIN_TARGET, GAIN_MARGIN_TARGET
from cosim.design.sampled import delayed_loop_matrix

pytestmark = pytest.mark.slow

SETS = ["noninteracting", "its", "paper-noninteracting", "paper-its"]


def independent_loop(model, g, h, delay, gain=1.0):
    """plant <- gain * z^-delay <- controller <- plant, by python-control (r = 0)."""
    plant = control.c2d(control.ss(model.A, model.B, np.eye(12), 0), h, method="zoh")
    # v+ = v - h C X (r = 0), U = G v - F X
    ctrl = control.ss(np.eye(6), -h * np.asarray(model.C), g.G, -g.F, dt=h)
    path = control.ss([], [], [], gain * np.eye(6), dt=h)
    for _ in range(delay):
        path = control.series(control.ss(np.zeros((6, 6)), np.eye(6), np.eye(6), 0, dt=h), path)
    return control.feedback(control.series(ctrl, path, plant), np.eye(12), sign=+1)


def radius(model, g, h, delay, gain=1.0):
    """Spectral radius of :func:`independent_loop`."""
    return float(np.max(np.abs(np.linalg.eigvals(independent_loop(model, g, h, delay,
                                                                   gain).A))))


def meets_targets_independently(model, g, h, delay, decay=0.0):
    """With one more step of delay, and with every actuator gain x0.5 .. x2 (a grid of 13
    gains a factor 2^(1/6) apart), the loop's spectral radius is below ``exp(-decay h)``
    (``decay = 0``: it is stable)."""
    edge = np.exp(-decay * h)
    gains = np.geomspace(GAIN_MARGIN_TARGET[0], GAIN_MARGIN_TARGET[1], 13)
    return (radius(model, g, h, delay + DELAY_MARGIN_TARGET) < edge
            and all(radius(model, g, h, delay, k) < edge for k in gains))


@pytest.mark.parametrize("name", SETS)
def test_spectral_radius_as_cosimulated(model, designed, name):
    g = designed[name]
    c = g.certificate
    h, d = c["controller_step"], c["controller_delay_steps"]
    assert d == 1
    assert radius(model, g, h, d) == pytest.approx(c["sampled_spectral_radius"], rel=1e-9)


def test_delay_matrix_reduces_to_undelayed_loop(model, designed):
    """delay = 0 is the loop without computation delay, written out by hand."""
    g, h = designed["its"], 2.5e-4
    sysd = control.c2d(control.ss(model.A, model.B, np.eye(12), 0), h, method="zoh")
    M = np.block([[sysd.A - sysd.B @ g.F, sysd.B @ g.G], [-h * np.asarray(model.C), np.eye(6)]])
    np.testing.assert_allclose(delayed_loop_matrix(model, g, h, 0), M, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name", SETS)
def test_delay_margin(model, designed, name):
    """Stable with every extra delay up to the margin; unstable one step beyond, unless
    the certificate says it stopped looking (``delay_margin_capped``, at 10 steps)."""
    c = designed[name].certificate
    h, d, m = c["controller_step"], c["controller_delay_steps"], c["delay_margin_steps"]
    for extra in range(m + 1):
        assert radius(model, designed[name], h, d + extra) < 1.0
    assert c["delay_margin_capped"] == (m == 10)
    if not c["delay_margin_capped"]:
        assert radius(model, designed[name], h, d + m + 1) >= 1.0


@pytest.mark.parametrize("name", SETS)
def test_gain_margin(model, designed, name):
    """Stable just inside the reported range, unstable 1 % outside (where it ends)."""
    g = designed[name]
    c = g.certificate
    h, d = c["controller_step"], c["controller_delay_steps"]
    lo, hi = c["gain_margin"]
    assert radius(model, g, h, d, lo * 1.001) < 1.0
    assert radius(model, g, h, d, hi * 0.999) < 1.0
    assert radius(model, g, h, d, lo * 0.99) >= 1.0
    assert radius(model, g, h, d, hi * 1.01) >= 1.0


@pytest.mark.parametrize("name", SETS)
def test_stability_step_is_the_edge(model, designed, name):
    """``stability_step``: stable just below with the delay, unstable 1 % above."""
    g = designed[name]
    c = g.certificate
    d, edge = c["controller_delay_steps"], c["stability_step"]
    assert c["max_step"] <= edge
    assert radius(model, g, 0.999 * edge, d) < 1.0
    assert radius(model, g, 1.01 * edge, d) >= 1.0


@pytest.mark.parametrize("name", SETS)
def test_max_step_is_where_the_targets_hold(model, designed, name):
    """Issue 22: the baked ``max_step`` is the largest step at which the design's own
    targets hold, not the edge of stability. At it (and at the design step, and half
    way down) the loop is stable with one more step of delay and with the actuator
    gains x0.5 .. x2, and decays there at ``max_step_margin_decay`` (the room kept);
    2 % above it, that room is gone for one of them."""
    g = designed[name]
    c = g.certificate
    d, hmax, decay = c["controller_delay_steps"], c["max_step"], c["max_step_margin_decay"]
    assert decay == 1.0
    for h in (hmax, 0.5 * hmax, min(c["controller_step"], hmax)):
        assert meets_targets_independently(model, g, h, d), h
        assert meets_targets_independently(model, g, h * (1 - 1e-6), d, decay), h
    assert not meets_targets_independently(model, g, 1.02 * hmax, d, decay)


def test_baked_max_step_is_the_certified_one(designed, model):
    """The controller FMU enforces the certificate's max_step, and for the LMI sets it
    covers the design step."""
    from cosim.fmu.build import _controller_baked
    for name in ("noninteracting", "its"):
        c = designed[name].certificate
        baked = _controller_baked(designed[name], model.params.to_dict(), True)
        assert baked["max_step"] == c["max_step"] >= c["controller_step"]


@pytest.mark.parametrize("name", ["noninteracting", "its"])
def test_lmi_designs_meet_margin_targets(designed, name):
    c = designed[name].certificate
    assert c["delay_margin_steps"] >= DELAY_MARGIN_TARGET
    lo, hi = c["gain_margin"]
    assert lo <= GAIN_MARGIN_TARGET[0] and hi >= GAIN_MARGIN_TARGET[1]
    assert c["certified"] and c["failed_checks"] == []


def test_one_step_of_delay_destabilises_the_printed_gains_at_1ms(model, designed):
    """The printed noninteracting gains have no delay margin at 1 ms."""
    g = designed["paper-noninteracting"]
    assert radius(model, g, 1e-3, 0) < 1.0
    assert radius(model, g, 1e-3, 1) > 1.0


def test_printed_its_gains_are_stable_at_1ms(model, designed):
    """Not every set is unstable at 1 ms with the delay: the printed ITS gains are, at
    spectral radius 0.998 (docs/design.md, "Controller step"), but without a delay
    margin."""
    g = designed["paper-its"]
    assert radius(model, g, 1e-3, 1) == pytest.approx(0.99825, abs=5e-6)
    assert radius(model, g, 1e-3, 2) > 1.0


def test_predictor_restores_the_undelayed_loop(model, designed):
    """The route compared in design.md: for the nominal plant a one-step predictor gives
    the poles of the loop without delay (plus zeros for the buffer)."""
    from cosim.design.sampled import predictor_loop_matrix
    g, h = designed["noninteracting"], 2.5e-4
    undelayed = np.linalg.eigvals(delayed_loop_matrix(model, g, h, 0))
    pred = np.linalg.eigvals(predictor_loop_matrix(model, g, h, 0))
    nonzero = pred[np.abs(pred) > 1e-9]
    np.testing.assert_allclose(np.sort_complex(nonzero), np.sort_complex(undelayed),
                               rtol=1e-7, atol=1e-9)
