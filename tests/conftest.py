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
