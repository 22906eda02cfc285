"""The plant node's constants and the plant's logger."""
import logging

log = logging.getLogger("exohil.plant")
DRAIN_MAX = 1000        # frames handled before the timers run again
MAX_LOST_SYNCS = 10     # a larger gap in the SYNC counter is a restart of the counter
#: the stages of the plant's cycle budget (record/stage_budget.py); a cycle ends as a SYNC comes in
STAGES = ("wait for frames", "receive/decode", "drive state", "integration (RK4)", "encode", "send (system call)",
          "rows/recording", "timers")
WAIT, DECODE, DRIVE_STATE, INTEGRATION, ENCODE, SEND, ROWS, TIMERS = range(len(STAGES))
