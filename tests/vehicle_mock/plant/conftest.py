import pytest

from vehicle_mock.plant import load_vehicle


@pytest.fixture(scope="session")
def sprayer():
    return load_vehicle("configs/vehicles/sprayer-30kg.toml")


@pytest.fixture(scope="session")
def paper_vehicle():
    return load_vehicle("configs/vehicles/paper-table1.toml")


def with_changes(params, **sections):
    """A copy of VehicleParams with some fields of some sections replaced (validated)."""
    data = params.model_dump()
    for section, changes in sections.items():
        if isinstance(changes, dict):
            data[section].update(changes)
        else:
            data[section] = changes
    return type(params).model_validate(data)
