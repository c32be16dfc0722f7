"""Worst-case load of a set of periodic CAN frames, and the load warning.

vcan and the virtual bus have no bit timing, so the load is computed (docs/architecture.md
"Telegrams") from the wire time of each frame (:mod:`drivers.can_frame_bits`) over its
period.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable
from dataclasses import dataclass

from drivers.can_frame_bits import _check_length, classic_frame_bits, fd_frame_bits
from drivers.errors import DriversError

#: Bus load above which :class:`BusLoadWarning` is issued, %.
LOAD_WARNING_PERCENT = 80.0


class BusLoadWarning(DriversError, UserWarning):
    """The computed bus load exceeds :data:`LOAD_WARNING_PERCENT`."""



@dataclass(frozen=True)
class PeriodicFrame:
    """A frame sent periodically, for load planning.

    Attributes
    ----------
    name : str
        Label for reports (e.g. ``"X.RPDO1"``).
    n_bytes : int
        Payload length.
    period_s : float
        Transmission period, s.
    extended : bool
        29-bit identifier.
    fd : bool
        CAN FD frame.
    brs : bool
        CAN FD bit-rate switch.
    """

    name: str
    n_bytes: int
    period_s: float
    extended: bool = False
    fd: bool = False
    brs: bool = True

    def __post_init__(self) -> None:
        _check_length(self.n_bytes, self.fd)
        if not (math.isfinite(self.period_s) and self.period_s > 0.0):
            raise ValueError(f"{self.name}: period_s={self.period_s!r} must be finite and > 0")

    def duration_s(self, bitrate: int, data_bitrate: int | None = None) -> float:
        """Wire time of one frame, s."""
        if self.fd:
            return fd_frame_bits(self.n_bytes, extended=self.extended, brs=self.brs).duration_s(
                bitrate, data_bitrate
            )
        return classic_frame_bits(self.n_bytes, extended=self.extended) / bitrate


def bus_load_percent(
    frames: Iterable[PeriodicFrame],
    bitrate: int,
    data_bitrate: int | None = None,
    *,
    warn: bool = True,
) -> float:
    """Worst-case load of a set of periodic frames, % of the bus time.

    Parameters
    ----------
    frames : iterable of PeriodicFrame
        The periodic traffic.
    bitrate : int
        Nominal bit rate, bit/s.
    data_bitrate : int, optional
        CAN FD data bit rate, bit/s.
    warn : bool
        Issue a :class:`BusLoadWarning` above :data:`LOAD_WARNING_PERCENT`.

    Returns
    -------
    float
        Σ frame time / period × 100.

    Raises
    ------
    ValueError
        If ``bitrate`` is not positive.
    """
    if bitrate <= 0 or (data_bitrate is not None and data_bitrate <= 0):
        raise ValueError(f"bit rates must be > 0, got {bitrate} / {data_bitrate}")
    frames = list(frames)
    load = 100.0 * sum(f.duration_s(bitrate, data_bitrate) / f.period_s for f in frames)
    if warn and load > LOAD_WARNING_PERCENT:
        warnings.warn(
            BusLoadWarning(
                f"bus load {load:.1f} % at {bitrate} bit/s exceeds {LOAD_WARNING_PERCENT:.0f} % "
                f"({len(frames)} periodic frames)"
            ),
            stacklevel=2,
        )
    return load
