"""``exohil attach [can.logger options]``: python-can's logger on a run's bus, from this
installation (``bus/attach.py``, where python-can is talked to)."""
from exohil.bus.attach import main

__all__ = ["main"]
