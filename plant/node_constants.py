"""The plant node's constants and the plant's logger."""
import logging

log = logging.getLogger("exohil.plant")
DRAIN_MAX = 1000        # frames handled before the timers run again
MAX_LOST_SYNCS = 10     # a larger gap in the SYNC counter is a restart of the counter
