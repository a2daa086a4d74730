"""Every bench scenario runs natively (>= 99 % of its steps) with the Python path's numbers."""

import numpy as np
import pytest

from cosim.apps.bench_faults import FAULTS
from cosim.apps.bench_frequency import broadband_ground
from cosim.apps.bench_requirements import DEFAULT_REQUIREMENTS, noise_levels

from .test_native import H, _assert_same_run, _spec

#: The plant's sensor noise of the bench's controlled runs.
NOISE = noise_levels(DEFAULT_REQUIREMENTS, H)
#: A step runs in Python at most once per this many (the blocks of 256 or 1024 rows, a switch).
NATIVE_SHARE = 0.99
STOP = 1.5


def _bench_cases():
    """name -> (scenario options, plant start values, communication delays): the bench's
    scenarios (bench.py, bench_frequency.py, bench_faults.py), shortened to ``STOP``."""
    cases = {"paper-steps": (dict(), {}, {}),
             "paper-steps, 20 ms rise": (dict(rise_time=0.02), {}, {}),
             "positioning": (dict(name="positioning"), {}, {}),
             "vc": (dict(name="vc", seed=1), {}, {}),
             "transmissibility table": (dict(name="table"), {}, {})}
    for f in DEFAULT_REQUIREMENTS["attenuation"]["frequencies_hz"]:
        cases[f"sine {f:g} Hz"] = (dict(name="sine", freq=f, axis="x"), {}, {})
    for fault in FAULTS:
        delays = {"controller": fault.delay_steps} if fault.delay_steps else {}
        cases[f"fault: {fault.label}"] = (dict(rise_time=0.02), dict(fault.plant), delays)
    return cases


CASES = _bench_cases()


def _run(fmu_dir, native, kw, plant, delays, stop=STOP):
    from cosim.run.master import Session, simulate
    spec = _spec(fmu_dir, native, start={"plant": {**NOISE, **plant}}, stop=stop, **kw)
    spec.delays = dict(delays)
    with Session() as session:
        res = simulate(spec, session=session)
        counts = {i.name: i.value("native_steps") for i in session.instances.values()}
    return res, counts


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    """The bench's broadband ground table (transmissibility), long enough for the run."""
    path = tmp_path_factory.mktemp("table") / "broadband_ground.csv"
    return broadband_ground(path, STOP + 0.5, 1e-6, 50.0)


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_every_bench_scenario_runs_natively_with_the_python_numbers(fmu_dir, table, case):
    """Bit for bit against native_step = false, and each of the three instances runs at
    least 99 % of its steps in the C binary (the Python path none)."""
    kw, plant, delays = CASES[case]
    if kw.get("name") == "table":
        kw = {**kw, "file": str(table)}
    a, na = _run(fmu_dir, True, kw, plant, delays)
    b, nb = _run(fmu_dir, False, kw, plant, delays)
    _assert_same_run(a, b)
    n = a.time.size - 1
    assert n == round(STOP / H)
    assert set(na) == {"ground", "plant", "controller"}
    share = {k: c / n for k, c in na.items()}
    assert all(s >= NATIVE_SHARE for s in share.values()), share
    assert all(c < n for c in na.values())        # the first step runs in Python
    assert all(c == 0 for c in nb.values()), nb
    assert np.abs(a["plant.x"]).max() > 0.0


def test_the_cases_cover_every_bench_scenario_and_fault():
    from cosim.apps.bench import SCENARIOS
    kinds = {kw.get("name", "paper-steps") for kw, _, _ in CASES.values()}
    bench = {"paper-steps": "paper-steps", "positioning": "positioning", "sine": "sine",
             "vc": "vc", "transmissibility": "table"}
    assert {bench[s] for s in SCENARIOS} <= kinds
    assert sum(k.startswith("fault: ") for k in CASES) == len(FAULTS)
    assert sum(k.startswith("sine ") for k in CASES) == len(
        DEFAULT_REQUIREMENTS["attenuation"]["frequencies_hz"])


@pytest.mark.integration
@pytest.mark.slow
def test_the_vc_floor_over_blocks_of_every_size(fmu_dir):
    """The VC floor past its blocks of 1024, 2048, 4096 and two of SOURCE_ROWS (8192)
    rows, each the one evaluated ahead: bit for bit against native_step = false, and the
    source takes one step in Python per block (a block that did not continue the last
    would start again at 1024 rows: about 25 steps in Python here)."""
    from cosim.core.ground_base import SOURCE_ROWS
    from cosim.core.ground_feed import FIRST_ROWS
    sizes = [FIRST_ROWS, 2 * FIRST_ROWS, 4 * FIRST_ROWS, SOURCE_ROWS, SOURCE_ROWS]
    stop = (sum(sizes) + 500) * H
    kw = dict(name="vc", seed=2)
    a, na = _run(fmu_dir, True, kw, {}, {}, stop)
    b, _ = _run(fmu_dir, False, kw, {}, {}, stop)
    _assert_same_run(a, b)
    n = a.time.size - 1
    # the first step, and the step after each block (the last block not used up)
    assert n - na["ground"] == len(sizes) + 1, (n, na)
