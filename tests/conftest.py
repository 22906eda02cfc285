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


def configure_plant(node, codec) -> None:
    """What the firmware's boot writes by SDO to each drive of a PlantNode fed frame by frame:
    1019h = 240 (SYNC with counter), 6060h = 10 (cyclic synchronous torque) and 6072h = 2000 ‰."""
    from dbc.cia402 import JOINTS
    for j in JOINTS:
        for command, index, value in ((0x2F, 0x1019, 240), (0x2F, 0x6060, 10), (0x2B, 0x6072, 2000)):
            node.on_frame(codec.encode(f"SDO_Rx_{j}", {f"SdoCommand_{j}": command, f"SdoIndex_{j}": index,
                                                     f"SdoSubindex_{j}": 0, f"SdoData_{j}": value}), 0.0)
