"""The firmware loop's timing: the receive pump (frames drained before the clock is read),
the heartbeat's period, the SYNC instants (lock-step: after the answers; real time: by the wall
clock, spinning the last 0.3 ms) and the feedback window."""
from __future__ import annotations

import time



from exohil.firmware.node_constants import DECODE, DRAIN_MAX, LOOP, SENSOR_GRACE_S, SPIN_S, WAIT



class LoopClock:
    """When frames are read and SYNCs sent: the receive pump, the heartbeat's period, the wait for
    a SYNC instant and for its feedback window, and the real-time figures; methods of :class:`Loop`."""

    def pump(self, until: float, done=lambda: False) -> None:
        """Receive frames until ``until`` (monotonic s) or ``done()``; keep the heartbeat going."""
        budget = self.node.budget
        while not self.stop:
            self.node.flush()                              # nothing gathered waits through a receive
            budget.enter(LOOP)
            now = time.monotonic()
            for frame in self.node.delayed.due(now):       # the delay fault's frames
                self.node.bus_send(frame)
            if now >= self.next_hb:
                self.node.send_heartbeat()
                self.next_hb = now + self.s.supervisor.heartbeat_period_s
            if done() or now >= until:
                return
            budget.enter(WAIT)
            frame = self.bus.recv(timeout=max(0.0, min(until - now, 0.005)))
            if frame is not None:
                budget.enter(DECODE)
                self.node.on_frame(frame, time.monotonic())

    def drain(self) -> None:
        """Read every frame already queued, with the SYNC window closed: a TPDO1 among them came
        before the SYNC about to go out, so it is counted late (``late_feedback_frames``) and can
        never be taken for that SYNC's answer (a stalled drive's answer to the last SYNC would
        otherwise shift every later sample by one period). Bounded by ``DRAIN_MAX`` frames."""
        self.node.window_open = False
        budget = self.node.budget
        for _ in range(DRAIN_MAX):
            budget.enter(WAIT)
            frame = self.bus.recv(timeout=0.0)
            if frame is None:
                return
            budget.enter(DECODE)
            self.node.on_frame(frame, time.monotonic())

    def heartbeat_now(self) -> None:
        """Send the heartbeat at once (our NMT state changed) and restart its period. The drives'
        heartbeat consumers start monitoring at the first heartbeat they receive (CiA 301), so
        one must reach them before they are operational."""
        self.node.send_heartbeat()
        self.next_hb = time.monotonic() + self.s.supervisor.heartbeat_period_s

    def wait_until(self, instant: float) -> None:
        """Receive until ``SPIN_S`` before ``instant``, then spin on the clock to it."""
        while time.monotonic() < instant - SPIN_S and not self.stop:
            self.pump(instant - SPIN_S)
        while time.monotonic() < instant:
            pass

    def sync_and_wait(self, scheduled: float | None, wait_s: float | None = None, slot: float | None = None,
                      owed=None, after_sync=None) -> float:
        """SYNC (at ``scheduled`` in real time), then receive until both TPDO1 are in, an alarm
        (EMCY, a foreign frame) ends the wait, or ``wait_s`` (default: the feedback window).
        ``slot``: the instant this SYNC was due (its lateness is measured against it).
        ``owed``: the joints whose answer is owed (the safe state's hold: the drives still
        NMT-operational); the wait then ends when those are in, whatever the alarms.
        ``after_sync``: work done once the SYNC is out, before any frame is read (lock-step: the
        last cycle's recording, while the plant integrates)."""
        if scheduled is not None:
            self.wait_until(scheduled)
        now = time.monotonic()
        if slot is not None:
            self.node.sync_lateness_us = self.timing.sync_sent(now, slot)
        self.drain()                 # what is queued now came before this SYNC: never its answer
        self.node.send_sync()
        if after_sync is not None:
            after_sync()
        wait = self.s.supervisor.feedback_timeout_s if wait_s is None else wait_s
        if self.realtime:
            wait = min(wait, 0.8 * self.s.run.ts_s)
        if owed is None:
            self.pump(now + wait, lambda: self.node.have_feedback() or bool(self.node.alarms))
        else:
            self.pump(now + wait, lambda: all(j in self.node.feedback for j in owed))
        if self.node.expects_sensor_sample():      # it may queue behind the drives' frames
            until = now + wait if self.realtime else min(now + wait, time.monotonic() + SENSOR_GRACE_S)
            self.pump(until, lambda: self.node.sensor_sample is not None)
        return now

    def timing_summary(self, os_policy: list[str]) -> dict:
        """The real-time loop's own figures for firmware.json (empty in lock-step)."""
        if not self.realtime:
            return {}
        return {**self.timing.summary(), "os_policy": os_policy, "spin_s": SPIN_S,
                "gc": {"collections_by_generation": self.gc.runs, "periods_without_time_to_collect": self.gc_skipped},
                "recording_dropped": getattr(self.rec, "dropped", 0)}
