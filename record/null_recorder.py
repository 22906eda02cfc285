"""``--no-rerun``: a recorder that records nothing, without importing rerun-sdk (0.4 s of every
process start that records nothing)."""
from __future__ import annotations


class NullRecorder:
    """``--no-rerun``: the same calls as ``record.recorder.RunRecorder``, nothing recorded."""
    dropped = 0

    def __getattr__(self, name):
        return lambda *args, **kwargs: None
