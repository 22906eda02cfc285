"""Bus load of classic CAN frames (pure): from the DBC's cycle times and from a frame log.

Frame length with 11-bit IDs, n data bytes, including the 3-bit interframe space:
47 + 8n bits nominal, 55 + 10n with worst-case bit stuffing (Davis, Burns, Bril, Lukkien,
Real-Time Systems 35, 2007; Linux ``include/linux/can/length.h``; see
``docs/sources.md, "CANopen (CiA 301 / CiA 402) and the Kollmorgen AKD"``).
"""
from __future__ import annotations

from collections import Counter


def frame_bits(data_bytes: int, worst_case: bool = False) -> int:
    return 55 + 10 * data_bytes if worst_case else 47 + 8 * data_bytes


def load_from_rates(frames: list[tuple[str, int, float]], bitrate: int) -> dict:
    """Load of ``frames`` = [(name, data bytes, frames per second)] at ``bitrate`` (bit/s)."""
    nominal = sum(rate * frame_bits(n) for _, n, rate in frames)
    worst = sum(rate * frame_bits(n, True) for _, n, rate in frames)
    return {"bitrate": bitrate, "bits_per_s_nominal": nominal, "bits_per_s_worst": worst,
            "load_nominal_pct": 100.0 * nominal / bitrate, "load_worst_pct": 100.0 * worst / bitrate,
            "frames_per_s": sum(rate for _, _, rate in frames)}


#: the DBC messages of the torque sensor node and of the firmware's report on it: on the bus only
#: when the scenario has the sensor (``[torque_sensor] present``)
SENSOR_MESSAGES = ("TPDO1_Sensor", "HB_Sensor", "DIAG_Sensor")


def load_from_dbc(database, bitrate: int, cycle_scale: float = 1.0, exclude=()) -> dict:
    """Load of every periodic DBC message at its GenMsgCycleTime (× ``cycle_scale``), but those
    named in ``exclude``."""
    frames = [(m.name, m.length, 1000.0 / (m.cycle_time * cycle_scale))
              for m in database.messages if m.cycle_time and m.name not in exclude]
    return load_from_rates(frames, bitrate)


#: the messages sent at every SYNC (CiA 301: the SYNC itself, and the PDOs of transmission type 1)
PER_SYNC_PREFIXES = ("SYNC", "TPDO1_", "TPDO2_", "RPDO1_")


def sent_every_sync(name: str) -> bool:
    return name == "SYNC" or name.startswith(PER_SYNC_PREFIXES[1:])


def load_at_period(database, bitrate: int, ts_s: float, heartbeat_s: dict | None = None, exclude=()) -> dict:
    """Load of the DBC's periodic messages as the rig sends them at the SYNC period ``ts_s``:
    SYNC and the PDOs every SYNC; the diagnostics at their GenMsgCycleTime in whole periods
    (``max(1, round(cycle / Ts))``, as the firmware sends them); each heartbeat at
    ``heartbeat_s[name]`` (its producer time, s) or else its cycle time. The DBC's cycle times
    are for the default Ts = 2 ms; at another period :func:`load_from_dbc` alone would miss the scale."""
    heartbeat_s = heartbeat_s or {}
    frames = []
    for m in database.messages:
        if not m.cycle_time or m.name in exclude:
            continue
        if sent_every_sync(m.name):
            period = ts_s
        elif m.name in heartbeat_s:
            period = heartbeat_s[m.name]
        elif m.name.startswith("HB_"):
            period = m.cycle_time / 1000.0
        else:
            period = max(1, round(m.cycle_time / (1000.0 * ts_s))) * ts_s
        frames.append((m.name, m.length, 1.0 / period))
    return load_from_rates(frames, bitrate)


def load_from_counts(count: Counter, span_s: float, bitrate: int) -> dict:
    """Load of a recorded log from its frame counts by (arbitration id, data bytes) over
    ``span_s`` (what a single pass over a long log keeps, instead of every frame); also the
    frames per ID."""
    if not count:
        return {**load_from_rates([], bitrate), "duration_s": 0.0, "frames": 0, "frames_by_id": {}}
    span = span_s if span_s > 0 else 1.0
    rates = [(f"0x{i:03X}", n, c / span) for (i, n), c in count.items()]
    by_id = Counter()
    for (i, _), c in count.items():
        by_id[f"0x{i:03X}"] += c
    return {**load_from_rates(rates, bitrate), "duration_s": span, "frames": sum(count.values()),
            "frames_by_id": dict(sorted(by_id.items()))}
