"""One factory for every CAN bus the project opens (docs/architecture.md "Buses").

A bus is named by a short specification string::

    "virtual"                 embedded default: in-process bus on channel "cosim"
    "virtual:NAME"            in-process bus on channel NAME
    "socketcan:vcan0"         SocketCAN (vcan0 for tests, can0 for hardware)
    "pcan:PCAN_USBBUS1"       PEAK PCAN
    "kvaser:0"                Kvaser, channel 0
    "<interface>:<channel>"   any python-can interface name

Options may follow a ``?``: ``socketcan:can0?bitrate=500000&fd=1&data_bitrate=2000000``.
Known options: ``bitrate`` (bit/s), ``data_bitrate`` (bit/s, CAN FD data phase), ``fd``
(0/1), ``config`` (1 lets python-can read its configuration files and environment, which is
off by default: ``ignore_config=True``), ``copy`` (virtual only, 1 selects python-can's own
deep-copying :class:`can.interfaces.virtual.VirtualBus` instead of :class:`FastVirtualBus`).

The in-process default is :class:`FastVirtualBus`, a :class:`~can.interfaces.virtual.VirtualBus`
that shares python-can's channel registry, so plain ``can.Bus(interface="virtual",
channel=X)`` peers and fast peers on channel X see each other's frames. It replaces the
per-receiver ``copy.deepcopy`` of a frame (about 9 µs) by a slot-wise copy of the frame with
its own copy of the data bytes, and its receive queue is a :class:`queue.SimpleQueue`.
Every receiver still gets its own :class:`can.Message`, so nothing a receiver does to a frame
is seen by the sender or by another receiver.

Virtual buses have no bit timing: the bit rate in a spec only feeds the bus-load computation
(:mod:`drivers.busload`).
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qsl, urlsplit

import can
from can.interfaces import BACKENDS, VALID_INTERFACES
from can.interfaces.virtual import VirtualBus

from drivers.errors import BusConfigError
from drivers.virtual_bus import DEFAULT_VIRTUAL_CHANNEL, FastVirtualBus

#: Default nominal bit rate, bit/s (classic CAN at 1 Mbit/s).
DEFAULT_BITRATE = 1_000_000
#: Interfaces that run in this process and have no bit timing.
VIRTUAL_INTERFACES = frozenset({"virtual"})
# Nominal bit rates of ISO 11898-1 up to 1 Mbit/s and CAN FD data rates up to 8 Mbit/s
# are what real controllers accept; anything outside this range is a typo.
_MIN_BITRATE = 5_000
_MAX_BITRATE = 8_000_000
_OPTIONS = frozenset({"bitrate", "data_bitrate", "fd", "config", "copy"})

@dataclass(frozen=True)
class BusSpec:
    """A parsed bus specification (see the module docstring for the string form).

    Attributes
    ----------
    interface : str
        python-can interface name (``virtual``, ``socketcan``, ``pcan``, ...).
    channel : str | int | None
        Interface channel; digits become an int (``kvaser:0``).
    bitrate : int
        Nominal (arbitration) bit rate, bit/s.
    fd : bool
        CAN FD frames.
    data_bitrate : int | None
        CAN FD data-phase bit rate, bit/s (None: same as ``bitrate``).
    use_config : bool
        Let python-can merge its configuration files and environment (default False).
    deep_copy : bool
        For ``virtual``: use python-can's deep-copying VirtualBus instead of FastVirtualBus.
    """

    interface: str = "virtual"
    channel: str | int | None = DEFAULT_VIRTUAL_CHANNEL
    bitrate: int = DEFAULT_BITRATE
    fd: bool = False
    data_bitrate: int | None = None
    use_config: bool = False
    deep_copy: bool = False

    def __post_init__(self) -> None:
        if self.interface not in VALID_INTERFACES:
            raise BusConfigError(
                f"unknown CAN interface {self.interface!r}; python-can knows "
                f"{', '.join(sorted(VALID_INTERFACES))}"
            )
        for name, rate in (("bitrate", self.bitrate), ("data_bitrate", self.data_bitrate)):
            if rate is None:
                continue
            if isinstance(rate, bool) or not isinstance(rate, int):
                raise BusConfigError(f"{name}={rate!r} must be an int in bit/s")
            if not _MIN_BITRATE <= rate <= _MAX_BITRATE:
                raise BusConfigError(
                    f"{name}={rate} bit/s is outside {_MIN_BITRATE}..{_MAX_BITRATE} bit/s"
                )
        if self.data_bitrate is not None and not self.fd:
            raise BusConfigError(
                f"data_bitrate={self.data_bitrate} needs a CAN FD bus (fd=1)"
            )
        if self.deep_copy and self.interface not in VIRTUAL_INTERFACES:
            raise BusConfigError(f"copy=1 applies to the virtual interface, not {self.interface!r}")

    @classmethod
    def parse(
        cls, text: str, *, bitrate: int | None = None, fd: bool | None = None
    ) -> BusSpec:
        """Parse ``"interface[:channel][?option=value&...]"``.

        Parameters
        ----------
        text : str
            The specification.
        bitrate : int, optional
            Nominal bit rate, bit/s, when the string does not give one.
        fd : bool, optional
            CAN FD, when the string does not say.

        Returns
        -------
        BusSpec

        Raises
        ------
        drivers.errors.BusConfigError
            If the interface is unknown, the channel is missing for a hardware interface, or an
            option is unknown or malformed; the message names the offending part.
        """
        if not isinstance(text, str) or not text.strip():
            raise BusConfigError(f"empty bus specification {text!r}")
        body, _, query = text.strip().partition("?")
        interface, sep, channel_text = body.partition(":")
        interface = interface.strip().lower()
        channel: str | int | None
        if not sep:
            channel = DEFAULT_VIRTUAL_CHANNEL if interface in VIRTUAL_INTERFACES else None
        else:
            channel_text = channel_text.strip()
            if not channel_text:
                raise BusConfigError(f"bus specification {text!r} has an empty channel")
            channel = int(channel_text) if channel_text.isdigit() else channel_text
        if interface not in VALID_INTERFACES:
            raise BusConfigError(
                f"unknown CAN interface {interface!r} in bus specification {text!r}"
            )
        if channel is None and interface not in {"pcan", "kvaser", "ixxat", "vector"}:
            raise BusConfigError(
                f"bus specification {text!r} needs a channel, e.g. {interface}:<channel>"
            )
        options: dict[str, str] = {}
        if query:
            try:
                pairs = parse_qsl(query, keep_blank_values=True, strict_parsing=True)
            except ValueError as err:
                raise BusConfigError(f"malformed options {query!r} in {text!r}") from err
            for key, value in pairs:
                if key not in _OPTIONS:
                    raise BusConfigError(
                        f"unknown bus option {key!r} in {text!r}; known: {sorted(_OPTIONS)}"
                    )
                options[key] = value

        def _int(key: str) -> int:
            try:
                return int(options[key], 0)
            except ValueError as err:
                raise BusConfigError(
                    f"bus option {key}={options[key]!r} in {text!r} is not an integer"
                ) from err

        def _flag(key: str) -> bool:
            value = options[key].lower()
            if value in {"1", "true", "yes"}:
                return True
            if value in {"0", "false", "no"}:
                return False
            raise BusConfigError(f"bus option {key}={options[key]!r} in {text!r} is not 0/1")

        rate = _int("bitrate") if "bitrate" in options else (bitrate or DEFAULT_BITRATE)
        is_fd = _flag("fd") if "fd" in options else bool(fd)
        data_rate = _int("data_bitrate") if "data_bitrate" in options else None
        return cls(
            interface=interface,
            channel=channel,
            bitrate=rate,
            fd=is_fd,
            data_bitrate=data_rate,
            use_config=_flag("config") if "config" in options else False,
            deep_copy=_flag("copy") if "copy" in options else False,
        )

    @property
    def is_virtual(self) -> bool:
        """True for in-process buses (no bit timing, no kernel)."""
        return self.interface in VIRTUAL_INTERFACES

    def __str__(self) -> str:
        text = self.interface if self.channel is None else f"{self.interface}:{self.channel}"
        opts = [f"bitrate={self.bitrate}"]
        if self.fd:
            opts.append("fd=1")
        if self.data_bitrate is not None:
            opts.append(f"data_bitrate={self.data_bitrate}")
        if self.use_config:
            opts.append("config=1")
        if self.deep_copy:
            opts.append("copy=1")
        return f"{text}?{'&'.join(opts)}"


#: python-can interfaces whose frames always travel over an IP network, and how.
NETWORK_INTERFACES: dict[str, str] = {
    "udp_multicast": "udp_multicast sends every frame as UDP multicast onto the network and "
                     "listens on all addresses",
    "socketcand": "socketcand carries the frames over TCP to a socketcand daemon on the host "
                  "that python-can's configuration names",
}
#: python-can interfaces whose channel pyserial opens: a URL channel (``socket://host:port``,
#: ``rfc2217://host:port``) is a TCP connection.
_SERIAL_URL_INTERFACES = frozenset({"serial", "slcan", "robotell"})
#: pyserial URL schemes that stay on this machine.
_LOCAL_URL_SCHEMES = frozenset({"loop", "hwgrep"})


def _is_loopback(host: str) -> bool:
    host = host.strip("[]").lower()
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def network_exposure(spec: BusSpec) -> str | None:
    """Why the frames of the bus ``spec`` leave this machine over an IP network, or None when
    they stay on it (in-process, the kernel's SocketCAN, a CAN adapter on this machine).

    Network buses: :data:`NETWORK_INTERFACES` (``udp_multicast``, ``socketcand``); a serial
    interface (``serial``, ``slcan``, ``robotell``) whose channel is a pyserial URL to a host
    that is not the loopback (``socket://10.0.0.5:3000``); a PCAN-LAN channel
    (``pcan:PCAN_LANBUS1``: a PCAN-Gateway on the network); and a python-can plug-in
    interface, which cannot be told apart. A CAN adapter that a vendor's driver reaches over
    Ethernet (e.g. a remote Kvaser or Vector device) looks local here: its driver's
    configuration decides.

    Pure: nothing is opened.
    """
    interface = spec.interface
    if interface in NETWORK_INTERFACES:
        return NETWORK_INTERFACES[interface]
    channel = "" if spec.channel is None else str(spec.channel)
    if interface in _SERIAL_URL_INTERFACES and "://" in channel:
        url = urlsplit(channel)
        if url.scheme.lower() in _LOCAL_URL_SCHEMES or _is_loopback(url.hostname or ""):
            return None
        return (f"{interface} channel {channel!r} is a TCP connection to "
                f"{url.hostname or 'a host'}")
    if interface == "pcan" and channel.upper().startswith("PCAN_LANBUS"):
        return f"pcan channel {channel!r} is a PCAN-LAN channel (a PCAN-Gateway on the network)"
    if interface not in BACKENDS:
        return (f"{interface!r} is a python-can plug-in interface, which this tool cannot "
                "tell stays on this machine")
    return None


def open_bus(
    spec: BusSpec | str,
    *,
    receive_own_messages: bool = False,
    preserve_timestamps: bool = False,
    **kw: Any,
) -> can.BusABC:
    """Open the bus a spec names.

    Parameters
    ----------
    spec : BusSpec or str
        The bus; a string is parsed with :meth:`BusSpec.parse`.
    receive_own_messages : bool
        Deliver this bus's own frames back to it.
    preserve_timestamps : bool
        Keep sender timestamps (simulation time, s) on in-process buses; lockstep runs pass
        True. Kernel and hardware buses stamp frames on reception, so it does not apply there.
    **kw
        Further keyword arguments for the python-can backend.

    Returns
    -------
    can.BusABC

    Raises
    ------
    drivers.errors.BusConfigError
        If the spec is malformed or the backend cannot be loaded or opened; the message names
        the spec and the backend's reason.
    """
    parsed = BusSpec.parse(spec) if isinstance(spec, str) else spec
    if not isinstance(parsed, BusSpec):
        raise BusConfigError(f"bus spec {spec!r} is neither a BusSpec nor a string")
    if parsed.is_virtual:
        if parsed.use_config:
            raise BusConfigError(f"config=1 is meaningless for the in-process bus {parsed}")
        cls = VirtualBus if parsed.deep_copy else FastVirtualBus
        protocol = can.CanProtocol.CAN_FD if parsed.fd else can.CanProtocol.CAN_20
        channel = DEFAULT_VIRTUAL_CHANNEL if parsed.channel is None else parsed.channel
        return cls(
            channel=channel,
            receive_own_messages=receive_own_messages,
            preserve_timestamps=preserve_timestamps,
            protocol=protocol,
            **kw,
        )
    args: dict[str, Any] = {
        "interface": parsed.interface,
        "channel": parsed.channel,
        "bitrate": parsed.bitrate,
        "receive_own_messages": receive_own_messages,
        "ignore_config": not parsed.use_config,
    }
    if parsed.fd:
        args["fd"] = True
        if parsed.data_bitrate is not None:
            args["data_bitrate"] = parsed.data_bitrate
    args.update(kw)
    if args["channel"] is None:
        del args["channel"]
    try:
        return can.Bus(**args)
    except (can.CanError, NotImplementedError, OSError, ValueError, ImportError) as err:
        raise BusConfigError(f"cannot open CAN bus {parsed}: {err}") from err
