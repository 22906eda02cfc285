"""Faults injected inside the plant process (pure): frame faults on what the drives send, and
encoder and drive faults. One fault per run, chosen by the scenario's ``[fault]`` section (and
so by ``exohil faults``, which writes that section for its rows).

Frame faults act on the plant's outgoing frames of one message (``message`` of ``joint``, e.g.
TPDO1 of the knee), from cycle ``at_cycle`` for ``cycles`` cycles (0: to the end of the run):

- ``drop``: each such frame is lost with ``probability``;
- ``delay``: each is sent ``delay_s`` later (wall clock) than the drive produced it;
- ``duplicate``: each is sent twice;
- ``corrupt``: its payload is replaced by random bytes of the same length (a faulty node whose
  frames pass the CAN CRC: the bus itself drops frames that fail it);
- ``wrong_dlc``: its payload loses its last byte.

Sensor and drive faults: ``encoder_freeze`` (the joint's position stays at its value of
``at_cycle``), ``encoder_jump`` (it is offset by ``jump_deg`` from ``at_cycle`` on, as a slipped
encoder), ``drive_emcy`` (the drive faults with ``emcy_code`` and sends the EMCY: 0x2310
over-current, 0x8611 following error), ``drive_fault`` (the drive faults with no EMCY on the bus).
"""
from __future__ import annotations

import random
from dataclasses import dataclass

from bus.frames import with_data
from model.fields import check_ranges, param

FRAME_FAULTS = ("drop", "delay", "duplicate", "corrupt", "wrong_dlc")
PLANT_FAULTS = ("encoder_freeze", "encoder_jump", "drive_emcy", "drive_fault")
FAULT_KINDS = ("none", *FRAME_FAULTS, *PLANT_FAULTS)
HIT_CYCLES_KEPT = 10_000


@dataclass(frozen=True)
class FaultParams:
    kind: str = param("none", doc="the fault injected in the plant process (plant/faults.py; none = a good run)",
                      choices=FAULT_KINDS)
    at_cycle: int = param(100, doc="first control cycle k of the fault", lo=0, hi=10_000_000)
    cycles: int = param(0, doc="how many cycles it lasts (0: to the end of the run)", lo=0, hi=10_000_000)
    joint: str = param("knee", doc="the joint whose drive, encoder or frames are hit", choices=("hip", "knee"))
    message: str = param("TPDO1", doc="frame faults: the joint's message that is hit",
                         choices=("TPDO1", "TPDO2", "HB", "EMCY"))
    probability: float = param(1.0, doc="drop: probability that one frame is lost", lo=0, hi=1)
    delay_s: float = param(0.02, doc="delay: how much later each frame is sent (s, wall clock)", lo=0, hi=10)
    jump_deg: float = param(20.0, doc="encoder_jump: offset of the position from at_cycle on (deg)",
                            lo=-360, hi=360)
    emcy_code: int = param(0x2310, doc="drive_emcy / drive_fault: the error code (0x2310 over-current, "
                                       "0x8611 following error)", lo=1, hi=0xFFFF)
    seed: int = param(1, doc="seed of the drop and corrupt draws", lo=0, hi=2**31 - 1)

    def __post_init__(self):
        check_ranges(self)


class FaultInjector:
    """The plant's side of one ``[fault]``: asked per frame, per encoder sample and per SYNC."""

    def __init__(self, params: FaultParams, frame_id: int | None):
        self.p = params
        self.frame_id = frame_id              # the ID of the frames a frame fault hits
        self.rng = random.Random(params.seed)
        self.frozen: int | None = None
        self.hits = 0                         # frames, samples or drives the fault acted on
        self.hit_cycles: list[int] = []       # the cycles it acted in (the first HIT_CYCLES_KEPT)
        self.fired = False

    def _hit(self, k: int) -> None:
        self.hits += 1
        if (not self.hit_cycles or self.hit_cycles[-1] != k) and len(self.hit_cycles) < HIT_CYCLES_KEPT:
            self.hit_cycles.append(k)

    def active(self, k: int) -> bool:
        p = self.p
        return p.kind != "none" and k >= p.at_cycle and (p.cycles == 0 or k < p.at_cycle + p.cycles)

    def outgoing(self, frame, k: int) -> list[tuple[float, object]]:
        """What goes on the bus for ``frame`` sent in cycle ``k``: (delay s, frame) pairs."""
        p = self.p
        if p.kind not in FRAME_FAULTS or frame.arbitration_id != self.frame_id or not self.active(k):
            return [(0.0, frame)]
        if p.kind == "drop":
            if self.rng.random() < p.probability:
                self._hit(k)
                return []
            return [(0.0, frame)]
        self._hit(k)
        if p.kind == "delay":
            return [(p.delay_s, frame)]
        if p.kind == "duplicate":
            return [(0.0, frame), (0.0, with_data(frame, frame.data))]
        if p.kind == "corrupt":
            return [(0.0, with_data(frame, bytes(self.rng.randrange(256) for _ in frame.data)))]
        return [(0.0, with_data(frame, frame.data[:-1]))]                    # wrong_dlc

    def encoder(self, joint: str, counts: int, k: int, counts_per_deg: float) -> int:
        """The position (counts) the joint's drive reports in cycle ``k``."""
        p = self.p
        if joint != p.joint or p.kind not in ("encoder_freeze", "encoder_jump") or not self.active(k):
            return counts
        self._hit(k)
        if p.kind == "encoder_jump":
            return counts + round(p.jump_deg * counts_per_deg)
        if self.frozen is None:
            self.frozen = counts
        return self.frozen

    def drive_fault(self, k: int) -> tuple[str, int, bool] | None:
        """(joint, code, send the EMCY) once, at ``at_cycle``, for the drive faults."""
        p = self.p
        if p.kind not in ("drive_emcy", "drive_fault") or self.fired or not self.active(k):
            return None
        self.fired = True
        self._hit(k)
        return p.joint, p.emcy_code, p.kind == "drive_emcy"

    def report(self) -> dict:
        return {"kind": self.p.kind, "at_cycle": self.p.at_cycle, "hits": self.hits, "hit_cycles": self.hit_cycles}
