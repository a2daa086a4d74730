"""The benchmark scripts run (tiny sizes): a refactoring that breaks one shows here.

No timing is asserted: the numbers are the benchmarks' business, in docs/performance.md.
"""

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.slow]

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.mark.parametrize("script, args", [
    ("bench_master.py", ["--steps", "200", "--repeat", "1"]),
    ("bench_sweep.py", ["--runs", "4", "--chunk", "2"]),
    ("run_all.py", ["--steps", "400", "--repeat", "1", "--runs", "1", "--no-foreign"]),
])
def test_benchmark_runs(fmu_dir, script, args):
    r = subprocess.run([sys.executable, str(BENCH / script), "--fmus", str(fmu_dir), *args],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert "/" in r.stdout            # the ratios are printed
