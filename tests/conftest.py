import dataclasses

import pytest

from tools.scenario_file import load_scenario


@pytest.fixture
def scenario():
    """The packaged default scenario."""
    return load_scenario()


@pytest.fixture
def short_gait(scenario):
    """The default scenario cut to two gait cycles (fast closed-loop tests)."""
    return scenario.with_section(gait=dataclasses.replace(scenario.gait, cycles=2))


@pytest.fixture
def write_toml(tmp_path):
    def write(text: str, name: str = "run.toml"):
        path = tmp_path / name
        path.write_text(text)
        return path
    return write
