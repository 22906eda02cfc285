"""Replay: the firmware's control cycle run again on the frames a rehearsal recorded, its
commands compared with the recorded ones (the regression test a firmware change needs).

The same :class:`FirmwareNode` as the firmware process (supervisor, missed-sample handling,
the control law in float or the fixed-point integer model, the ‰ quantisation) is fed, window
by window, the frames the other nodes sent: each SYNC of a control cycle (a window whose
DIAG_Status says RUNNING) opens a window, the drives' frames before the firmware's first RPDO1
of that window are handed to it, then the cycle runs and its RPDO1 frames are compared byte
for byte with the recorded ones. The drives' rated torque and encoder resolution come from the
SDO answers in the log, as the firmware read them. Pure but for reading the log.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from exohil.bus.codec import Codec
from exohil.bus.units import permille_to_torque
from exohil.dbc.cia402 import JOINTS, ControllerState
from exohil.firmware.node import FirmwareNode, reference_for
from exohil.firmware.registry import scenario_controller

SENT_BY_FIRMWARE = ("SYNC", "NMT", "HB_Controller")


@dataclass
class ReplayResult:
    cycles: int = 0                           # control cycles replayed
    first_difference: dict | None = None      # cycle, joint, recorded and replayed ‰
    differences: int = 0                      # cycles whose commands differ
    drive_units: dict = field(default_factory=dict)

    @property
    def identical(self) -> bool:
        return self.cycles > 0 and self.differences == 0


def windows(frames, codec: Codec):
    """The log as SYNC windows: [(SYNC frame, [(frame, name, values)], running)] in order. The
    firmware's state is the last DIAG_Status's, carried over the windows without one (DIAG_Status
    goes every 10 ms: every fifth window at 2 ms). A window is running when a DIAG_Status in it
    says RUNNING (the last cycle's window also holds the final DONE), or when it has none and
    the last one before it said RUNNING."""
    out, current, running = [], None, False
    for frame in frames:
        decoded = codec.decode(frame)
        if decoded is None:
            continue
        name, values = decoded
        if name == "SYNC":
            current = (frame, [], {"carried": running, "said": set()})
            out.append(current)
        elif current is not None:
            current[1].append((frame, name, values))
            if name == "DIAG_Status":
                running = int(values["DiagState"]) == ControllerState.RUNNING
                current[2]["said"].add(running)
    return [(sync, items, True in flag["said"] or (not flag["said"] and flag["carried"])) for sync, items, flag in out]


def drive_units(frames, codec: Codec) -> dict:
    """{joint: {"rated_nm", "counts_per_rev"}} from the SDO upload answers of 6076h and 608Fh,
    each where the drive had it (a drive without one: the scenario's value stays)."""
    seen: dict = {j: {} for j in JOINTS}
    for frame in frames:
        decoded = codec.decode(frame)
        if decoded is None or not decoded[0].startswith("SDO_Tx_"):
            continue
        j, v = decoded[0][7:], decoded[1]
        if int(v[f"SdoCommand_{j}"]) & 0xE0 == 0x40:                  # upload answer
            seen[j][(int(v[f"SdoIndex_{j}"]), int(v[f"SdoSubindex_{j}"]))] = int(v[f"SdoData_{j}"])
    units = {}
    for j, objects in seen.items():
        units[j] = {}
        if (0x6076, 0) in objects:
            units[j]["rated_nm"] = objects[(0x6076, 0)] / 1000.0
        if (0x608F, 1) in objects:
            units[j]["counts_per_rev"] = objects[(0x608F, 1)] // max(1, objects.get((0x608F, 2), 1))
    return {j: u for j, u in units.items() if u}


def replay(frames: list, scenario, gains, arith: str) -> ReplayResult:
    codec = Codec()
    cycles = sum(running for _, _, running in windows(frames, codec))
    scenario = scenario.with_cycles(max(1, cycles))         # as long as the recorded run
    sent: list = []
    node = FirmwareNode(scenario, scenario_controller(scenario, gains, arith), codec, sent.append)
    node.reference_rad = reference_for(scenario)
    node.state = "RUNNING"
    result = ReplayResult(drive_units=drive_units(frames, codec))
    for j, units in result.drive_units.items():
        node.rated[j] = units.get("rated_nm", node.rated[j])
        node.cpr[j] = units.get("counts_per_rev", node.cpr[j])
    k = 0
    for sync, items, running in windows(frames, codec):
        if not running:
            if k:                                # the control phase is over (orderly end or safe state)
                break
            for frame, name, _ in items:         # the torque sensor's heartbeat before the run: it is up
                if name == "HB_Sensor":
                    node.on_frame(frame, frame.timestamp)
            continue
        node.send_sync()
        recorded, cycle_ran = {}, False
        for frame, name, values in items:
            if name.startswith("RPDO1_"):
                if not cycle_ran:
                    sent.clear()
                    node.cycle(k, sync.timestamp)
                    cycle_ran = True
                recorded[name[6:]] = bytes(frame.data)
            elif name not in SENT_BY_FIRMWARE and not name.startswith("DIAG_"):
                node.on_frame(frame, frame.timestamp)
        if not cycle_ran:
            break
        replayed = {codec.decode(f)[0][6:]: bytes(f.data) for f in sent if codec.decode(f)[0].startswith("RPDO1_")}
        if replayed != recorded:
            result.differences += 1
            if result.first_difference is None:
                j = next(j for j in JOINTS if replayed.get(j) != recorded.get(j))
                was, now = (_permille(codec, j, d) for d in (recorded.get(j), replayed.get(j)))
                result.first_difference = {
                    "cycle": k, "joint": j, "recorded_permille": was, "replayed_permille": now,
                    "recorded_nm": None if was is None else permille_to_torque(was, node.rated[j]),
                    "replayed_nm": None if now is None else permille_to_torque(now, node.rated[j])}
        k += 1
    result.cycles = k
    return result


def _permille(codec: Codec, joint: str, data: bytes | None) -> int | None:
    """The target torque (‰) of an RPDO1 payload."""
    if data is None:
        return None
    return int(codec.db.get_message_by_name(f"RPDO1_{joint}").decode(data)[f"TargetTorque_{joint}"])
