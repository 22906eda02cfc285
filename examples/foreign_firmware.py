#!/usr/bin/env python3
"""A firmware that is not exohil's: a CANopen master and controller for the rig's two drives,
written from the checklist "What a foreign firmware must do" in docs/bus.md with nothing but
python-can, canopen (``BaseNode402``, its SDO client, its PDO maps, its NMT and SYNC) and the
generated C step through ctypes. No module of exohil is imported.

It boots and configures both drives over SDO (the optional objects treated as CiA 301/402 allow:
an abort 0x06020000 / 0x06090011 is information), remaps their PDOs with canopen's own
``PdoMap.save``, starts them, enables them one CiA 402 step per SYNC, runs the observer + MPC
step every period (SYNC, both TPDO1, the step, both RPDO1) and ends in order (zero torque,
Shutdown, NMT pre-operational, the heartbeat consumers off, a last heartbeat).

Under the rig (the embedded bus, our plant, logger and analysis around it)::

    exohil rehearse --firmware-cmd "{python} examples/foreign_firmware.py --brief {brief}"

The brief (``firmware_brief.json``, written by the rig for the scenario) gives the period, the
node ids, the heartbeat and consumer times, the limits, the fallback units, the reference table
and the compiled C step. The bus comes from ``-i/-c/-b`` or, without them, from python-can's own
configuration (the rig sets ``CAN_INTERFACE`` and ``CAN_CHANNEL``). Exit code 0: the run ended
in order; 1: it failed (one line on stderr, the drives' consumers disarmed first).
"""
from __future__ import annotations

import argparse
import csv
import ctypes
import json
import logging
import math
import signal
import sys
import threading
import time
from pathlib import Path

import can
import canopen
from canopen.profiles.p402 import BaseNode402, State402

NO_OBJECT, NO_SUBINDEX = 0x06020000, 0x06090011       # CiA 301 aborts that mean "this drive has none"
VALUE_TOO_HIGH = 0x06090031
CST = 10                                              # 6060h: cyclic synchronous torque
CW_ENABLED, CW_SHUTDOWN, CW_DISABLE_VOLTAGE, CW_FAULT_RESET = 0x000F, 0x0006, 0x0000, 0x0080
NMT_OPERATIONAL, NMT_PRE_OPERATIONAL = 0x05, 0x7F
MISSES_IN_A_ROW = 3                                   # then the safe state: zero torque, quick stop
SDO_TIMEOUT_S = 1.0         # canopen's default is 0.3 s: a drive on a loaded rehearsal machine may take longer
log = logging.getLogger("foreign_firmware")


class Failure(Exception):
    """Why the run cannot go on (one line)."""


# -- the generated C step ----------------------------------------------------------------------
class CStep:
    """``exohil_step`` of the generated C, with the interface the library describes itself
    (``exohil_lengths``, ``exohil_*_names``, ``exohil_*_frac``)."""

    def __init__(self, path: str):
        self.lib = ctypes.CDLL(path)
        self.n_state, self.n_in, self.n_out, self.n_counters = (ctypes.c_int32 * 4).in_dll(self.lib, "exohil_lengths")
        self.state_names, self.state_frac = self._interface("state", self.n_state)
        self.input_names, self.input_frac = self._interface("input", self.n_in)
        self.output_names, self.output_frac = self._interface("output", self.n_out)
        self.state = (ctypes.c_int32 * self.n_state)()
        self.counters = (ctypes.c_uint32 * self.n_counters)()
        self._in, self._out = (ctypes.c_int32 * self.n_in)(), (ctypes.c_int32 * self.n_out)()
        self._fn = self.lib.exohil_step
        self._fn.restype = None

    def _interface(self, kind: str, n: int) -> tuple[list[str], list[int]]:
        text = ctypes.string_at(ctypes.addressof(ctypes.c_char.in_dll(self.lib, f"exohil_{kind}_names")))
        names = text.decode().split(",") if n else []
        fracs = list((ctypes.c_int8 * max(n, 1)).in_dll(self.lib, f"exohil_{kind}_frac"))[:n]
        return names, fracs

    @staticmethod
    def word(value: float, frac: int) -> int:
        """A value into its Q format: rounded to nearest, saturated to int32."""
        return max(-2 ** 31, min(2 ** 31 - 1, round(value * (1 << frac))))

    def reset(self, values: dict[str, float]) -> None:
        for i, (name, frac) in enumerate(zip(self.state_names, self.state_frac)):
            self.state[i] = self.word(values.get(name, 0.0), frac)
        for i in range(self.n_counters):
            self.counters[i] = 0

    def __call__(self, words) -> list[float]:
        self._in[:] = words
        self._fn(self.state, self.counters, self._in, self._out)
        return [w / (1 << f) for w, f in zip(self._out, self.output_frac)]


def reference_rows(path: str, step: CStep) -> list[tuple[int, ...]]:
    """The reference table as the step's input words, per cycle (its columns named as the
    step's inputs after the two measured angles)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0][1:], rows[1:]
    if header != step.input_names[2:]:
        raise Failure(f"{path}: columns {header[:3]}… do not match the C step's inputs {step.input_names[2:5]}…")
    fracs = step.input_frac[2:]
    return [tuple(step.word(float(v), fr) for v, fr in zip(r[1:], fracs)) for r in body]


# -- the drives ----------------------------------------------------------------------------------
class Drive:
    """One drive: canopen's CiA 402 node, what it reported of its units, what we armed."""

    def __init__(self, name: str, node: BaseNode402, brief: dict):
        self.name, self.node = name, node
        self.rated_nm = brief["rated_torque_nm"][name]
        self.counts_per_rev = brief["encoder_counts_per_rev"]
        self.armed = False                 # 1016h:1 written: its consumer watches our heartbeat
        self.last_cw = CW_DISABLE_VOLTAGE
        self.fresh = False                 # a TPDO1 in this SYNC's window


def optional(what: str, write, fallback: str) -> bool:
    """An optional object's transfer: False (and the fallback logged) when the drive has none."""
    try:
        write()
        return True
    except canopen.SdoAbortedError as err:
        if err.code in (NO_OBJECT, NO_SUBINDEX):
            log.warning("%s: the drive has none (abort 0x%08X): %s", what, err.code, fallback)
            return False
        raise


def take_sync_counter(d: Drive, overflow: int) -> bool:
    """Checklist step 5, on every drive before any 1006h (1019h may change only while 1006h is
    0): whether the drive took 1019h, the SYNC counter's overflow."""
    return optional(f"{d.name} 1019h", lambda: setattr(d.node.sdo[0x1019], "raw", overflow), "SYNC without the counter")


def configure(d: Drive, brief: dict, controller_id: int) -> None:
    """The rest of the boot configuration of docs/bus.md's checklist, steps 2-4 and 6-10."""
    sdo, n = d.node.sdo, d.node.id
    for index in (0x6040, 0x6041, 0x6060, 0x6061, 0x6064, 0x6071, 0x6077):     # required: fail early
        sdo[index].raw
    try:
        d.rated_nm = sdo[0x6076].raw / 1000.0                                   # mN·m
    except canopen.SdoAbortedError as err:
        if err.code not in (NO_OBJECT, NO_SUBINDEX):
            raise
        log.warning("%s: no 6076h; torques in ‰ of %.3g N·m (the brief's)", d.name, d.rated_nm)
    try:
        d.counts_per_rev = sdo[0x608F][1].raw // max(1, sdo[0x608F][2].raw)
    except canopen.SdoAbortedError as err:
        if err.code not in (NO_OBJECT, NO_SUBINDEX):
            raise
        log.warning("%s: no 608Fh; %d counts per revolution (the brief's)", d.name, d.counts_per_rev)
    sdo[0x1017].raw = round(1000 * brief["drive_heartbeat_period_s"])
    sdo[0x1016][1].raw = controller_id << 16 | round(1000 * brief["consumer_timeout_s"])
    d.armed = True
    ts_us = round(1e6 * brief["ts_s"])
    optional(f"{d.name} 1006h", lambda: setattr(sdo[0x1006], "raw", ts_us), "not checked by it")
    if ts_us % 1000 == 0:                         # value · 10^index s, in whole ms where it can
        value, index = ts_us // 1000, -3
    else:
        value, index = ts_us, -6
    try:
        sdo[0x60C2][1].raw, sdo[0x60C2][2].raw = value, index
    except canopen.SdoAbortedError as err:
        if err.code not in (NO_OBJECT, NO_SUBINDEX):
            raise Failure(f"{d.name}: 60C2h = {value}·10^{index} s refused (abort 0x{err.code:08X})") from None
        log.warning("%s: no 60C2h: its own interpolation period", d.name)
    optional(f"{d.name} 6007h", lambda: setattr(sdo[0x6007], "raw", brief["abort_connection_option"]),
             "its own fixed reaction")
    # the PDOs, as CiA 301 remaps them: canopen's PdoMap.save writes COB-ID invalid, type, count 0,
    # the entries, the count, COB-ID valid
    for pdo, cob_id, objects, trans_type in ((d.node.rpdo[1], 0x200 + n, (0x6040, 0x6071), brief["rpdo_transmission_type"]),
                                             (d.node.tpdo[1], 0x180 + n, (0x6041, 0x6064, 0x6077), 1),
                                             (d.node.tpdo[2], 0x280 + n, (0x606C,), 1)):
        pdo.read()
        pdo.clear()
        for index in objects:
            pdo.add_variable(index)
        pdo.cob_id, pdo.trans_type, pdo.enabled = cob_id, trans_type, True
        pdo.save()
    d.node.setup_pdos(upload=False)                # BaseNode402: statusword from TPDO1, controlword to RPDO1
    sdo[0x6060].raw = CST
    for _ in range(10):
        if sdo[0x6061].raw == CST:
            break
        time.sleep(0.01)
    else:
        raise Failure(f"{d.name}: 6061h does not follow 6060h = {CST}")
    limit_nm = brief["torque_limits_nm"][d.name]
    permille = math.ceil(1000 * limit_nm / d.rated_nm)

    def clamp():
        try:
            sdo[0x6072].raw = permille
        except canopen.SdoAbortedError as err:
            if err.code != VALUE_TOO_HIGH:
                raise
            sdo[0x6072].raw = 1000
            log.warning("%s: 6072h = %d ‰ refused; 1000 ‰: the drive clamps at %.3g N·m", d.name, permille,
                        d.rated_nm)
    optional(f"{d.name} 6072h", clamp, "no drive-side clamp")
    d.node.rpdo_pointers[0x6040].raw = CW_DISABLE_VOLTAGE
    d.node.rpdo_pointers[0x6071].raw = 0


# -- the master ------------------------------------------------------------------------------------
class Master:
    def __init__(self, network: canopen.Network, brief: dict, eds: str):
        self.network, self.brief = network, brief
        self.controller_id = brief["nodes"]["controller"]
        self.drives = [Drive(name, BaseNode402(brief["nodes"][name], eds), brief) for name in ("hip", "knee")]
        for d in self.drives:
            network.add_node(d.node)
            d.node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
        self.window = threading.Condition()
        self.sync_counter = None           # 1..240 when every drive took 1019h, else SYNC without data
        self.heartbeat = None
        self.booted: set[int] = set()
        self.next_sync_at = None

    # boot ---------------------------------------------------------------------------------------
    def boot(self, timeout_s: float = 10.0) -> None:
        for d in self.drives:
            d.node.nmt.add_heartbeat_callback(lambda state, n=d.node.id: self._heard(n, state))
        end = time.monotonic() + timeout_s
        while len(self.booted) < len(self.drives):
            if time.monotonic() > end:
                missing = [d.name for d in self.drives if d.node.id not in self.booted]
                raise Failure(f"no boot-up from the {' and '.join(missing)} drive in {timeout_s:g} s")
            self.network.nmt.state = "RESET COMMUNICATION"            # to all: 0x82, 0
            with self.window:
                self.window.wait_for(lambda: len(self.booted) == len(self.drives), timeout=1.0)
        took = [take_sync_counter(d, self.brief["sync_counter_overflow"]) for d in self.drives]
        if all(took):
            self.sync_counter = 0
        else:                              # one without 1019h: SYNC without data, and 0 again on all
            for d, counter in zip(self.drives, took):
                if counter:
                    d.node.sdo[0x1019].raw = 0
        for d in self.drives:
            configure(d, self.brief, self.controller_id)
        for d in self.drives:
            d.node.tpdo[1].add_callback(lambda _map, d=d: self._feedback(d))
        self.network.nmt.state = "OPERATIONAL"                        # to all: 0x01, 0
        self.heartbeat = self.network.send_periodic(0x700 + self.controller_id, [NMT_OPERATIONAL],
                                                    self.brief["controller_heartbeat_period_s"])

    def _heard(self, node_id: int, state: int) -> None:
        if state == 0:                     # boot-up
            with self.window:
                self.booted.add(node_id)
                self.window.notify_all()

    def _feedback(self, d: Drive) -> None:
        with self.window:
            d.fresh = True
            self.window.notify_all()

    # the period ---------------------------------------------------------------------------------
    def sync(self) -> bool:
        """SYNC, then both TPDO1 of its window (in lock-step as soon as they came; in real time
        within the period): whether both came."""
        ts = self.brief["ts_s"]
        if self.brief["realtime"]:
            now = time.monotonic()
            self.next_sync_at = now if self.next_sync_at is None else self.next_sync_at + ts
            if self.next_sync_at > now:
                time.sleep(self.next_sync_at - now)
        with self.window:
            for d in self.drives:
                d.fresh = False
        if self.sync_counter is None:
            self.network.sync.transmit()
        else:
            self.sync_counter = self.sync_counter % self.brief["sync_counter_overflow"] + 1
            self.network.sync.transmit(self.sync_counter)
        wait_s = 0.8 * ts if self.brief["realtime"] else 1.0
        with self.window:
            return self.window.wait_for(lambda: all(d.fresh for d in self.drives), timeout=wait_s)

    def command(self, d: Drive, controlword: int, torque_nm: float = 0.0) -> None:
        d.last_cw = controlword
        d.node.rpdo_pointers[0x6040].raw = controlword
        d.node.rpdo_pointers[0x6071].raw = max(-32768, min(32767, round(1000 * torque_nm / d.rated_nm)))
        d.node.rpdo[1].transmit()

    def enable(self, max_periods: int = 100) -> None:
        """CiA 402, one step per SYNC (type-1 RPDOs act at the next SYNC); returns at the first
        SYNC that finds both drives in Operation enabled: that SYNC is k = 0."""
        for _ in range(max_periods):
            both = self.sync()
            states = {d.name: d.node.state for d in self.drives}
            if both and all(s == "OPERATION ENABLED" for s in states.values()):
                return
            for d in self.drives:
                if not d.fresh:                          # its window missed: the last word again
                    self.command(d, d.last_cw)
                elif states[d.name] == "OPERATION ENABLED":
                    self.command(d, CW_ENABLED)
                elif states[d.name] == "FAULT":          # the rising edge of bit 7
                    self.command(d, CW_FAULT_RESET if d.last_cw == CW_DISABLE_VOLTAGE else CW_DISABLE_VOLTAGE)
                else:
                    nxt = State402.next_state_indirect(states[d.name])
                    self.command(d, State402.TRANSITIONTABLE.get((states[d.name], nxt), CW_DISABLE_VOLTAGE))
        raise Failure(f"the drives did not reach Operation enabled in {max_periods} SYNC periods: {states}")

    # the run ----------------------------------------------------------------------------------
    def joint_angles_rad(self) -> tuple[float, float]:
        return tuple(2 * math.pi * d.node.tpdo_values[0x6064] / d.counts_per_rev for d in self.drives)

    def run(self, step: CStep, rows: list, cycles: int) -> None:
        """Cycle k = 0 … cycles−1: the law on this SYNC's angles, both RPDO1, the next SYNC."""
        hip, knee = self.joint_angles_rad()             # the step's inputs y_hip, y_knee: the joint angles
        theta, phi = hip, hip - knee                    # its state: the absolute angles, θ = q_h, φ = q_h − q_k
        first = dict(zip(step.input_names[2:], (w / (1 << f) for w, f in zip(rows[0], step.input_frac[2:]))))
        start = {}
        for joint, y in (("hip", theta), ("knee", phi)):
            r0 = first.get(f"{joint}_r", 0.0)           # the law regulates the error to r(k), if it has r
            start.update({f"{joint}_z1": y, f"{joint}_y_prev": y, f"{joint}_x1_prev": y - r0})
        step.reset(start)
        fy = step.input_frac[:2]
        misses = 0
        for k in range(min(cycles, len(rows))):
            if k:
                if self.sync():
                    misses = 0
                    hip, knee = self.joint_angles_rad()
                else:                                   # hold the last angles; three in a row: stop
                    misses += 1
                    if misses >= MISSES_IN_A_ROW:
                        for d in self.drives:
                            self.command(d, 0x0002)     # quick stop
                        raise Failure(f"cycle {k}: {MISSES_IN_A_ROW} SYNC windows in a row without both TPDO1")
            torques = step((CStep.word(hip, fy[0]), CStep.word(knee, fy[1])) + rows[k])
            for d, torque in zip(self.drives, torques[:2]):
                self.command(d, CW_ENABLED, torque)

    # the end ----------------------------------------------------------------------------------
    def end(self) -> None:
        """Zero torque, Shutdown (each at a SYNC), NMT pre-operational, consumers off, the last
        heartbeat."""
        for cw in (CW_ENABLED, CW_SHUTDOWN):
            for d in self.drives:
                self.command(d, cw, 0.0)
            self.sync()
        for d in self.drives:
            self.network.send_message(0x000, [0x80, d.node.id])    # NMT enter pre-operational
        self.disarm()
        self.stop_heartbeat()

    def disarm(self) -> None:
        for d in self.drives:
            if d.armed:
                try:
                    d.node.sdo[0x1016][1].raw = 0
                    d.armed = False
                except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as err:
                    log.error("%s: 1016h:1 = 0 failed: %s", d.name, err)

    def stop_heartbeat(self) -> None:
        if self.heartbeat is not None:
            self.heartbeat.stop()
            self.heartbeat = None
            self.network.send_message(0x700 + self.controller_id, [NMT_PRE_OPERATIONAL])


def stop_by_signal(*_) -> None:
    raise KeyboardInterrupt


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="a foreign CANopen master + observer/MPC firmware for the exohil rig")
    p.add_argument("--brief", required=True, help="the rig's firmware_brief.json ({brief})")
    p.add_argument("--eds", help="the drives' EDS (default: drive.eds beside the brief)")
    p.add_argument("-i", "--interface", help="python-can interface (default: python-can's configuration)")
    p.add_argument("-c", "--channel", help="python-can channel")
    p.add_argument("-b", "--bitrate", type=int, help="bit rate")
    args = p.parse_args(argv)
    signal.signal(signal.SIGTERM, stop_by_signal)       # the rig stops a run so: end as on Ctrl-C
    logging.basicConfig(level=logging.WARNING, format="foreign firmware: %(levelname)s: %(message)s")
    try:
        brief = json.loads(Path(args.brief).read_text())
    except (OSError, ValueError) as err:
        print(f"error: --brief {args.brief}: {err}", file=sys.stderr)
        return 1
    if not brief.get("c_library"):
        print(f"error: the brief's controller {brief.get('controller')!r} has no generated C step", file=sys.stderr)
        return 1
    step = CStep(brief["c_library"])
    rows = reference_rows(brief["reference"], step)
    eds = args.eds or str(Path(args.brief).with_name("drive.eds"))
    bus = {k: v for k, v in (("interface", args.interface), ("channel", args.channel), ("bitrate", args.bitrate)) if v}
    network = canopen.Network()
    network.connect(**bus)
    master = Master(network, brief, eds)
    code = 1
    try:
        master.boot()
        print("foreign firmware: drives configured and started", file=sys.stderr, flush=True)
        master.enable()
        print("foreign firmware: both drives in Operation enabled (k = 0)", file=sys.stderr, flush=True)
        master.run(step, rows, brief["cycles"])
        master.end()
        print(f"foreign firmware: {brief['cycles']} cycles, ended in order", file=sys.stderr, flush=True)
        code = 0
    except (Failure, canopen.SdoAbortedError, canopen.SdoCommunicationError, canopen.nmt.NmtError,
            can.CanError, OSError) as err:
        print(f"error: {err}", file=sys.stderr, flush=True)
        master.disarm()                    # an armed consumer would fault the drive after our last heartbeat
        master.stop_heartbeat()
    except KeyboardInterrupt:              # SIGINT: released in order
        master.disarm()
        master.stop_heartbeat()
        code = 130
    finally:
        network.disconnect()
    return code


if __name__ == "__main__":
    sys.exit(main())
