"""A node's frames on their way to the bus: sent one by one, or, between ``cork()`` and
``flush()``, gathered and handed over as one burst where the interface takes bursts (our hub:
``UnixBus.send_burst``, one system call and one wake-up of the hub for the lot; every other
python-can interface: the frames one by one, in the same order). The order on the wire is the
order of ``send`` calls either way; a frame sent while nothing is corked first flushes what is
pending. The per-cycle frames of the firmware (its RPDO1 pair; its diagnostics with the next
SYNC) and of the plant (its TPDOs of a SYNC) go so (``docs/bus.md``, "Budget").

``send_stage``: the budget stage the system call is charged to (``record/stage_budget.py``).
"""
from __future__ import annotations

from exohil.record.stage_budget import NullBudget


class Outbox:
    def __init__(self, bus, budget=None, send_stage: int = 0):
        self.attach(bus)
        self.budget = budget or NullBudget()
        self.send_stage = send_stage
        self.pending: list = []
        self.corked = False

    def attach(self, bus) -> None:
        """The bus the frames go to (a node built before it joins the bus gets it later)."""
        self.bus = bus
        self._burst = getattr(bus, "send_burst", None)

    def send(self, frame) -> None:
        if self.corked:
            self.pending.append(frame)
            return
        if self.pending:
            self.pending.append(frame)
            self.flush()
            return
        was = self.budget.enter(self.send_stage)
        try:
            self.bus.send(frame)
        finally:
            self.budget.enter(was)

    def cork(self) -> None:
        """Gather the frames sent from now on until ``flush``."""
        self.corked = True

    def flush(self) -> None:
        """Hand over what was gathered (one burst where the bus takes bursts) and uncork."""
        self.corked = False
        if not self.pending:
            return
        frames, self.pending = self.pending, []
        was = self.budget.enter(self.send_stage)
        try:
            if self._burst is not None and len(frames) > 1:
                self._burst(frames)
            else:
                for frame in frames:
                    self.bus.send(frame)
        finally:
            self.budget.enter(was)
