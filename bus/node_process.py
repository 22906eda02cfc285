"""How a node's process runs in real time (the firmware, the plant, the embedded bus's relay):
what the OS offers when it is allowed, and garbage collection kept out of the cycle.

- ``SCHED_FIFO`` at a fixed priority for every thread of the process (``os.sched_setscheduler``
  on each thread id; threads started later inherit it), CPU affinity (``os.sched_setaffinity``) and
  ``mlockall(MCL_CURRENT | MCL_FUTURE)`` (libc, through ctypes: no page faults in the loop).
  Each one that is not permitted (no CAP_SYS_NICE / CAP_IPC_LOCK, RLIMIT_RTPRIO 0, a container
  without them) gives one line in the returned notes and the process goes on with the normal
  scheduler: a rehearsal still runs, its timing figures say what it got.
- Garbage collection: ``gc.freeze()`` once start-up is over (the objects built so far are never
  scanned again), automatic collection off, and ``IdleCollector.collect`` called in the idle part
  of a period (after the cycle's frames are out): the young generation every period, the middle
  one every ``MIDDLE_EVERY`` periods, a full collection every ``FULL_EVERY`` (each timed).
``docs/timing.md`` has the measured effect of each.
"""
from __future__ import annotations

import argparse
import contextlib
import ctypes
import ctypes.util
import gc
import os
from pathlib import Path
import sys

MCL_CURRENT, MCL_FUTURE = 1, 2
SWITCH_INTERVAL_S = 0.0005      # the GIL is handed between threads every 0.5 ms (Python's default 5 ms
                                # would let a helper thread, e.g. the recording's feeder, hold the loop that long)
DEFAULT_RT_PRIORITY = 20       # SCHED_FIFO priority of a real-time loop (0: the normal scheduler)
MIDDLE_EVERY = 50
FULL_EVERY = 6000


def rt_priority(text: str) -> int:
    """argparse type of ``--rt-priority``: 0 (normal scheduler) or a SCHED_FIFO priority 1-99."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 99:
        raise argparse.ArgumentTypeError(f"{text!r}: expected 0 (normal scheduler) or a SCHED_FIFO priority 1-99")
    return value


def cpu_list(text: str) -> set[int]:
    """argparse type of ``--cpus``: ``1`` or ``0,1`` -> a set of CPU numbers."""
    try:
        cpus = {int(c) for c in text.split(",") if c.strip()}
    except ValueError:
        cpus = set()
    if not cpus or min(cpus) < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected CPU numbers separated by commas, e.g. 1 or 0,1")
    return cpus


def _lock_memory() -> str:
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        return f"mlockall not permitted ({os.strerror(ctypes.get_errno())}): pages may fault in"
    return "mlockall: memory locked"


_latency_requests: list[int] = []   # open /dev/cpu_dma_latency requests (held until closed or the process ends)


def _request_wakeup_latency() -> str:
    """PM QoS: ask that CPUs wake from idle at once (0 µs on ``/dev/cpu_dma_latency``, held while
    it stays open, as cyclictest does)."""
    try:
        fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
        os.write(fd, (0).to_bytes(4, sys.byteorder))
        _latency_requests.append(fd)
        return "PM QoS: CPU wake-up latency 0 µs"
    except OSError as err:
        return f"PM QoS wake-up latency not permitted ({err.strerror}): CPUs may idle deeper"


def _release_wakeup_latency() -> None:
    while _latency_requests:
        os.close(_latency_requests.pop())


def _all_threads_fifo(priority: int) -> dict[int, tuple]:
    """Every thread of this process under SCHED_FIFO at ``priority``; returns each thread's
    earlier (policy, param). Raises OSError when not permitted."""
    saved = {}
    for tid in map(int, os.listdir("/proc/self/task")):
        saved[tid] = (os.sched_getscheduler(tid), os.sched_getparam(tid))
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    return saved


def apply_realtime_policy(priority: int, cpus: set[int] | None = None, lock_memory: bool = True,
                          switch_interval: bool = True) -> list[str]:
    """Ask the OS for real-time scheduling of this process; one note per request (what was
    granted, or why not and what runs instead). ``priority`` 0: leave the scheduler alone.
    Every thread of the process gets the priority (they share one GIL: a helper thread on the
    normal scheduler that a busy process preempts while it holds the GIL would hold the loop).
    ``lock_memory``, the wake-up latency request and ``switch_interval`` act on the whole process
    (off for threads inside another program, e.g. a test)."""
    notes = []
    if priority:
        try:
            _all_threads_fifo(priority)
            notes.append(f"SCHED_FIFO priority {priority}")
        except (OSError, AttributeError) as err:
            why = getattr(err, "strerror", None) or str(err)
            notes.append(f"SCHED_FIFO priority {priority} not permitted ({why}): normal scheduler")
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
            notes.append(f"CPU affinity {sorted(cpus)}")
        except (OSError, AttributeError) as err:
            notes.append(f"CPU affinity {sorted(cpus)} not permitted ({getattr(err, 'strerror', err)}): any CPU")
    if lock_memory and priority:
        try:
            notes.append(_lock_memory())
        except (OSError, AttributeError) as err:
            notes.append(f"mlockall not available ({err}): pages may fault in")
        notes.append(_request_wakeup_latency())
    if switch_interval:
        sys.setswitchinterval(SWITCH_INTERVAL_S)
    return notes


@contextlib.contextmanager
def realtime_threads(priority: int):
    """Every thread of this process (and those it starts meanwhile) under SCHED_FIFO at
    ``priority`` with a 0.5 ms GIL switch interval, restored on exit: for ``exohil rehearse``'s own
    process in a real-time run, whose threads relay the embedded bus and log it. All of them,
    because they share one GIL: a relay thread at a real-time priority still waits for the GIL
    held by a logger thread that a busy process preempted. Yields the note of what was granted."""
    saved = {}
    note = f"SCHED_FIFO priority {priority} for the bus relay and logger threads"
    try:
        saved = _all_threads_fifo(priority)
    except (OSError, AttributeError) as err:
        note = (f"SCHED_FIFO priority {priority} for the bus relay and logger threads not permitted "
                f"({getattr(err, 'strerror', err)}): normal scheduler")
    interval = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    note += "; " + _request_wakeup_latency()
    try:
        yield note
    finally:
        _release_wakeup_latency()
        sys.setswitchinterval(interval)
        for tid in map(int, os.listdir("/proc/self/task")):
            policy, param = saved.get(tid, (os.SCHED_OTHER, os.sched_param(0)))
            try:
                os.sched_setscheduler(tid, policy, param)
            except OSError:
                pass


_SPINNER = ("import os, sys\n"
            "os.sched_setaffinity(0, {int(sys.argv[1])})\n"
            "os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))\n"
            "while True:\n    pass\n")


@contextlib.contextmanager
def cpus_kept_awake():
    """One ``SCHED_IDLE`` spinner per CPU while the block runs: it runs only when nothing else
    wants the CPU, so the CPU never idles. On a VM an idle vCPU halts and the host takes its
    time to wake it (measured here: a wake-up up to 5-13 ms late, against ≤ 0.5 ms on a busy
    one); with this a quiet machine behaves like a busy one. Costs every idle cycle of every
    CPU. Yields its note."""
    import subprocess
    cpus = sorted(os.sched_getaffinity(0))
    procs = [subprocess.Popen([sys.executable, "-c", _SPINNER, str(c)]) for c in cpus]
    try:
        yield f"CPUs {cpus} kept awake by SCHED_IDLE spinners"
    finally:
        for p in procs:
            p.kill()
            p.wait(5)


class IdleCollector:
    """Garbage collection only where the loop says it has time: call ``start()`` once start-up is
    over, ``collect(k)`` in the idle part of period k, ``stop()`` at the end."""

    def __init__(self, automatic: bool = False):
        self.enabled_before = gc.isenabled()
        self.runs = {0: 0, 1: 0, 2: 0}
        self.automatic = automatic

    def start(self) -> None:
        """Collect and freeze what start-up built (never scanned again). ``automatic`` (lock-step):
        the interpreter's own collection stays on and then scans only what the run makes (cheaper
        than a collection per period: 0.08-0.12 of the lock-step rate); else it is off until
        ``stop`` and ``collect`` does it."""
        gc.collect()
        gc.freeze()
        if not self.automatic:
            gc.disable()

    def collect(self, k: int) -> int:
        """Collect the generation due at period k; returns the generation collected."""
        generation = 2 if k and k % FULL_EVERY == 0 else 1 if k and k % MIDDLE_EVERY == 0 else 0
        gc.collect(generation)
        self.runs[generation] += 1
        return generation

    def stop(self) -> None:
        gc.unfreeze()
        if self.enabled_before:
            gc.enable()


def make_out_dir(path: str | None, reserved: tuple[str, ...] = ()) -> str | None:
    """Create a ``--out`` directory (with its parents) before the run, so that a bad path is
    refused up front and not after the whole run, and take the room of the ``reserved`` files
    in it (``record/reserved_file.py``: a full disk still gets them); the one-line error, or None."""
    if not path:
        return None
    import tempfile
    from exohil.record.reserved_file import reserve
    try:
        os.makedirs(path, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):      # a probe of its own: both nodes may share the directory
            pass
        for name in reserved:
            reserve(Path(path) / name)
    except OSError as err:
        return f"--out {path}: cannot write there: {err.strerror or err}; expected a directory this process can write"
    return None


def write_outputs(out: Path, writes, code: int, log) -> int:
    """Each ``(file name, write(path))`` into ``out``: one that fails (a full disk) is one line
    on ``log`` and exit code 1 if the run had none, and the others are still tried."""
    for name, write in writes:
        try:
            write(out / name)
        except OSError as err:
            log.error("error: cannot write %s: %s", out / name, err.strerror or err)
            code = code or 1
    return code


def close_recording(recorder, code: int, log) -> int:
    """Close the process's recording; one that cannot be flushed (a full disk) is one line and
    exit code 1 if the run had none."""
    try:
        recorder.close()
    except (OSError, RuntimeError) as err:          # rerun-sdk says a full disk as a RuntimeError
        log.error("error: the recording could not be closed: %s", err)
        code = code or 1
    return code


def add_verbose_option(parser) -> None:
    """``-v/--verbose``: the libraries' own INFO lines too (canopen's SDO transfers, python-can's)."""
    parser.add_argument("-v", "--verbose", action="store_true",
                        help="also the libraries' INFO logging (canopen, python-can); default: theirs at WARNING")


def configure_logging(role: str, verbose: bool = False) -> None:
    """A node's log on stderr as ``role: message``: its own at INFO, the libraries' (canopen logs
    every SDO transfer at INFO) at WARNING unless ``verbose``."""
    import logging
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, format=f"{role}: %(message)s")
    logging.getLogger("exohil").setLevel(logging.INFO)


def exit_fast(code: int):
    """End the process with ``code`` once its work is written: the ``atexit`` handlers run,
    logging and stdio are flushed, then ``os._exit`` skips the interpreter's finalization (the
    teardown of every module: 0.3-0.5 s with rerun-sdk, scipy and canopen loaded, *measured*;
    at the end of every rehearsal, once per process). Only for a process's own entry point,
    never for a ``main()`` called in process (tests)."""
    import atexit
    import logging
    try:
        run_exit_functions = getattr(atexit, "_run_exitfuncs", None)
        if run_exit_functions is not None:
            run_exit_functions()
        logging.shutdown()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):          # a closed pipe: nothing more to say
                pass
        os._exit(code if isinstance(code, int) else 1)
