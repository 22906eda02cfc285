"""Opening a bus the way python-can users expect.

The options are python-can's own (``can.cli.add_bus_arguments``, as on ``can.logger`` and
``can.viewer``): ``-i/-c/-b``, ``--fd``, ``--data-bitrate``, ``--timing``, ``--filter`` and
``--bus-kwargs`` (passed to the interface, e.g. a PCAN, Kvaser or Vector device's own options).
Resolution (logged by each process) is python-can's own, ``can.util.load_config``: the
``-i/--interface``, ``-c/--channel``, ``-b/--bitrate`` flags first, then python-can's
environment (``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``, ``CAN_CONFIG``) and its
configuration files (on Linux ``~/can.conf``, ``/etc/can.conf``, ``~/.can``, ``~/.canrc``,
``[default]`` section; ``can.ini`` is read on Windows only). With no interface anywhere: the
embedded default (``bus/embedded.py``), which the orchestrator starts and hands to its children
as ``-i exohil -c <hub channel>`` (``bus/unix_bus.py``) or, with ``--bus-transport remote``, as
``-i remote -c ws://127.0.0.1:PORT/``.
"""
from __future__ import annotations

import errno
import sys
from dataclasses import dataclass, field

import can
import can.cli

DEFAULT_BITRATE = 1_000_000


class BusConfigError(ValueError):
    """A bus that cannot be opened (one line)."""


@dataclass(frozen=True)
class BusConfig:
    interface: str | None
    channel: str | None
    bitrate: int | None
    source: str          # "flags", "python-can config" or "embedded"
    transport: str = "exohil"    # the embedded bus's transport (bus/embedded.py TRANSPORTS, DEFAULT_TRANSPORT)
    #: python-can's further options as given (fd, data_bitrate, timing, can_filters, and the
    #: --bus-kwargs), for can.Bus; forwarded to the children as the same flags (``child_args``)
    options: dict = field(default_factory=dict)

    @property
    def is_embedded(self) -> bool:
        return self.source == "embedded"

    def describe(self) -> str:
        if self.is_embedded:
            return ("embedded python-can-remote server (virtual backend) on 127.0.0.1" if self.transport == "remote"
                    else "embedded exohil hub (Unix-domain sockets) on this machine")
        rate = f", {self.bitrate} bit/s" if self.bitrate else ""
        return f"{self.interface} {self.channel}{rate} (from {self.source})"


#: python-can's options besides -i/-c/-b, as ``can.cli.create_bus_from_namespace`` reads them
EXTRA_OPTIONS = ("fd", "data_bitrate", "timing", "can_filters")


def add_bus_arguments(parser) -> None:
    """python-can's bus options (``can.cli.add_bus_arguments`` with ``--filter``): the same
    flags as ``can.logger``; the interface is checked by :func:`resolve` (one line), and with
    none given anywhere the bus is the embedded default."""
    can.cli.add_bus_arguments(parser, filter_arg=True)
    for action in parser._actions:          # argparse has no public lookup of an added option
        if action.dest == "interface":
            action.choices = None           # an unknown one: resolve() says so in one line
            action.metavar = "INTERFACE"
            action.help = ("python-can interface (socketcan, virtual, remote, exohil, pcan, kvaser, vector, ...); "
                           "default: python-can's configuration, else the embedded bus")
        elif action.dest == "bitrate":
            action.help = f"bit rate of the bus, also for the bus-load figures (default {DEFAULT_BITRATE})"


def resolve_args(args, transport: str = "exohil") -> BusConfig:
    """:func:`resolve` for the parsed options of :func:`add_bus_arguments`."""
    options = {key: getattr(args, key) for key in EXTRA_OPTIONS if hasattr(args, key)}
    options.update(getattr(args, "bus_kwargs", {}))
    config = resolve(getattr(args, "interface", None), getattr(args, "channel", None), getattr(args, "bitrate", None),
                     transport)
    if options and config.is_embedded:
        raise BusConfigError(f"{', '.join(sorted(options))}: options of a python-can interface; expected "
                             f"-i/--interface too (the embedded bus takes none)")
    return BusConfig(config.interface, config.channel, config.bitrate, config.source, config.transport, options)


def child_args(config: BusConfig) -> list[str]:
    """The flags that open ``config``'s bus in a child process (as :func:`add_bus_arguments` reads them)."""
    args = ["-i", config.interface]
    if config.channel:
        args += ["-c", str(config.channel)]
    if config.bitrate:
        args += ["-b", str(config.bitrate)]
    o = dict(config.options)
    if o.pop("fd", False):
        args.append("--fd")
    if "data_bitrate" in o:
        args += ["--data-bitrate", str(o.pop("data_bitrate"))]
    if "timing" in o:
        timing = o.pop("timing")
        args += ["--timing", *(f"{key}={value}" for key, value in _timing_fields(timing).items())]
    if "can_filters" in o:
        args += ["--filter", *(f"{f['can_id']:x}:{f['can_mask']:x}" for f in o.pop("can_filters"))]
    if o:
        args += ["--bus-kwargs", *(f"{key}={value}" for key, value in o.items())]
    return args


def _timing_fields(timing) -> dict:
    """A ``can.BitTiming`` / ``can.BitTimingFd`` as the ``--timing`` key=value pairs."""
    keys = (("f_clock", "nom_brp", "nom_tseg1", "nom_tseg2", "nom_sjw", "data_brp", "data_tseg1", "data_tseg2",
             "data_sjw") if isinstance(timing, can.BitTimingFd) else
            ("f_clock", "brp", "tseg1", "tseg2", "sjw", "nof_samples"))
    return {key: getattr(timing, key) for key in keys}


def add_transport_argument(parser) -> None:
    """``--bus-transport``: how the embedded default bus carries frames (orchestrating commands)."""
    from exohil.bus.embedded import DEFAULT_TRANSPORT, TRANSPORTS
    parser.add_argument("--bus-transport", choices=TRANSPORTS, default=DEFAULT_TRANSPORT,
                        help="transport of the embedded default bus: remote (python-can-remote server) or exohil "
                             f"(the project's Unix-socket interface); default {DEFAULT_TRANSPORT} "
                             "(docs/bus.md, 'Transports'); ignored with -i or a python-can configuration")


def resolve(interface: str | None, channel: str | None, bitrate: int | None,
            transport: str = "exohil") -> BusConfig:
    """Which bus to use: flags, then python-can's configuration, then the embedded default
    (over ``transport``)."""
    if bitrate is not None and not 10_000 <= bitrate <= 8_000_000:
        raise BusConfigError(f"--bitrate: expected 10000 to 8000000 bit/s, got {bitrate}")
    if channel and not interface:
        raise BusConfigError(f"--channel {channel}: expected --interface too")
    if interface and interface not in can.VALID_INTERFACES:
        raise BusConfigError(f"--interface {interface}: unknown; expected one of "
                             f"{', '.join(sorted(can.VALID_INTERFACES))}")
    given = {key: value for key, value in (("interface", interface), ("channel", channel), ("bitrate", bitrate))
             if value is not None}
    try:
        config = can.util.load_config(config=given)
    except can.CanInterfaceNotImplementedError as err:
        if "None" in str(err):                    # no interface configured anywhere
            return BusConfig(None, None, bitrate, "embedded", transport)
        raise BusConfigError(f"python-can configuration: {err}; expected one of "
                             f"{', '.join(sorted(can.VALID_INTERFACES))}") from None
    except (ValueError, TypeError) as err:
        raise BusConfigError(f"python-can configuration: {err}") from None
    rate = config.get("bitrate")
    if rate is not None and (not isinstance(rate, int) or not 10_000 <= rate <= 8_000_000):
        raise BusConfigError(f"bitrate {rate!r} from the python-can configuration: expected 10000 to 8000000 bit/s")
    channel = config.get("channel")
    return BusConfig(config["interface"], None if channel is None else str(channel), rate,
                     "flags" if interface else "python-can config")


def open_bus(config: BusConfig, **kwargs) -> can.BusABC:
    """Open the resolved bus. Errors become one-line :class:`BusConfigError`."""
    if config.interface is None:
        raise BusConfigError("no bus configured: start the embedded bus first (exohil rehearse does)")
    options = {"interface": config.interface, "channel": config.channel, "ignore_config": True,
               **config.options, **kwargs}
    if config.interface == "exohil":     # the rig's nodes: a hub closing under them is a lost bus, and
        options.setdefault("on_hub_close", "raise")      # they read bursts (bus/unix_bus.py, fewer wake-ups)
        options.setdefault("bursts", True)
    if config.bitrate and config.interface not in ("remote", "virtual", "exohil"):
        options["bitrate"] = config.bitrate
    where = f"{config.interface} {config.channel}" if config.channel else config.interface
    try:
        return can.Bus(**options)
    except TypeError as err:              # an interface that needs an argument it did not get
        hint = "; expected -c/--channel" if config.channel is None else ""
        raise BusConfigError(f"cannot open {where}: {err}{hint}") from None
    except OSError as err:
        if err.errno == errno.EAFNOSUPPORT and config.interface == "socketcan":
            raise BusConfigError(f"cannot open {where}: this kernel has no SocketCAN (errno {err.errno}, EAFNOSUPPORT); "
                                 f"expected `sudo modprobe vcan` (and `sudo ip link add dev vcan0 type vcan && "
                                 f"sudo ip link set up vcan0`), or no -i for the embedded bus") from None
        raise BusConfigError(f"cannot open {where}: {type(err).__name__}: {err}") from None
    except Exception as err:              # noqa: BLE001 - each interface raises its own kinds
        raise BusConfigError(f"cannot open {where}: {type(err).__name__}: {err}") from None


def bus_errors() -> tuple[type[BaseException], ...]:
    """What a lost bus raises: python-can's ``CanError``, ``OSError`` (a socket gone) and the
    remote interface's ``WebsocketClosed`` (not an ``OSError``)."""
    errors: tuple[type[BaseException], ...] = (can.CanError, OSError)
    # loaded if and only if the remote interface is in use (python-can imports it with the bus);
    # importing it here took ~80 ms, between a lost bus and the drives' reaction (kill_bus_server)
    websocket = sys.modules.get("can_remote.websocket")
    return errors if websocket is None else (*errors, websocket.WebsocketClosed)


def shutdown_quietly(bus) -> str | None:
    """``bus.shutdown()`` that does not raise again for a bus already lost; the error text if any."""
    try:
        bus.shutdown()
    except Exception as err:            # noqa: BLE001 - any interface's error on a dead bus
        can.BusABC.shutdown(bus)        # marks it shut down: no second attempt (and traceback) at exit
        return f"{type(err).__name__}: {err}"
    return None
