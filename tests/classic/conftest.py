import pytest

from workbench.config.scenario import read_scenario
from workbench.systems import classic as K


def scenario(name: str, overrides: dict | None = None) -> K.ClassicScenario:
    raw, n = read_scenario(name, overrides)
    return K.load(raw, n)


@pytest.fixture(scope="session")
def loops():
    """One engine per built-in scenario, shared by the tests (setup once)."""
    cache = {}

    def get(name: str, overrides: tuple = ()) -> K.ClassicLoop:
        key = (name, overrides)
        if key not in cache:
            cache[key] = K.ClassicLoop(scenario(name, dict(overrides)))
        return cache[key]

    return get
