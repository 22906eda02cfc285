"""``exohil faults``: the fault matrix (tools/rig/fault_matrix.py) over the real two-process rig, one
rehearsal per row, and the verdict of each row from what the run left behind: the plant's ground
truth (when torque went to zero, the largest torque after the fault), the firmware's report (the
ending and its faults), the child processes' stderr (tracebacks) and every output file."""
from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomli_w

from exohil.bus.embedded import DEFAULT_TRANSPORT
from exohil.bus.connect import BusConfig
from exohil.bus.recorder import read_log
from exohil.firmware.registry import FIXED_POINT
from exohil.tools.rig.junit import Case, write_junit
from exohil.tools.rig.errors import RunError
from exohil.tools.rig.fault_injector import Injector, diag_cycle
from exohil.tools.rig.fault_matrix import ZERO_WITHIN_CYCLES, FaultCase, fault_cycle
from exohil.tools.rig.options import RehearsalOptions, RunHooks
from exohil.tools.rig.rehearsal import rehearse
from exohil.scenario.loader import RunParams, load_scenario



@dataclass
class RowResult:
    case: FaultCase
    fault_cycle: int | None = None
    observable_cycle: int | None = None
    ending: str = ""
    faults: list = field(default_factory=list)
    cycles_to_zero: int | None = None
    ms_to_zero: float | None = None
    max_torque_after_nm: tuple | None = None
    outputs_complete: bool = False
    missing_outputs: list = field(default_factory=list)
    tracebacks: int = 0
    wall_s: float = 0.0
    problems: list = field(default_factory=list)
    injector: dict = field(default_factory=dict)     # how far behind the run it was, its bus error if any
    frames_dropped_by_hub: int | None = None
    gait_peak_nm: tuple | None = None                # a peak-checked row: the fault-free run's peak |torque|

    @property
    def passed(self) -> bool:
        return not self.problems

    def to_dict(self) -> dict:
        c = self.case
        return {"name": c.name, "fault": c.fault, "how": c.how, "expected": c.expected, "at_cycle": self.fault_cycle,
                "observable_cycle": self.observable_cycle,
                "ending": self.ending, "faults": self.faults, "cycles_to_zero_torque": self.cycles_to_zero,
                "ms_to_zero_torque": None if self.ms_to_zero is None else round(self.ms_to_zero, 1),
                "max_abs_torque_after_nm": self.max_torque_after_nm, "outputs_complete": self.outputs_complete,
                "missing_outputs": self.missing_outputs, "tracebacks": self.tracebacks,
                "wall_s": round(self.wall_s, 2), "passed": self.passed, "problems": self.problems,
                "injector": self.injector, "frames_dropped_by_hub": self.frames_dropped_by_hub,
                "gait_peak_nm": self.gait_peak_nm}


def scenario_text(case: FaultCase, base: str = "") -> str:
    """The row's scenario: ``base`` (a scenario file's text, ``exohil faults --scenario``) with the
    row's own sections over it, key by key; a fault of the plant or firmware starts at the
    campaign's fault time in cycles of the row's period."""
    lines = [f"[gait]\ncycles = {case.gait_cycles}\n"]
    if case.plant_fault:
        ts_s = tomllib.loads(base).get("run", {}).get("ts_s", RunParams().ts_s) if base else RunParams().ts_s
        lines.append("[fault]")
        for key, value in {"at_cycle": fault_cycle(ts_s), **case.plant_fault}.items():
            lines.append(f"{key} = {json.dumps(value)}")
    text = "\n".join(lines) + "\n" + case.scenario_extra
    if not base:
        return text
    return tomli_w.dumps(merged(tomllib.loads(base), tomllib.loads(text)))


def merged(base: dict, over: dict) -> dict:
    """``over`` laid on ``base``: tables merged key by key, any other value replaced."""
    out = dict(base)
    for key, value in over.items():
        out[key] = merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def start_bus_server(transport: str = DEFAULT_TRANSPORT):
    """``python -m exohil.bus.serve`` as a process of the campaign; (process, the BusConfig of its clients)."""
    proc = subprocess.Popen([sys.executable, "-m", "exohil.bus.serve", "--transport", transport],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    where = proc.stdout.readline().strip()
    if not where.startswith("ws://127.0.0.1:" if transport == "remote" else "exohil-"):
        proc.kill()
        raise RunError(f"the bus server did not start (printed {where!r})")
    return proc, BusConfig(transport, where, None, "flags")         # a transport is its clients' interface


def run_row(case: FaultCase, out: Path, config: BusConfig, base: str = "", arith: str = "float") -> RowResult:
    """One row: its scenario (over ``base``, a scenario file's text), the rehearsal with the
    injector (the firmware in ``arith`` where the row's controller has a fixed-point form,
    else float64), the verdict."""
    out.mkdir(parents=True, exist_ok=True)
    for old in out.iterdir():
        if old.is_file():
            old.unlink()
    path = out / "scenario.toml"
    path.write_text(scenario_text(case, base))
    scenario = load_scenario(path)
    server = None
    if case.external_bus:
        server, config = start_bus_server(config.transport if config.is_embedded else "remote")
    injector = Injector(case, fault_cycle(scenario.run.ts_s), server.pid if server else None) if case.how in ("node", "signal") else None
    start = time.monotonic()
    try:
        row_arith = arith if scenario.controller.name in FIXED_POINT else "float"
        rehearse(scenario, RehearsalOptions(config, out, str(path), row_arith, budget_s=120.0, linger_s=case.linger_s),
                 RunHooks(during=injector))
    except RunError:
        pass                               # a fault ending: the verdict reads what the run wrote
    finally:
        if server is not None and server.poll() is None:
            server.terminate()
            server.wait(10)
    result = evaluate(case, out, scenario, injector.report if injector else {})
    result.wall_s = time.monotonic() - start
    return result


#: the least time a rule on the wall clock (a process or the bus gone) gets to zero torque: the
#: three cycles of 10 ms it had before the default period became 2 ms, whose 6 ms a loaded
#: runner misses (measured 6.8-15.7 ms for kill_bus_server at 2 ms)
WALL_FLOOR_S = 0.03


def evaluate(case: FaultCase, out: Path, scenario, injected: dict) -> RowResult:
    r = RowResult(case)
    ts = scenario.run.ts_s
    metrics = _json(out / "metrics.json")
    fw, plant = metrics.get("firmware", {}), _json(out / "plant.json")
    codes = metrics.get("exit_codes", {})
    r.ending = metrics.get("ending", {}).get("kind", "no metrics.json")
    if codes.get("firmware") == -signal.SIGKILL:
        r.ending = "firmware killed"
    elif fw.get("state") == "STOPPED":
        r.ending = "stopped"
    r.faults = fw.get("fault_list", [])
    r.frames_dropped_by_hub = metrics.get("bus", {}).get("frames_dropped_by_hub")
    if case.how in ("plant", "firmware"):
        r.fault_cycle = scenario.fault.at_cycle
    else:
        # the cycle the fault was on the wire (the bus log's order); the injector's own estimate
        # (the cycle after the last DIAG_Disturbance it read) where the log does not show it
        wire = wire_cycle(out, injected.get("first_frame"))
        r.fault_cycle = wire if wire is not None else injected.get("cycle")
        r.injector = {k: injected[k] for k in ("behind_cycles", "bus_error", "cycle") if k in injected}
        if not injected.get("injected"):
            r.problems.append(f"not injected: {injected.get('error', 'unknown')}")
    hit_cycles = plant.get("fault", {}).get("hit_cycles", []) + fw.get("fault", {}).get("hit_cycles", [])
    r.observable_cycle = observable_cycle(case, r.fault_cycle, hit_cycles, fw.get("safe_since_cycle"),
                                          knee_reference_deg(scenario) if case.reference_motion_deg else None)
    trace = np.load(out / "plant_trace.npz") if (out / "plant_trace.npz").exists() else None
    if trace is not None and r.fault_cycle is not None and len(trace["k"]):
        after = trace["k"] >= r.fault_cycle
        applied = trace["applied_nm"]
        if after.any():
            r.max_torque_after_nm = tuple(round(float(x), 2) for x in np.abs(applied[after]).max(axis=0))
        nonzero = np.flatnonzero(np.any(applied != 0.0, axis=1) & after)
        last = int(trace["k"][nonzero[-1]]) if len(nonzero) else r.fault_cycle - 1
        if last < int(trace["k"][-1]) and r.observable_cycle is not None and r.ending != "completed":
            r.cycles_to_zero = last + 1 - r.observable_cycle
            r.ms_to_zero = 1000.0 * r.cycles_to_zero * ts
    wall_fault = (injected.get("wall_s") or plant.get("fault", {}).get("first_hit_wall_s")
                  or fw.get("fault", {}).get("first_hit_wall_s"))
    offs = [e for e in plant.get("torque_off", []) if wall_fault and e["wall_s"] >= wall_fault]
    if (case.detect_s or case.how == "signal") and offs and r.ending != "completed":
        r.ms_to_zero = 1000.0 * (offs[0]["wall_s"] - wall_fault)       # wall clock, from the fault
        if case.detect_s:
            r.cycles_to_zero = None                 # a wall-clock rule: lock-step cycles say nothing here
    r.missing_outputs = missing_outputs(out, case, codes)
    r.outputs_complete = not r.missing_outputs
    r.tracebacks = sum(p.read_text(errors="replace").count("Traceback") for p in out.glob("*.stderr.txt"))
    if case.peak_check:
        r.gait_peak_nm = gait_peak_nm(scenario)
    if case.crash_reaction:
        r.problems += crash_problems(metrics.get("crash"), ts)
    judge(r, ts, fw, scenario.actuators.limits_nm)
    return r


#: a peak-checked row may exceed the fault-free run's peak by this fraction of the torque limit
#: (the ‰ rounding on the wire and the lock-step run against the in-process one)
PEAK_ALLOWANCE = 0.02


def gait_peak_nm(scenario) -> tuple[float, float]:
    """The gait's own peak |torque| (N·m, hip and knee): the scenario without its fault, run
    in-process as the drives apply it (‰ on the wire, their RPDO timing)."""
    from exohil.model.fault_params import FaultParams
    from exohil.tools.rig.closed_loop import run_closed_loop
    clean = scenario.with_section(fault=FaultParams())
    trace = run_closed_loop(clean, permille_torque=True)
    return tuple(round(float(x), 2) for x in np.nanmax(np.abs(trace.applied_nm), axis=0))


def crash_problems(crash: dict | None, ts: float) -> list[str]:
    """A crash rehearsal's record (metrics.json ``crash``) against what the drives must do: each
    sends EMCY 0x8130 (heartbeat error) and turns its torque off within its consumer time of the
    firmware's last heartbeat (in lock-step after the SYNCs' silence the drives allow first,
    ``expected_ms``), plus the wall-clock floor of the rows on the wall clock."""
    if not crash:
        return ["no crash record in metrics.json (the rehearsal did not see the firmware crash)"]
    budget_ms = crash["expected_ms"] + 1000 * max(ZERO_WITHIN_CYCLES * ts, WALL_FLOOR_S)
    problems = []
    for j, d in crash["drives"].items():
        if d is None:
            problems.append(f"the {j} drive's torque did not go off after the crash")
        elif d["emcy"] != "0x8130" or d["ms_after_last_heartbeat"] is None or d["ms_after_last_heartbeat"] > budget_ms:
            problems.append(f"the {j} drive: EMCY {d['emcy']}, torque off {d['ms_after_last_heartbeat']} ms after the "
                            f"last heartbeat; expected 0x8130 within {budget_ms:.0f} ms")
    return problems


#: the hub stamps a frame as it forwards it, after the injector's clock read before sending: a
#: frame stamped before that (less this slack, s) is not the injected one
WIRE_STAMP_SLACK_S = 0.001


def wire_cycle(out: Path, first_frame) -> int | None:
    """The firmware cycle a fault's first frame (``[id, data hex, remote, wall time it was sent]``:
    a frame like it that came before, e.g. the firmware's own SYNC, is not it) came on the wire in,
    from the bus log's order: after the firmware's DIAG_Disturbance of cycle k (sent at the end of
    cycle k) and n SYNCs, it is in cycle k + max(1, n) (before SYNC k + 1 or in its window, the
    firmware meets it in cycle k + 1). None when the log does not show it."""
    from exohil.bus.codec import Codec
    from exohil.bus.recorder import SYNC_ID, find_log, read_log
    log = find_log(out)
    if not first_frame or log is None:
        return None
    fid, data, remote, sent_wall_s = first_frame
    codec = Codec()
    k = syncs = None
    try:
        for msg in read_log(log):
            if (msg.arbitration_id == fid and bytes(msg.data).hex() == data and msg.is_remote_frame == remote
                    and k is not None and msg.timestamp >= sent_wall_s - WIRE_STAMP_SLACK_S):
                return k + max(1, syncs)
            cycle = diag_cycle(codec, msg)
            if cycle is not None:
                k, syncs = cycle, 0
            elif msg.arbitration_id == SYNC_ID and not msg.is_remote_frame and syncs is not None:
                syncs += 1
    except (ValueError, OSError, EOFError):        # a log cut mid-line: the injector's estimate stands
        return None
    return None


def knee_reference_deg(scenario) -> list[float]:
    """The knee's planned flexion per cycle (deg), as the firmware's reference table has it."""
    from exohil.model.reference import build_reference
    ref = build_reference(scenario)
    return [math.degrees(ref.sample(k * scenario.run.ts_s)[0][1]) for k in range(scenario.run.periods(ref.duration_s))]


def observable_cycle(case: FaultCase, fault_cycle: int | None, hit_cycles: list[int],
                     detected: int | None = None, knee_deg: list[float] | None = None) -> int | None:
    """The cycle the fault's rule can first see it: for a fault in the plant, the end of the
    first run of ``detect_cycles + 1`` cycles it acted in (a random drop is seen when enough
    drops come in a row); otherwise ``detect_cycles`` after the fault. A rule that also needs
    the reference to move (``reference_motion_deg``, a frozen encoder) sees it at the first such
    cycle where the knee's reference ``knee_deg`` moved that far over ``detect_cycles``. A
    firmware that reacted sooner (its safe state, ``detected``, at or after the fault but
    before that cycle, by another rule) saw it then."""
    if case.observable_by_detection:
        return detected
    if case.how not in ("plant", "firmware"):
        return None if fault_cycle is None else fault_cycle + case.detect_cycles
    hits, run = set(hit_cycles), case.detect_cycles + 1
    seen = next((k for k in sorted(hits) if all(k - i in hits for i in range(run))), None)
    if seen is not None and knee_deg:
        n = case.detect_cycles
        seen = next((k for k in range(seen, len(knee_deg)) if k - n >= 0
                     and abs(knee_deg[k] - knee_deg[k - n]) > case.reference_motion_deg), None)
    if detected is not None and fault_cycle is not None and fault_cycle <= detected and (seen is None
                                                                                         or detected < seen):
        return detected
    return seen


def judge(r: RowResult, ts: float, fw: dict, limits_nm: tuple[float, float] = (50.0, 25.0)) -> None:
    case = r.case
    if r.ending not in case.endings:
        r.problems.append(f"ending {r.ending!r}, expected {' or '.join(case.endings)}")
    if r.tracebacks:
        r.problems.append(f"{r.tracebacks} traceback(s) in the processes' stderr")
    if not r.outputs_complete:
        r.problems.append(f"outputs incomplete: {', '.join(r.missing_outputs)}")
    losses = (fw.get("torque_sensor") or {}).get("losses", 0)
    if losses < case.sensor_losses:
        r.problems.append(f"the torque sensor's feed-forward was withdrawn {losses} times, expected at least "
                          f"{case.sensor_losses}")
    if case.peak_check and r.ending == "completed" and r.max_torque_after_nm and r.gait_peak_nm:
        for j, got, peak, limit in zip(("hip", "knee"), r.max_torque_after_nm, r.gait_peak_nm, limits_nm):
            if got > peak + PEAK_ALLOWANCE * limit:
                r.problems.append(f"{j} torque reached {got} N·m after the fault, beyond the gait's own peak "
                                  f"{peak} N·m (+{PEAK_ALLOWANCE * limit:g})")
    if r.ending == "completed" or r.fault_cycle is None:
        return
    if case.plant_dead:                    # no drives left to measure: the firmware must have seen it
        since = fw.get("safe_since_cycle")
        if since is None or since - r.observable_cycle > ZERO_WITHIN_CYCLES:
            r.problems.append(f"safe state at cycle {since}, fault observable at {r.observable_cycle}")
        else:
            r.cycles_to_zero = since - r.fault_cycle           # to the quick stop (no drives left to measure)
        return
    if case.detect_s or case.how == "signal":
        budget_ms = 1000.0 * (case.detect_s + max(ZERO_WITHIN_CYCLES * ts, WALL_FLOOR_S))
        if r.ms_to_zero is None or r.ms_to_zero > budget_ms:
            r.problems.append(f"zero torque after {r.ms_to_zero} ms, expected within {budget_ms:.0f} ms")
        return
    if r.cycles_to_zero is None or r.cycles_to_zero > ZERO_WITHIN_CYCLES:
        r.problems.append(f"zero torque {r.cycles_to_zero} cycles after the fault was observable (cycle "
                          f"{r.observable_cycle}), expected within {ZERO_WITHIN_CYCLES}")


def missing_outputs(out: Path, case: FaultCase, codes: dict) -> list[str]:
    """Output files that are missing or do not read back. A SIGKILLed process cannot write its
    end-of-run files; its recording must still read back."""
    missing = []
    killed = {role for role in ("firmware", "plant") if codes.get(role) == -signal.SIGKILL}
    expected = ["metrics.json", "summary.txt", "bus.log"]
    for role in ("firmware", "plant"):
        if role not in killed:
            expected += [f"{role}.json", f"{role}_trace.npz"]
    missing += [name for name in expected if not (out / name).exists()]
    try:
        if (out / "bus.log").exists():
            sum(1 for _ in read_log(out / "bus.log"))
    except Exception as err:              # noqa: BLE001 - any reader error is a finding of the row
        missing.append(f"bus.log unreadable ({type(err).__name__})")
    from exohil.record.reader import read_entities      # rerun-sdk: only when a row's recording is read
    for name in ("firmware.rrd", "plant.rrd", "overview.rrd"):
        p = out / name
        if not p.exists():
            missing.append(name)
            continue
        try:
            read_entities(p)
        except Exception as err:          # noqa: BLE001
            if not (name[:-len(".rrd")] in killed and readable_before_cut(p, err, read_entities)):
                missing.append(f"{name} unreadable ({type(err).__name__})")
    return missing


#: rerun-sdk's error for a recording whose last message was cut (a process killed while its file
#: sink was writing): where that message's payload starts, after its 16-byte header (kind and
#: length, two u64: rerun 0.41's RRD framing)
CUT_MESSAGE = re.compile(r"Message payload \(start (\d+), length \d+\) exceeds file size")
MESSAGE_HEADER_BYTES = 16


def readable_before_cut(path: Path, err: Exception, read) -> bool:
    """A killed process's recording may end in a message cut by the kill (its file sink wrote
    the file a page at a time): it is complete if everything before that message reads back."""
    m = CUT_MESSAGE.search(str(err))
    if m is None:
        return False
    with tempfile.TemporaryDirectory() as tmp:
        whole = Path(tmp) / path.name
        whole.write_bytes(path.read_bytes()[:int(m.group(1)) - MESSAGE_HEADER_BYTES])
        try:
            read(whole)
        except Exception:                 # noqa: BLE001 - unreadable before the cut too
            return False
    return True


def _json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


# -- reports -------------------------------------------------------------------------------
def table(results: list[RowResult]) -> str:
    head = (f"{'fault':<26} {'how':<6} {'at':>4} {'obs':>4} {'observed':<16} {'cyc→0':>5} {'ms→0':>7} "
            f"{'max|τ| after (N·m)':>18} {'outputs':<8} {'tb':>2}  verdict")
    lines = [head, "-" * len(head)]
    for r in results:
        tau = "—" if r.max_torque_after_nm is None else f"{r.max_torque_after_nm[0]:.1f} / {r.max_torque_after_nm[1]:.1f}"
        obs = r.observable_cycle if r.observable_cycle is not None else "—"
        lines.append(f"{r.case.name:<26} {r.case.how:<6} {r.fault_cycle if r.fault_cycle is not None else '—':>4} "
                     f"{obs:>4} "
                     f"{r.ending:<16} {r.cycles_to_zero if r.cycles_to_zero is not None else '—':>5} "
                     f"{'—' if r.ms_to_zero is None else f'{r.ms_to_zero:.0f}':>7} {tau:>18} "
                     f"{'complete' if r.outputs_complete else 'MISSING':<8} {r.tracebacks:>2}  "
                     f"{'pass' if r.passed else 'FAIL: ' + '; '.join(r.problems)}")
    passed = sum(r.passed for r in results)
    lines.append(f"{passed} of {len(results)} rows pass; campaign {sum(r.wall_s for r in results):.0f} s")
    return "\n".join(lines)


def junit(results: list[RowResult], path: Path) -> None:
    write_junit(path, "exohil faults", [
        Case("exohil.faults", r.case.name, r.wall_s, None if r.passed else "; ".join(r.problems),
             details=json.dumps(r.to_dict(), indent=2)) for r in results])