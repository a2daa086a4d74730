"""The model descriptions' UnitDefinitions: the same text in every process."""

import os
import subprocess
import sys
from pathlib import Path

from cosim.fmu.description import BASE_UNITS, UNIT_DEFINITIONS, _parse_unit, unit_ratio

ROOT = Path(__file__).resolve().parents[1]

_UNITS = """
from cosim.fmu.description import UNIT_DEFINITIONS as U, _parse_unit, unit_ratio
names = [unit_ratio(a, b) for a in U for b in U if b != "1"]
print([(n, list(_parse_unit(n).items())) for n in names])
"""


def test_derived_units_do_not_depend_on_the_hash_seed():
    """A derived unit's BaseUnit exponents come in FMI's order, not a set's: two builds
    in two processes wrote ``m="2" rad="-1" kg="1"`` and ``rad="-1" m="2" kg="1"``."""
    outs = set()
    for seed in ("0", "1", "2", "3", "4", "5"):
        r = subprocess.run([sys.executable, "-c", _UNITS], cwd=ROOT, capture_output=True,
                           text=True, env={**os.environ, "PYTHONHASHSEED": seed}, timeout=120)
        assert r.returncode == 0, r.stderr
        outs.add(r.stdout)
    assert len(outs) == 1


def test_units_in_fmi_order():
    assert list(_parse_unit(unit_ratio("N.m", "rad.s")).items()) == \
        [("kg", 1), ("m", 2), ("s", -3), ("rad", -1)]
    for name, exps in UNIT_DEFINITIONS.items():   # the declared ones, in the same order
        assert _parse_unit(name) == exps
        assert list(_parse_unit(name)) == [k for k in BASE_UNITS if k in exps], name
