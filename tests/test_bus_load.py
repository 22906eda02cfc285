"""The bus load from the DBC follows the scenario's period (bus/load.py, ``load_at_period``):
at 2 ms and at 10 ms it agrees with the load of a lock-step run's own log (docs/bus.md)."""
import pytest

from exohil.bus.codec import load_database
from exohil.bus.connect import BusConfig
from exohil.bus.load import load_at_period, load_from_dbc, sent_every_sync
from exohil.scenario.loader import load_scenario
from exohil.tools.rig.rehearsal import rehearse
from exohil.tools.rig.options import Recording, RehearsalOptions

pytestmark = [pytest.mark.slow, pytest.mark.bus]   # docs/architecture.md, "Tests"


def test_every_sync_message_scales_with_the_period_and_the_diagnostics_keep_their_cycle_time():
    db = load_database()
    at_10, at_2 = load_at_period(db, 1_000_000, 0.01), load_at_period(db, 1_000_000, 0.002)
    # the DBC's cycle times are those of the default period
    assert at_2["load_nominal_pct"] == pytest.approx(load_from_dbc(db, 1_000_000)["load_nominal_pct"])
    per_sync_bits = sum(47 + 8 * m.length for m in db.messages if m.cycle_time and sent_every_sync(m.name))
    # at 2 ms only the per-SYNC messages are 5 times as frequent; the diagnostics stay at 10/100 ms
    assert at_2["bits_per_s_nominal"] - at_10["bits_per_s_nominal"] == pytest.approx(per_sync_bits * (500 - 100))
    assert {m.name for m in db.messages if sent_every_sync(m.name)} >= {"SYNC", "RPDO1_Hip", "TPDO1_Knee"}


@pytest.mark.parametrize("ts_s", [0.01, 0.002])
def test_the_dbc_load_at_the_period_is_within_10_percent_of_the_logged_load(tmp_path, ts_s):
    path = tmp_path / "s.toml"
    path.write_text(f"[run]\nts_s = {ts_s}\n[controller]\nname = \"pid\"\n[gait]\ncycles = 1\n")
    scenario = load_scenario(path).with_cycles(800)
    result = rehearse(scenario, RehearsalOptions(BusConfig(None, None, None, "embedded"), tmp_path / "run", str(path),
                                                 recording=Recording(rerun=False)))
    bus = result["bus"]
    logged, dbc = bus["from_log"]["load_nominal_pct"], bus["from_dbc"]["load_nominal_pct"]
    assert bus["from_dbc"]["ts_s"] == ts_s
    assert abs(dbc - logged) <= 0.1 * logged, (dbc, logged)
