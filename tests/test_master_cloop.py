"""The master's C loop over the project's FMUs: the same trajectory as its Python loop,
bit for bit, and the same errors; the cases where the Python loop serves instead."""

import numpy as np
import pytest

from cosim.run.master import Master, MasterError
from cosim.run.scenarios import scenario
from cosim.run.system import InputEvent

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def _both(spec, monkeypatch, **kw):
    """``(result or error, master)`` from the C loop, then from the Python loop."""
    out = []
    for switch in ("1", "0"):
        monkeypatch.setenv("AVIS_COSIM_C_LOOP", switch)
        m = Master(spec)
        try:
            got = m.run(**kw)
        except MasterError as exc:
            got = exc
        assert m.loop_backend == ("c" if switch == "1" else "python"), m.loop_fallback
        out.append(got)
    return out


def _cases(fmu_dir):
    gs = scenario("paper-steps", fmu_dir, "noninteracting", stop=2.0, rise_time=0.02)
    jac = scenario("paper-steps", fmu_dir, "noninteracting", stop=2.0)
    jac.algorithm, jac.delays = "jacobi", {"controller": 2}
    gains = scenario("paper-steps", fmu_dir, "noninteracting", stop=1.5, rise_time=0.02)
    # several terms per input, summed left to right in both loops; and a late plant
    gains.connections = {"plant.x_b": {"ground.x_b": 2.0, "ground.y_b": 0.3,
                                       "ground.phi_zb": -0.7},
                         "controller.d_x1": {"plant.d_x1": 0.999, "plant.d_x2": 1e-3}}
    gains.delays = {"plant": 1}
    events = scenario("positioning", fmu_dir, "its", stop=3.2, output_interval=7 * 2.5e-4)
    events.events.append(InputEvent(1.50001, "controller.r_y", -0.004))   # off the grid
    return {"gauss-seidel": gs, "jacobi, delay 2": jac, "gains, delay 1": gains,
            "events, every 7th step": events}


@pytest.mark.parametrize("case", ["gauss-seidel", "jacobi, delay 2", "gains, delay 1",
                                  "events, every 7th step"])
def test_c_loop_trajectory_is_bit_identical(fmu_dir, monkeypatch, case):
    spec = _cases(fmu_dir)[case]
    c, p = _both(spec, monkeypatch)
    assert c.columns == p.columns and len(c) == spec.n_steps // spec.output_every + 1
    np.testing.assert_array_equal(c.rows().view(np.int64), p.rows().view(np.int64))
    assert np.abs(c["plant.x"]).max() > 1e-6                 # the table moved


def test_failures_mid_run_are_the_same(fmu_dir, monkeypatch):
    """An event refused (a NaN input, at a segment's start) and a failure inside the
    loop (an unconnected input set to 1e308: the plant's outputs overflow) come back
    with the same function, instance, status, step, time and rows in both loops."""
    spec = scenario("paper-steps", fmu_dir, "noninteracting", step=5e-4, stop=1.0)
    spec.events.append(InputEvent(0.5, "controller.r_x", float("nan")))
    c, p = _both(spec, monkeypatch)
    for e in (c, p):
        assert isinstance(e, MasterError) and e.function == "fmi2SetReal"
        assert e.instance == "controller" and e.status == 3 and e.step == 1000
        assert "r_x = nan is not finite" in str(e)
    np.testing.assert_array_equal(c.result.rows(), p.result.rows())
    assert len(c.result) == 1000 and c.result.partial

    spec = scenario("paper-steps", fmu_dir, "noninteracting", stop=1.0)
    spec.connections = {"plant.x_b": None}
    spec.events.append(InputEvent(0.3, "plant.x_b", 1e308))
    c, p = _both(spec, monkeypatch)
    assert isinstance(c, MasterError) and c.status == 3 and c.instance == "plant"
    assert (c.function, c.instance, c.status, c.step, c.time) == \
        (p.function, p.instance, p.status, p.step, p.time)
    assert c.step >= 1200 and str(c) == str(p)
    np.testing.assert_array_equal(c.result.rows(), p.result.rows())


def test_python_loop_serves_realtime(fmu_dir):
    """Real-time pacing runs in the Python loop, with the same numbers."""
    spec = scenario("paper-steps", fmu_dir, "noninteracting", stop=0.05)
    m = Master(spec)
    paced = m.run(realtime=True)
    assert m.loop_backend == "python" and "real-time" in m.loop_fallback
    m2 = Master(spec)
    free = m2.run()
    assert m2.loop_backend == "c"
    np.testing.assert_array_equal(paced.rows(), free.rows())
