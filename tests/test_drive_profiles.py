"""Drive profiles: the firmware's boot against drives that lack optional objects or accept
narrower ranges (dbc/drive_profiles.py), in process (canopen's SDO client against the drives'
dictionaries, frame by frame) and over the bus, with an orderly end that a strict drive
survives (docs/bus.md, "Drive profiles")."""
import json
import math

import pytest

from exohil.bus.codec import load_database
from exohil.bus.drive_dictionary import DriveDictionary
from exohil.bus.eds import pdo_layout
from exohil.bus.sdo_master import SdoError, SdoMaster
from exohil.dbc.drive_objects import pdo_mappings
from exohil.dbc.drive_profiles import PROFILES, DriveProfile
from exohil.firmware.drive_config import ConfigError, DriveSettings, configure

pytestmark = [pytest.mark.slow, pytest.mark.bus]   # docs/architecture.md, "Tests"


class Wire:
    """The firmware's SDO client and two drives of the given profiles, each frame delivered at once."""

    def __init__(self, profiles=("exohil", "exohil"), rated_nm=(25.0, 12.5)):
        self.master = SdoMaster(self.to_drives, [1, 2], timeout_s=0.2)
        self.drives = {}
        for n, profile, rated in zip((1, 2), profiles, rated_nm):
            p = PROFILES[profile] if isinstance(profile, str) else profile
            d = DriveDictionary(n, self.master.on_frame, profile=p)
            if d.has(0x6076):
                d.set(0x6076, 0, round(1000 * rated))
            self.drives[n] = d

    def to_drives(self, frame):
        d = self.drives.get(frame.arbitration_id - 0x600)
        if d is not None:
            d.on_sdo_request(frame)
            d.set(0x6061, 0, d.get(0x6060))             # the drive's mode display follows 6060h


def settings(ts_s=0.01, need_nm=(0.0, 0.0), rule="hold", rated_nm=(25.0, 12.5)):
    return DriveSettings((50.0, 25.0), 100, 500, ts_s, 1, 1, pdo_mappings(pdo_layout(load_database())),
                         rated_nm, 2 ** 20, need_nm, rule)


def fallbacks(result, node):
    return {f["object"]: f["abort"] for f in result["fallbacks"] if f["node"] == node}


def test_a_drive_with_every_object_needs_no_fallback():
    result = configure(Wire().master, settings())
    assert result["fallbacks"] == [] and result["sync_counter"]
    assert [result[j]["limit_nm"] for j in ("Hip", "Knee")] == [50.0, 25.0]


def test_a_minimal_drive_boots_on_what_cia_402_requires_and_each_fallback_is_recorded():
    w = Wire(("minimal", "minimal"))
    result = configure(w.master, settings())
    for node in (1, 2):
        assert fallbacks(result, node) == {"1006h": "0x06020000", "6007h": "0x06020000", "608Fh": "0x06020000",
                                           "1019h": "0x06020000", "6072h": "0x06090031"}
        d = w.drives[node]
        assert d.get(0x6060) == 10 and d.get(0x6072) == 1000          # the highest it accepts, left written
        assert d.pdo_error("next_sync") is None and d.get(0x60C2, 1) == 10
    assert not result["sync_counter"]                                  # SYNC without the counter byte
    assert result["Hip"]["counts_per_rev"] == 2 ** 20                  # [sensors], no 608Fh
    assert [result[j]["limit_nm"] for j in ("Hip", "Knee")] == [25.0, 12.5]   # lowered to the clamp
    assert [result[j]["max_torque_permille"] for j in ("Hip", "Knee")] == [1000, 1000]


def test_an_akd_drive_is_scaled_by_the_scenario_where_it_has_no_6076h_and_keeps_the_firmware_limit():
    w = Wire(("akd", "akd"))
    result = configure(w.master, settings(rated_nm=(20.0, 10.0)))
    assert fallbacks(result, 1) == {"6076h": "0x06020000", "608Fh": "0x06020000", "1019h": "0x06020000",
                                    "6007h": "0x06020000", "6072h": "0x06020000"}
    assert result["Hip"]["rated_nm"] == 20.0 and result["Knee"]["rated_nm"] == 10.0   # [drives]
    assert result["Hip"]["max_torque_permille"] is None and result["Hip"]["limit_nm"] == 50.0
    assert w.drives[1].get(0x1006) == 10000                          # the AKD has 1006h


def test_one_drive_without_1019h_turns_the_sync_counter_off_for_both():
    w = Wire(("exohil", "akd"))
    result = configure(w.master, settings())
    assert not result["sync_counter"]
    assert w.drives[1].get(0x1019) == 0                # took 240 first, then 0 again (before its 1006h)
    assert w.drives[1].get(0x1006) == 10000


def test_1019h_changes_only_while_1006h_is_0():
    w = Wire()
    w.master.write(1, 0x1006, 0, 10000)
    with pytest.raises(SdoError, match=r"1019h:00 = 240 refused: abort 0x08000022"):
        w.master.write(1, 0x1019, 0, 240)


def test_a_missing_required_object_ends_the_boot_in_one_line_naming_node_object_and_abort():
    no_torque_actual = DriveProfile("broken", "no 6077h", absent=frozenset({0x6077}))
    w = Wire(("exohil", no_torque_actual))
    with pytest.raises(ConfigError) as info:
        configure(w.master, settings())
    assert str(info.value) == ("node 2: 6077h (torque actual value) is missing (abort 0x06020000): required for "
                               "cyclic synchronous torque with heartbeat")
    assert w.drives[1].get(0x6060) == 0 and w.drives[1].get(0x1016, 1) == 0    # nothing written, nothing armed


def test_a_period_the_drive_cannot_take_is_refused_not_skipped():
    w = Wire(("minimal", "minimal"))
    with pytest.raises(ConfigError, match=r"node 1: SDO write 60C2h:02 = -4 refused: abort 0x06090030"):
        configure(w.master, settings(ts_s=0.0005))                # 0.5 ms: not a whole millisecond


@pytest.mark.parametrize("rule, accepted", [("hold", True), ("gait", False), ("none", True)])
def test_a_clamp_below_the_limit_is_accepted_only_if_it_covers_the_plan_s_need(rule, accepted):
    need = {"hold": (24.0, 9.0), "gait": (26.4, 9.1), "none": (0.0, 0.0)}[rule]
    w = Wire(("minimal", "minimal"))
    if accepted:
        assert configure(w.master, settings(need_nm=need, rule=rule))["Hip"]["limit_nm"] == 25.0
    else:
        with pytest.raises(ConfigError, match=r"node 1: 6072h accepts at most 1000 ‰ = 25 N·m of the rated 25 N·m: "
                                              r"below the hip torque limit 50 N·m and below the 26.4 N·m"):
            configure(w.master, settings(need_nm=need, rule=rule))


def profile_scenario(tmp_path, profile: str) -> "Path":
    """The packaged scenario of the profile (``model/scenarios/drives_*.toml``) cut to one gait
    cycle: the minimal drives rated at the firmware's limits, so that 1000 ‰ holds them."""
    import tomllib
    from importlib import resources
    path = tmp_path / f"{profile}.toml"
    text = "[gait]\ncycles = 1\n"
    if profile != "exohil":
        packaged = resources.files("exohil.model.scenarios").joinpath(f"drives_{profile}.toml").read_text()
        assert tomllib.loads(packaged)["drives"]["profile"] == profile
        text += packaged
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def profile_runs(tmp_path_factory):
    """One lock-step rehearsal of a gait cycle per profile, the plant kept 2 × the drives'
    heartbeat consumer time after the firmware ended."""
    from exohil.bus.connect import BusConfig
    from exohil.scenario.loader import load_scenario
    from exohil.tools.rig.options import Recording, RehearsalOptions
    from exohil.tools.rig.rehearsal import rehearse
    runs = {}
    for profile in PROFILES:
        tmp = tmp_path_factory.mktemp(profile)
        path = profile_scenario(tmp, profile)
        scenario = load_scenario(path)
        result = rehearse(scenario, RehearsalOptions(BusConfig(None, None, None, "embedded"), tmp / "run", str(path),
                                                     recording=Recording(rerun=False),
                                                     linger_s=2 * scenario.drives.controller_timeout_s))
        runs[profile] = (scenario, tmp / "run", result)
    return runs


@pytest.mark.parametrize("profile", list(PROFILES))
def test_the_default_rehearsal_completes_on_every_profile_and_no_drive_faults_after_the_end(profile_runs, profile):
    scenario, out, result = profile_runs[profile]
    fw = json.loads((out / "firmware.json").read_text())
    assert fw["state"] == "DONE" and fw["faults"] == "" and fw["cycles"] == 1000, fw["faults"]
    assert fw["consumers_disarmed"] == {"nodes": [1, 2], "problems": []}
    plant = result["plant"]
    assert plant["emcy_sent"] == 0, plant["torque_off"]      # no heartbeat fault 1 s after the end
    assert not [t for t in plant["torque_off"] if t["reason"] == "controller heartbeat lost"]
    assert all(plant["end_sequence"][j]["orderly"] for j in ("Hip", "Knee"))
    mu = {j: result["controllers"]["eso_mpc"][j]["mu_deg"] for j in ("hip", "knee")}
    reference = {j: profile_runs["exohil"][2]["controllers"]["eso_mpc"][j]["mu_deg"] for j in ("hip", "knee")}
    assert all(abs(mu[j] - reference[j]) <= 0.1 * reference[j] for j in mu), (mu, reference)
    assert math.isfinite(mu["hip"])


def test_a_drive_whose_torque_actual_lags_one_period_more_does_not_trip_the_mismatch_rule(tmp_path):
    """Over the bus: drives whose 6077h reports the torque of [k−2, k−1) (a slower current loop)."""
    from exohil.bus.connect import BusConfig
    from exohil.scenario.loader import load_scenario
    from exohil.tools.rig.options import Recording, RehearsalOptions
    from exohil.tools.rig.rehearsal import rehearse
    path = tmp_path / "lag.toml"
    path.write_text("[gait]\ncycles = 1\n[drives]\ntorque_report_lag_periods = 1\n")
    rehearse(load_scenario(path), RehearsalOptions(BusConfig(None, None, None, "embedded"), tmp_path / "run", str(path),
                                                   recording=Recording(rerun=False)))
    fw = json.loads((tmp_path / "run" / "firmware.json").read_text())
    assert fw["state"] == "DONE" and fw["faults"] == "" and fw["cycles"] == 1000
