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


def _radius(model, g, h, delay, gain=1.0):
    """Spectral radius of plant <- gain * z^-delay <- controller <- plant."""
    plant = control.c2d(control.ss(model.A, model.B, np.eye(12), 0), h, method="zoh")
    # v+ = v - h C X (r = 0), U = G v - F X
    ctrl = control.ss(np.eye(6), -h * np.asarray(model.C), g.G, -g.F, dt=h)
    path = control.ss([], [], [], gain * np.eye(6), dt=h)
    for _ in range(delay):
        path = control.series(control.ss(np.zeros((6, 6)), np.eye(6), np.eye(6), 0, dt=h), path)
    loop = control.feedback(control.series(ctrl, path, plant), np.eye(12), sign=+1)
    return float(np.max(np.abs(np.linalg.eigvals(loop.A))))


@pytest.mark.parametrize("name", SETS)
def test_spectral_radius_as_cosimulated(model, designed, name):
    g = designed[name]
    c = g.certificate
    h, d = c["controller_step"], c["controller_delay_steps"]
    assert d == 1
    assert _radius(model, g, h, d) == pytest.approx(c["sampled_spectral_radius"], rel=1e-9)


def test_delay_matrix_reduces_to_undelayed_loop(model, designed):
    """delay = 0 is the loop without computation delay, written out by hand."""
    g, h = designed["its"], 2.5e-4
    sysd = control.c2d(control.ss(model.A, model.B, np.eye(12), 0), h, method="zoh")
    M = np.block([[sysd.A - sysd.B @ g.F, sysd.B @ g.G], [-h * np.asarray(model.C), np.eye(6)]])
    np.testing.assert_allclose(delayed_loop_matrix(model, g, h, 0), M, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name", SETS)
def test_delay_margin(model, designed, name):
    c = designed[name].certificate
    h, d, m = c["controller_step"], c["controller_delay_steps"], c["delay_margin_steps"]
    assert _radius(model, designed[name], h, d + m) < 1.0
    assert _radius(model, designed[name], h, d + m + 1) >= 1.0


@pytest.mark.parametrize("name", SETS)
def test_gain_margin(model, designed, name):
    """Stable just inside the reported range, unstable 1 % outside (where it ends)."""
    g = designed[name]
    c = g.certificate
    h, d = c["controller_step"], c["controller_delay_steps"]
    lo, hi = c["gain_margin"]
    assert _radius(model, g, h, d, lo * 1.001) < 1.0
    assert _radius(model, g, h, d, hi * 0.999) < 1.0
    assert _radius(model, g, h, d, lo * 0.99) >= 1.0
    assert _radius(model, g, h, d, hi * 1.01) >= 1.0


@pytest.mark.parametrize("name", SETS)
def test_max_step(model, designed, name):
    g = designed[name]
    c = g.certificate
    d, hmax = c["controller_delay_steps"], c["max_step"]
    assert c["controller_step"] < hmax
    assert _radius(model, g, 0.999 * hmax, d) < 1.0
    assert _radius(model, g, 1.01 * hmax, d) >= 1.0


@pytest.mark.parametrize("name", ["noninteracting", "its"])
def test_lmi_designs_meet_margin_targets(designed, name):
    c = designed[name].certificate
    assert c["delay_margin_steps"] >= DELAY_MARGIN_TARGET
    lo, hi = c["gain_margin"]
    assert lo <= GAIN_MARGIN_TARGET[0] and hi >= GAIN_MARGIN_TARGET[1]
    assert c["certified"] and c["failed_checks"] == []


def test_one_step_of_delay_destabilises_the_printed_gains_at_1ms(model, designed):
    """Why the default step is not 1 ms: the printed gains have no delay margin there."""
    g = designed["paper-noninteracting"]
    assert _radius(model, g, 1e-3, 0) < 1.0
    assert _radius(model, g, 1e-3, 1) > 1.0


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
