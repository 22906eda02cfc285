"""Frame faults of the scenario's ``[fault]`` (``model/fault_params.py``), applied by the process
that sends the message, to its own outgoing frames of that message from ``at_cycle`` for
``cycles`` cycles:

- ``drop``: each frame is lost with ``probability``;
- ``delay``: each is sent ``delay_s`` later (wall clock);
- ``duplicate``: each is sent twice;
- ``corrupt``: its payload is replaced by random bytes of the same length (a faulty node whose
  frames pass the CAN CRC: the bus itself drops the frames that fail it);
- ``wrong_dlc``: its payload loses its last byte.
"""
from __future__ import annotations

import random

from exohil.bus.frames import with_data
from exohil.model.fault_params import FRAME_FAULTS, FaultParams, HitLog


class FrameFaults:
    def __init__(self, params: FaultParams, frame_id: int | None):
        """``frame_id``: the ID of the frames hit, or ``None`` when this process does not send them."""
        self.p = params
        self.frame_id = frame_id if params.kind in FRAME_FAULTS else None
        self.rng = random.Random(params.seed)
        self.log = HitLog()

    def outgoing(self, frame, k: int) -> list[tuple[float, object]]:
        """What goes on the bus for ``frame`` sent in cycle ``k``: (delay s, frame) pairs."""
        p = self.p
        if self.frame_id is None or frame.arbitration_id != self.frame_id or not p.active(k):
            return [(0.0, frame)]
        if p.kind == "drop":
            if self.rng.random() < p.probability:
                self.log.hit(k)
                return []
            return [(0.0, frame)]
        self.log.hit(k)
        if p.kind == "delay":
            return [(p.delay_s, frame)]
        if p.kind == "duplicate":
            return [(0.0, frame), (0.0, with_data(frame, frame.data))]
        if p.kind == "corrupt":
            return [(0.0, with_data(frame, bytes(self.rng.randrange(256) for _ in frame.data)))]
        return [(0.0, with_data(frame, frame.data[:-1]))]                  # wrong_dlc


def route(faults: "FrameFaults", frame, k: int, send, delayed: "DelayedFrames", now: float) -> None:
    """``frame`` of cycle ``k`` through ``faults``: sent at once with ``send``, or queued in
    ``delayed`` (the delay fault), or not at all (a drop)."""
    for delay, out in faults.outgoing(frame, k):
        if delay > 0:
            delayed.add(now + delay, out)
        else:
            send(out)


class DelayedFrames:
    """The delay fault's queue: frames with the monotonic time they are due."""

    def __init__(self):
        self.pending: list[tuple[float, object]] = []

    def add(self, due: float, frame) -> None:
        self.pending.append((due, frame))

    def due(self, now: float) -> list:
        ready = [f for t, f in self.pending if t <= now]
        if ready:
            self.pending = [(t, f) for t, f in self.pending if t > now]
        return ready


def frame_id_sent_by(codec, params: FaultParams, sender_prefix: str | tuple[str, ...]) -> int | None:
    """The frame ID a frame fault hits, if the message's sender in the DBC starts with
    ``sender_prefix`` ("Controller", or the plant's "Drive" and "TorqueSensor"), else ``None``."""
    if params.kind not in FRAME_FAULTS:
        return None
    m = codec.message(params.message_name)
    return m.frame_id if any(s.startswith(sender_prefix) for s in m.senders) else None
