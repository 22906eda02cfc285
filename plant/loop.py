"""The plant's loop on the bus: frames in (the receive queue drained before the timers look at
the clock), the drives' heartbeats and the sensor's out, the heartbeat consumer; and the scenario
it ran, written beside its outputs for a run by hand.
"""
from __future__ import annotations

import time
from pathlib import Path


from exohil.dbc.cia402 import (JOINTS, NmtState)
from exohil.bus.node_process import IdleCollector

from exohil.plant.node import PlantNode
from exohil.plant.node_constants import DECODE, DRAIN_MAX, TIMERS, WAIT, log


def write_scenario_text(out: Path, scenario_path: str | None) -> None:
    """The scenario as run, ``OUT/scenario.toml``, unless the run's orchestrator wrote it: a run by
    hand's directory then says what ran (``exohil analyse``)."""
    from exohil.scenario.loader import scenario_text
    target = out / "scenario.toml"
    if target.exists():
        return
    try:
        target.write_text(scenario_text(scenario_path))
    except OSError as err:            # a full disk: the run goes on; analyse then needs --scenario
        log.error("error: %s not written: %s", target, err.strerror or err)


def serve(node: PlantNode, bus, scenario, stop: dict, collector: IdleCollector | None = None) -> None:
    """The plant's loop: frames in (the receive queue drained before the timers look at the
    clock, so a stall does not make queued heartbeats look late), heartbeats out, consumer.
    ``collector``: the start-up's objects frozen; real time: garbage collected only once a
    SYNC's answers are out (automatic collection off), lock-step: by the interpreter."""
    if collector:
        collector.start()
    handled_syncs = node.syncs_seen
    for j in JOINTS:
        node.send_heartbeat(j, NmtState.BOOT_UP)
    if node.sensor is not None:
        node.sensor.boot_up()
    next_hb = {j: 0.0 for j in JOINTS}      # each drive's next heartbeat, by its 1017h
    next_sensor_hb = 0.0
    budget = node.budget
    while not stop["now"]:
        node.flush()                        # nothing gathered waits through a receive
        budget.enter(WAIT)
        frame = bus.recv(timeout=0.01)
        for _ in range(DRAIN_MAX):          # bounded: a babbling node must not starve the timers
            if frame is None:
                break
            budget.enter(DECODE)
            node.on_frame(frame, time.monotonic())
            budget.enter(WAIT)
            frame = bus.recv(timeout=0.0)
        budget.enter(TIMERS)
        now = time.monotonic()
        node.release_delayed(now)
        for j, d in node.drives.items():
            period = node.producer_s[j]
            if period and now >= next_hb[j]:
                node.send_heartbeat(j, d.nmt)
                next_hb[j] = now + period
        if node.sensor is not None and now >= next_sensor_hb:
            node.sensor.heartbeat()
            next_sensor_hb = now + scenario.torque_sensor.heartbeat_period_s
        node.check_controller(now)
        if collector and not collector.automatic and node.syncs_seen != handled_syncs:   # this SYNC's TPDOs are out
            handled_syncs = node.syncs_seen
            collector.collect(max(node.k, 0))
