"""The fault matrix of ``exohil faults`` (pure): each row a fault, how it is injected, when it
becomes observable and the reactions that pass (docs/faults.md).

Three ways in:
- ``plant`` / ``firmware``: the scenario's ``[fault]`` section, acted on by the process that sends
  the message (bus/frame_faults.py: drop, delay, duplicate, corrupt, wrong DLC) or by the plant
  (plant/faults.py: encoder and drive faults);
- ``node``: a third python-can node on the same bus (tools/rig/fault_injector.py): a second SYNC
  producer, an RTR, a babbling node, a second master's RPDO1 and NMT, spoofed TPDO1;
- ``signal``: a signal to a process of the rig (firmware, plant, or the bus server, which for
  these rows runs as a process of its own).

``detect_cycles``: the cycles after the fault that its rule may take to see it (e.g. three
missed samples before a feedback timeout); ``detect_s``: the same for a rule on the wall clock
(a heartbeat timeout). A row passes when its ending is one of ``endings`` and, unless the run
completed, torque is zero within ``ZERO_WITHIN_CYCLES`` cycles of the fault becoming observable.
"""
from __future__ import annotations

import dataclasses
import math
import signal
from dataclasses import dataclass, field

ZERO_WITHIN_CYCLES = 3
FAULT_AT_S = 1.5               # mid-swing of the first gait cycle (simulated s)


def fault_cycle(ts_s: float) -> int:
    """The control cycle k every row's fault starts at, at control period ``ts_s``."""
    return round(FAULT_AT_S / ts_s)
RIDE = ("completed",)
SAFE = ("safe state",)
SAFE_OR_RIDE = ("safe state", "completed")


@dataclass(frozen=True)
class FaultCase:
    name: str
    fault: str                         # what happens
    how: str                           # "plant", "node" or "signal"
    expected: str                      # the reaction, in words
    endings: tuple[str, ...]           # endings that pass
    plant_fault: dict = field(default_factory=dict)     # [fault] keys for "plant" (at_cycle: the campaign's)
    action: tuple = ()                 # the injector's action for "node" / "signal"
    detect_cycles: int = 0
    detect_s: float = 0.0
    ci: bool = False                   # in the CI subset (tests/test_fault_campaign.py)
    external_bus: bool = False         # the bus server as a process of its own
    linger_s: float = 0.0              # keep the plant up this long after the firmware ended
    gait_cycles: int = 2               # run length (gait cycles of 2 s)
    observable_by_detection: bool = False   # only the reaction is judged: from the firmware's detection
    scenario_extra: str = ""           # TOML added to the row's scenario (e.g. the torque sensor)
    sensor_losses: int = 0             # the torque sensor's feed-forward must be withdrawn at least this often
    reference_motion_deg: float = 0.0  # seen only once the knee's reference moved this far over detect_cycles
    peak_check: bool = False           # a run that completes keeps |torque| within the fault-free run's peak
    crash_reaction: bool = False       # metrics.json crash: both drives off by their consumer, EMCY 0x8130

    @property
    def plant_dead(self) -> bool:
        """The plant is gone (killed or stopped): torque cannot be measured in its trace."""
        return self.how == "signal" and self.action[1] == "plant" and self.action[2] in (signal.SIGKILL,
                                                                                        signal.SIGTERM)


def _plant(name, fault, expected, endings, detect_cycles=0, ci=False, **keys):
    return FaultCase(name, fault, "plant", expected, endings, plant_fault=dict(keys),
                     detect_cycles=detect_cycles, ci=ci)


def _node(name, fault, expected, endings, action, detect_cycles=0, ci=False):
    return FaultCase(name, fault, "node", expected, endings, action=action, detect_cycles=detect_cycles, ci=ci)


def _signal(name, fault, expected, endings, target, sig, resume_s=0.0, **row):
    """A row that sends ``sig`` to ``target`` (SIGCONT ``resume_s`` after, if > 0); ``row``:
    ``detect_cycles``, ``detect_s``, ``ci``."""
    detect_cycles = row.get("detect_cycles", 0)
    detect_s, ci = row.get("detect_s", 0.0), row.get("ci", False)
    linger = 2 * detect_s + 0.5 if target == "firmware" else 0.0    # the drives' consumer must get its time
    return FaultCase(name, fault, "signal", expected, endings, action=("signal", target, sig, resume_s),
                     detect_cycles=detect_cycles, detect_s=detect_s, ci=ci, external_bus=target == "bus",
                     linger_s=linger)


@dataclass(frozen=True)
class Allowances:
    """The detection allowances the rows are judged by, from the supervisor's and the drives'
    settings: ``gate_deg`` the innovation gate one period after a sample, hip and knee
    (``firmware.supervisor.innovation_gate_deg``), for the spoofs just inside it; ``crash_s``
    when the drives must react to a dead firmware in lock-step, after its last heartbeat
    (``tools.rig.run_analysis.crash_reaction_s``)."""
    missed_cycles_to_safe: int = 3
    implausible_to_safe: int = 3
    pdo_errors_to_safe: int = 3
    consumer_s: float = 0.5                 # the drives' heartbeat consumer time
    drive_hb_s: float = 0.5                 # the firmware's timeout on a drive's heartbeat
    torque_mismatch_cycles: int = 3
    frozen_samples: int = 21
    feedback_timeout_s: float = 0.5
    frozen_reference_deg: float = 0.5
    gate_deg: tuple[float, float] = (0.13, 0.28)
    crash_s: float = 2.1


def build_matrix(allowances: Allowances = Allowances()) -> list[FaultCase]:
    """The rows, with the detection ``allowances`` of the scenario's supervisor settings."""
    (missed_cycles_to_safe, implausible_to_safe, pdo_errors_to_safe, consumer_s, drive_hb_s, torque_mismatch_cycles,
     frozen_samples, feedback_timeout_s, frozen_reference_deg, gate_deg, crash_s) = dataclasses.astuple(allowances)
    miss, impl, pdo = missed_cycles_to_safe - 1, implausible_to_safe - 1, pdo_errors_to_safe - 1
    late_windows = math.ceil(1.0 / feedback_timeout_s)     # delay_1s: windows that time out before stale data
    rows = []
    for message, who, why, endings_small in (
            ("TPDO1", "the knee drive's TPDO1", f"safe state on {missed_cycles_to_safe} misses in a row", RIDE),
            ("TPDO2", "the knee drive's TPDO2 (velocity; the firmware does not use it)", "nothing to see", RIDE),
            ("RPDO1", "the firmware's RPDO1 to the knee", "the drive keeps the last target; safe state if "
             f"torque actual strays {torque_mismatch_cycles} cycles", SAFE_OR_RIDE),
            ("SYNC", "the firmware's SYNC", f"no answers: safe state on {missed_cycles_to_safe} in a row",
             SAFE_OR_RIDE),
            ("HB_Controller", "the firmware's heartbeat", f"the drives fault after {consumer_s:g} s without one",
             SAFE_OR_RIDE)):
        for pct in (1, 10, 50):
            endings = endings_small if pct == 1 else (RIDE if message == "TPDO2" else SAFE_OR_RIDE)
            rows.append(FaultCase(
                f"drop_{message.lower()}_{pct}pct", f"{who} lost with probability {pct} %", "plant" if message in (
                    "TPDO1", "TPDO2") else "firmware", ("ride through" if pct == 1 else "ride through, or ") + (
                    "" if pct == 1 else why), endings,
                plant_fault={"kind": "drop", "message": message, "probability": pct / 100},
                detect_cycles=miss if message == "TPDO1" else 0, observable_by_detection=message not in ("TPDO1",
                                                                                                      "TPDO2"),
                ci=(message == "TPDO1" and pct == 50)))
    rows += [
        _plant("drop_all", "TPDO1 knee lost from the fault on", "feedback timeout → safe state", SAFE,
               detect_cycles=miss, kind="drop", probability=1.0),
        _plant("delay_20ms", "TPDO1 knee 20 ms late (wall clock)", "ride through (inside the feedback window)",
               SAFE_OR_RIDE, detect_cycles=miss, kind="delay", delay_s=0.02),
        FaultCase("delay_rpdo1_20ms", "the firmware's RPDO1 to the knee 20 ms late", "firmware", "the drive "
                  "applies each target one SYNC late: ride through, or torque mismatch → safe state", SAFE_OR_RIDE,
                  plant_fault={"kind": "delay", "message": "RPDO1", "delay_s": 0.02},
                  observable_by_detection=True),
        _plant("delay_1s", "TPDO1 knee 1 s late", f"{late_windows} windows time out, then stale answers: torque "
               f"actual ≠ the command in force for {torque_mismatch_cycles} cycles → safe state", SAFE,
               detect_cycles=late_windows + torque_mismatch_cycles - 1, kind="delay", delay_s=1.0),
        # when each copy lands against the firmware's windows depends on when the processes run in
        # lock-step: at 2 ms the rule saw the fault 2, 3 and 5 cycles after its third window in
        # three runs of this row (two more cycles allowed; docs/faults.md)
        _plant("duplicate", "every TPDO1 knee sent twice", f"surplus TPDO1 → PDO sequence after {pdo_errors_to_safe} "
               "windows → safe state", SAFE, detect_cycles=pdo + 2, kind="duplicate", ci=True),
        _plant("corrupt", "TPDO1 knee payload random (passes the CRC)", "statusword / plausibility rules → safe state",
               SAFE, kind="corrupt"),
        _plant("wrong_dlc", "TPDO1 knee one byte short", "frame ignored → feedback timeout → safe state", SAFE,
               detect_cycles=miss, kind="wrong_dlc"),
        _plant("encoder_jump", "knee encoder offset by 20° (slipped)", f"implausible step rejected → fault after "
               f"{implausible_to_safe} → safe state", SAFE, detect_cycles=impl, kind="encoder_jump", jump_deg=20.0,
               ci=True),
        # one bad sample: the probes of issue 24 (1.5° hip, 3° knee, inside the old plausibility
        # bound) and one just inside the innovation gate on each joint
        *(dataclasses.replace(_plant(f"encoder_glitch_{j}", f"one {j} sample {deg:g}° off", "outside the innovation "
                                     "gate: rejected as a missed sample; ride through without a kick beyond the "
                                     "gait's own peak", RIDE, kind="encoder_jump", joint=j, jump_deg=deg, cycles=1,
                                     ci=j == "hip"), peak_check=True)
          for j, deg in (("hip", 1.5), ("knee", 3.0))),
        *(dataclasses.replace(_plant(f"encoder_glitch_{j}_in_gate", f"one {j} sample {0.9 * g:.3f}° off (0.9 of "
                                     "the innovation gate)", "accepted: the command-step rule holds a step beyond "
                                     "its bound; no torque beyond the gait's own peak, or the safe state", SAFE_OR_RIDE,
                                     kind="encoder_jump", joint=j, jump_deg=round(0.9 * g, 4), cycles=1),
                              peak_check=True)
          for j, g in zip(("hip", "knee"), gate_deg)),
        dataclasses.replace(_plant("encoder_freeze", "knee encoder frozen at its value", f"same count for "
                                   f"{frozen_samples} samples while the reference moves → safe state", SAFE,
                                   detect_cycles=frozen_samples - 1, kind="encoder_freeze", ci=True),
                            reference_motion_deg=frozen_reference_deg),
        _plant("emcy_over_current", "knee drive faults, EMCY 0x2310 over-current", "EMCY → safe state in that "
               "cycle", SAFE, kind="drive_emcy", emcy_code=0x2310, ci=True),
        _plant("emcy_following_error", "hip drive faults, EMCY 0x8611 following error", "EMCY → safe state", SAFE,
               kind="drive_emcy", joint="hip", emcy_code=0x8611),
        _plant("drive_fault_silent", "knee drive faults, no EMCY on the bus", "statusword Fault → safe state", SAFE,
               kind="drive_fault", emcy_code=0x6100),
        FaultCase("drive_heartbeat_loss", "the knee drive's heartbeat stops", "plant",
                  f"drive heartbeat older than {drive_hb_s:g} s → safe state", SAFE,
                  plant_fault={"kind": "drop", "message": "HB", "probability": 1.0},
                  detect_s=drive_hb_s, gait_cycles=8),          # long enough in wall time for the timeout
        _node("duplicate_sync", "a second SYNC from another node", "SYNC conflict → safe state", SAFE,
              ("frames", "sync"), ci=True),
        _node("rtr_on_sync", "an RTR frame on 0x080", "ignored (not a SYNC)", RIDE, ("frames", "rtr"), ci=True),
        _node("babbling_node", "a node sends ID 0x001 at full rate for 0.5 s", "frames ignored; ride through, or "
              "safe state if feedback starves", SAFE_OR_RIDE, ("babble", 0.5), detect_cycles=miss),
        _node("foreign_rpdo", "a second master sends RPDO1 knee (enable, 500 ‰) at 100 Hz for 0.3 s",
              "foreign command → safe state; the drive's quick stop is not undone", SAFE, ("foreign_rpdo", 0.3),
              ci=True),
    ]
    for joint, node in (("hip", 1), ("knee", 2)):
        for cmd in ("stop", "pre_operational", "reset"):
            rows.append(_node(f"nmt_{cmd}_{joint}", f"another node sends NMT {cmd.replace('_', '-')} to the "
                              f"{joint} drive (node {node})", "foreign command → safe state; the drive faults "
                              "or resets without torque", SAFE, ("nmt", cmd, node), ci=(cmd == "stop" and node == 2)))
    rows += [
        _node("spoof_tpdo_out_of_range", "a spoofed TPDO1 hip at 150° after a SYNC", "surplus answer → sample "
              "rejected; ride through", SAFE_OR_RIDE, ("spoof", 150.0)),
        _node("spoof_tpdo_jump", "a spoofed TPDO1 hip at 60° (a 40° jump) after a SYNC", "sample rejected; ride "
              "through without a torque kick", SAFE_OR_RIDE, ("spoof", 60.0), ci=True),
        _signal("kill_plant", "SIGKILL to the plant", f"feedback timeout after {missed_cycles_to_safe} cycles → "
                "safe state", SAFE, "plant", signal.SIGKILL, detect_cycles=miss),
        _signal("term_plant", "SIGTERM to the plant", "the plant ends, writes its outputs; feedback timeout → "
                "safe state", SAFE, "plant", signal.SIGTERM, detect_cycles=miss),
        dataclasses.replace(_signal("kill_firmware", "SIGKILL to the firmware", f"the drives' heartbeat consumer "
                                    f"({consumer_s:g} s, in lock-step once the SYNCs stopped for {crash_s:g} s) "
                                    "faults them: EMCY 0x8130, torque off", ("firmware killed",),
                                    "firmware", signal.SIGKILL, detect_s=crash_s, ci=True), crash_reaction=True),
        _signal("term_firmware", "SIGTERM to the firmware", "zero torque, drives released in order", ("stopped",),
                "firmware", signal.SIGTERM),
        _signal("stop_firmware_50ms", "SIGSTOP to the firmware for 50 ms", "ride through", RIDE, "firmware",
                signal.SIGSTOP, 0.05),
        _signal("stop_firmware_500ms", "SIGSTOP to the firmware for 500 ms", f"ride through, or the drives' "
                f"consumer ({consumer_s:g} s) faults them → safe state", SAFE_OR_RIDE, "firmware", signal.SIGSTOP,
                0.5, detect_s=consumer_s),
        _signal("stop_plant_50ms", "SIGSTOP to the plant for 50 ms", "ride through", RIDE, "plant", signal.SIGSTOP,
                0.05),
        _signal("stop_plant_500ms", "SIGSTOP to the plant for 500 ms", "ride through, or safe state on a drive "
                "heartbeat timeout", SAFE_OR_RIDE, "plant", signal.SIGSTOP, 0.5, detect_s=drive_hb_s),
        _signal("kill_bus_server", "SIGKILL to the bus server", "both processes see the bus lost: the firmware "
                "reports it, the drives fault (no heartbeat)", ("bus lost",), "bus", signal.SIGKILL, ci=True),
        _signal("term_bus_server", "SIGTERM to the bus server", "it closes every connection: bus lost on both "
                "sides, the drives fault", ("bus lost",), "bus", signal.SIGTERM),
        _signal("stop_bus_server_50ms", "SIGSTOP to the bus server for 50 ms", "ride through", SAFE_OR_RIDE, "bus",
                signal.SIGSTOP, 0.05, detect_s=drive_hb_s),
        _signal("stop_bus_server_500ms", "SIGSTOP to the bus server for 500 ms", "every node stalls: ride "
                f"through, or a heartbeat timeout ({min(consumer_s, drive_hb_s):g} s) → safe state", SAFE_OR_RIDE,
                "bus", signal.SIGSTOP, 0.5, detect_s=min(consumer_s, drive_hb_s)),
    ]
    sensor = dict(scenario_extra=SENSOR_SCENARIO, sensor_losses=1, endings=RIDE)
    rows += [
        dataclasses.replace(_plant("sensor_silent", "the torque sensor's TPDO1 lost for 100 cycles", "feed-forward "
                                   "held, withdrawn after 3 missing samples (ESO-only, faded, no stop), back after "
                                   "20 good ones", RIDE, kind="drop", message="TPDO1_Sensor", cycles=100, ci=True),
                            **sensor),
        dataclasses.replace(_plant("sensor_heartbeat_loss", "the torque sensor's heartbeat stops", f"sensor heartbeat "
                                   f"older than {drive_hb_s:g} s: feed-forward withdrawn, no stop", RIDE, kind="drop",
                                   message="HB_Sensor"), gait_cycles=8, **sensor),
        dataclasses.replace(_plant("sensor_saturated", "the torque sensor reports every reading saturated",
                                   "readings rejected: feed-forward withdrawn after 3, no stop", RIDE,
                                   kind="sensor_saturated"), **sensor),
    ]
    return rows


SENSOR_SCENARIO = '[controller]\nname = "eso_mpc_sensor"\n[torque_sensor]\npresent = true\n'

