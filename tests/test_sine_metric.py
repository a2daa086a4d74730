"""The sine scenario's metric (``simulate --metrics``, a sweep row) is a steady-state
measurement: the same as a long run's, or NaN when the run has not settled."""

import numpy as np
import pytest

from cosim.core.model import AvisModel
from cosim.core.parameters import AXES
from cosim.run.master import simulate
from cosim.run.metrics import run_metrics
from cosim.run.scenarios import scenario

pytestmark = pytest.mark.slow


def _attenuation(fmu_dir, controller, stop, freq=2.0, axis="x"):
    spec = scenario("sine", fmu_dir, controller, stop=stop, freq=freq, axis=axis,
                    record=[f"plant.{a}" for a in AXES])
    return run_metrics(simulate(spec), spec.metrics)


def test_a_controlled_sine_is_steady_after_its_default_run(fmu_dir):
    """The closed loop's slowest pole (about -15 rad/s) has decayed by 3 s: the default
    run gives a long run's figure to 0.01 dB (the issue asks 0.1 dB)."""
    short = _attenuation(fmu_dir, "its", 3.0)
    long = _attenuation(fmu_dir, "its", 20.0)
    assert np.isfinite(short["attenuation_dB"])
    assert short["attenuation_dB"] == pytest.approx(long["attenuation_dB"], abs=0.01)
    assert short["cross_axis_ratio"] == pytest.approx(long["cross_axis_ratio"], rel=1e-3)


def test_the_passive_table_is_not_steady_in_3_s_and_is_in_40_s(fmu_dir):
    """The passive table decays at about 0.7 /s: 3 s give NaN (not a transient's number);
    40 s give the closed form |(K + jwD) / (K - w^2 M + jwD)| of the table's own matrices
    to 0.01 dB (the plant is discretised exactly; the ground's ramp between samples
    differs from the sine by O((w h)^2) = 1e-5)."""
    assert np.isnan(_attenuation(fmu_dir, "none", 3.0)["attenuation_dB"])
    got = _attenuation(fmu_dir, "none", 40.0)["attenuation_dB"]
    m = AvisModel()
    M, K, D = (np.asarray(x) for x in (m.M, m.K, m.D))
    w = 2 * np.pi * 2.0
    T = np.linalg.solve(K - w ** 2 * M + 1j * w * D, K + 1j * w * D)
    assert got == pytest.approx(20 * np.log10(abs(T[0, 0])), abs=0.01)
