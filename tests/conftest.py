import contextlib
import dataclasses
import os
import subprocess
import sys
import time

import pytest

from exohil.scenario.loader import load_scenario

# the suite's many short sweeps, comparisons and steps run serially (a local Dask cluster costs
# 2-4 s to start); tests/test_task_pool.py and the bench test run the Dask paths explicitly
os.environ.setdefault("EXOHIL_WORKERS", "1")
# --arith c compiles the generated step into a cache: the suite's own, under the system's temporary
# folder (shared by the workers, which build under temporary names), never the user's ~/.cache
os.environ.setdefault("EXOHIL_CACHE_DIR", os.path.join(os.environ.get("TMPDIR", "/tmp"),
                                                       f"exohil-test-cache-{os.getuid()}"))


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
    the firmware's own list (``firmware/drive_config.writes_for``), as expedited downloads."""
    from exohil.bus.eds import od_entry
    from exohil.dbc.cia402 import JOINTS
    from exohil.firmware.drive_config import settings_for, torque_limit_permille, writes_for
    settings = settings_for(node.s, codec.db)
    for (j, n), limit, rated in zip(JOINTS.items(), settings.limits_nm, node.s.drives.rated_nm):
        od = node.dictionaries[j].node.object_dictionary
        for index, sub, value in writes_for(n, settings, torque_limit_permille(limit, rated)):
            data = od_entry(od, index, sub).encode_raw(value)
            command = 0x23 | (4 - len(data)) << 2                     # expedited, size indicated
            node.on_frame(codec.encode(f"SDO_Rx_{j}", {f"SdoCommand_{j}": command, f"SdoIndex_{j}": index,
                                                     f"SdoSubindex_{j}": sub,
                                                     f"SdoData_{j}": int.from_bytes(data, "little")}), 0.0)


@contextlib.contextmanager
def plant_with_canopen_network(scenario_path):
    """The plant process on a fresh embedded bus and a ``canopen`` Network connected to it
    (a foreign master's view); both ended on exit."""
    import canopen
    from exohil.bus.embedded import EmbeddedBus
    with EmbeddedBus() as server:
        plant = subprocess.Popen([sys.executable, "-m", "exohil.plant.main", "--scenario", str(scenario_path),
                                  "-i", server.client_interface, "-c", server.client_channel], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        network = canopen.Network()
        network.connect(interface=server.client_interface, channel=server.client_channel, ignore_config=True)
        try:
            yield network
        finally:
            network.disconnect()
            plant.terminate()
            plant.wait(10)


@pytest.fixture
def canopen_plant():
    """:func:`plant_with_canopen_network`, for a test's ``with canopen_plant(path) as network``."""
    return plant_with_canopen_network


#: a progress line of a long command on stderr (tools/rig/progress.py): "rehearse: boot: ... (2 s)",
#: "rehearse: 300/1000 cycles (30 %), 12 s", "compare: still at ..., 31 s"
PROGRESS_LINE = __import__("re").compile(r"^[\w {}.-]+: .*(\(\d+ s\)|, \d+ s)$")


def frames_by_id(out) -> dict[int, list[bytes]]:
    """A run directory's bus log: every frame's data by COB-ID, in the log's order."""
    from collections import defaultdict
    from exohil.bus.recorder import find_log, read_log
    frames = defaultdict(list)
    for msg in read_log(find_log(out)):
        frames[msg.arbitration_id].append(bytes(msg.data))
    return frames


def recv_all(bus, n, timeout_s=2.0):
    """Up to ``n`` frames from ``bus`` within ``timeout_s`` (wall clock, a bound, not a measure)."""
    out, end = [], time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < end:
        m = bus.recv(0.1)
        if m is not None:
            out.append(m)
    return out


def without_progress(stderr: str) -> str:
    """stderr without the progress and phase lines: what a command said besides its progress."""
    return "".join(line for line in stderr.splitlines(keepends=True) if not PROGRESS_LINE.match(line.rstrip("\n")))


#: the test files that take the longest, longest first: under xdist (scripts/test.sh, one file per
#: worker) a long file handed out last is the whole suite's tail while the other worker idles
LONGEST_FIRST = ("test_documented_commands.py", "test_fault_campaign.py", "test_web_viewer.py",
                 "test_cli_experiments.py", "test_rehearse_e2e.py", "test_drive_profiles.py", "test_outputs.py",
                 "test_recording.py", "test_rehearse_sensor.py", "test_drive_config.py", "test_task_pool.py")


def pytest_collection_modifyitems(items):
    """The longest files first (a stable sort: every other file, and every file's tests, keep their order)."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONGEST_FIRST)))
