"""Opening a bus the way python-can users expect.

Resolution order (logged by each process): the ``-i/--interface``, ``-c/--channel``,
``-b/--bitrate`` flags; else python-can's own configuration (``CAN_INTERFACE``/``CAN_CHANNEL``/
``CAN_BITRATE`` or a ``can.ini``/``~/can.conf`` ``[default]`` section, read by python-can's
``load_file_config`` and ``load_environment_config``); else the embedded default (``bus/embedded.py``), which the
orchestrator starts and hands to its children as ``-i remote -c ws://127.0.0.1:PORT/``.
"""
from __future__ import annotations

from dataclasses import dataclass

import can

DEFAULT_BITRATE = 1_000_000


class BusConfigError(ValueError):
    """A bus that cannot be opened (one line)."""


@dataclass(frozen=True)
class BusConfig:
    interface: str | None
    channel: str | None
    bitrate: int | None
    source: str          # "flags", "python-can config" or "embedded"

    @property
    def is_embedded(self) -> bool:
        return self.source == "embedded"

    def describe(self) -> str:
        if self.is_embedded:
            return "embedded python-can-remote server (virtual backend) on 127.0.0.1"
        rate = f", {self.bitrate} bit/s" if self.bitrate else ""
        return f"{self.interface} {self.channel}{rate} (from {self.source})"


def add_bus_arguments(parser) -> None:
    """``-i/--interface``, ``-c/--channel``, ``-b/--bitrate``, as python-can's own tools."""
    parser.add_argument("-i", "--interface", help="python-can interface (socketcan, virtual, remote, ...); "
                                                  "default: python-can's configuration, else the embedded bus")
    parser.add_argument("-c", "--channel", help="channel (vcan0, can0, ws://127.0.0.1:PORT/, ...)")
    parser.add_argument("-b", "--bitrate", type=int, help=f"bit rate for the bus-load figures "
                                                          f"(default {DEFAULT_BITRATE})")


def resolve(interface: str | None, channel: str | None, bitrate: int | None) -> BusConfig:
    """Which bus to use: flags, then python-can's configuration, then the embedded default."""
    if bitrate is not None and not 10_000 <= bitrate <= 8_000_000:
        raise BusConfigError(f"--bitrate: expected 10000 to 8000000 bit/s, got {bitrate}")
    if interface or channel:
        if not interface:
            raise BusConfigError(f"--channel {channel}: expected --interface too")
        if interface not in can.VALID_INTERFACES:
            raise BusConfigError(f"--interface {interface}: unknown; expected one of "
                                 f"{', '.join(sorted(can.VALID_INTERFACES))}")
        return BusConfig(interface, channel, bitrate, "flags")
    config = {**can.util.load_file_config(), **can.util.load_environment_config()}
    if config.get("interface"):
        return BusConfig(config["interface"], config.get("channel"), bitrate or config.get("bitrate"),
                         "python-can config")
    return BusConfig(None, None, bitrate, "embedded")


def open_bus(config: BusConfig, **kwargs) -> can.BusABC:
    """Open the resolved bus. Errors become one-line :class:`BusConfigError`."""
    if config.interface is None:
        raise BusConfigError("no bus configured: start the embedded bus first (exohil rehearse does)")
    options = {"interface": config.interface, "channel": config.channel, **kwargs}
    if config.source == "flags" or config.interface == "remote":
        options["ignore_config"] = True
    if config.bitrate and config.interface not in ("remote", "virtual"):
        options["bitrate"] = config.bitrate
    try:
        return can.Bus(**options)
    except (can.CanError, OSError, ValueError, ImportError) as err:
        raise BusConfigError(f"cannot open {config.interface} {config.channel}: {err}") from None


def bus_errors() -> tuple[type[BaseException], ...]:
    """What a lost bus raises: python-can's ``CanError``, ``OSError`` (a socket gone) and the
    remote interface's ``WebsocketClosed`` (not an ``OSError``)."""
    errors: tuple[type[BaseException], ...] = (can.CanError, OSError)
    try:
        from can_remote.websocket import WebsocketClosed
    except ImportError:                 # python-can-remote is not installed: not in use
        return errors
    return (*errors, WebsocketClosed)


def shutdown_quietly(bus) -> str | None:
    """``bus.shutdown()`` that does not raise again for a bus already lost; the error text if any."""
    try:
        bus.shutdown()
    except Exception as err:            # noqa: BLE001 - any interface's error on a dead bus
        can.BusABC.shutdown(bus)        # marks it shut down: no second attempt (and traceback) at exit
        return f"{type(err).__name__}: {err}"
    return None
