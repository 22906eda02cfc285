"""The firmware node's constants: exit codes, the feedback window's grace, the loop's timing
margins, how frames are stamped, the endings' names; and the firmware's logger."""
import logging

ROW_WIDTH = 11      # k, fresh, measured hip/knee (rad), command hip/knee (N·m), d̂ θ/φ, compute µs, latency µs,
                    # SYNC lateness µs (real time)
log = logging.getLogger("exohil.firmware")
EXIT_SAFE_STOP = 3
EXIT_BUS_LOST = 4
EXIT_CONFIG = 5
SENSOR_GRACE_S = 0.05       # lock-step: after both TPDO1, wait at most this much longer (wall clock, s) for
                            # the torque sensor's TPDO1; real time: until the feedback window's end
RESET_REPEAT_S = 1.0        # boot: NMT reset communication again after this long without both boot-ups
SPIN_S = 0.0003             # real time: the last 0.3 ms before a SYNC instant spin on the clock instead of
                            # sleeping in select (its wake-up comes 50-100 µs late, more under load)
IDLE_GC_MARGIN_S = 0.002    # real time: collect garbage only when this much of the period is left
EXIT_STOPPED = 130
#: python-can interfaces that loop a node's own frames back in wire order with receive_own_messages
#: (our hub: in its forwarding order; SocketCAN: the kernel's loop-back of a sent frame)
WIRE_ORDER_ECHO = ("exohil", "socketcan")
WALL_CLOCK_STAMPS = ("remote",)     # python-can-remote: its relay stamps with time.time() as it forwards
STAMP_TRUST_S = 5.0         # a frame stamp this close to time.time() is on this machine's wall clock
DRAIN_MAX = 1000            # frames read before a SYNC at most (a babbling node must not hold the SYNC)
ENDINGS = {"DONE": "completed", "SAFE_STOP": "safe state after a fault", "STOPPED": "stopped by a signal",
           "BUS_LOST": "bus lost", "RUNNING": "ended while running", "ENABLING": "ended while enabling",
           "BOOT": "ended before the drives booted", "CONFIG_FAILED": "a drive's configuration failed"}
#: the stages of the firmware's cycle budget (record/stage_budget.py); a cycle ends as its SYNC goes out
STAGES = ("wait for frames", "receive/decode", "supervision", "control step", "encode", "send (system call)",
          "rows/recording", "loop")
WAIT, DECODE, SUPERVISION, CONTROL, ENCODE, SEND, ROWS, LOOP = range(len(STAGES))
