"""Shared fixtures: the Table 1 model and one design run for the whole session."""

import pytest

from cosim import AvisModel, DesignSpec, design_all


@pytest.fixture(scope="session")
def model():
    return AvisModel()


@pytest.fixture(scope="session")
def spec():
    return DesignSpec()


@pytest.fixture(scope="session")
def designed(model, spec):
    """``{name: GainSet}`` for the four gain sets, designed and certified once."""
    sets, _ = design_all(model, spec)
    return {g.name: g for g in sets}


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory, designed, model):
    """The four FMUs built once from the session's designed gains."""
    from cosim.core.gains import save_gains
    from cosim.fmu.build import build_all

    out = tmp_path_factory.mktemp("fmus")
    gains = save_gains(out / "gains.json", list(designed.values()), model.params.to_dict())
    build_all(out, gains)
    return out


#: The longest files (a fresh clone's demo and tests, the wheel, the third-party masters,
#: the bench), run first: with one file per worker (`./run test`), the workers then end
#: together instead of one finishing a long file alone.
LONG_FIRST = ("test_quickstart.py", "test_wheel.py", "test_ssp.py", "test_bench.py",
              "test_bench_foreign.py", "test_design.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONG_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONG_FIRST)))   # stable
