"""Exception root of the :mod:`drivers` package."""

from __future__ import annotations


class DriversError(Exception):
    """Root of all errors raised by :mod:`drivers`."""


class BusConfigError(DriversError, ValueError):
    """A bus specification (interface, channel, bit rate) is invalid."""


class ProtocolError(DriversError, RuntimeError):
    """A CANopen exchange failed: SDO abort, missing response, unexpected state."""


class FirmwareError(DriversError, ValueError):
    """A drive firmware parameter or command is invalid."""


class EdsWarning(DriversError, UserWarning):
    """Root of the warnings of an EDS file that loads with an assumption.

    Each message names the file, the section and what was assumed. The subclasses in
    :mod:`drivers.od` tell the cases apart, so a caller can filter one of them.
    """
