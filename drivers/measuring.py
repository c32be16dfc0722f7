"""The drive's measuring function: a chirp injected per drive tick, traced at the drive tick.

A commissioning tool configures it on a real drive by SDO; here it is manufacturer object
0x2100 of the virtual drive (drivers/eds/servo_drive.eds): .3 chirp type (:class:`Sweep`),
.4 injection point (:class:`~drivers.firmware_api.ExcitationPoint`), .5 amplitude, .6/.7
start and end frequency (Hz), .8 duration (s); .1 = 1 starts it in Operation enabled, .1 = 0
stops it; .2 shows the :class:`MeasurementStatus` and .9 the samples recorded.

:class:`MeasuringFunction` is the state machine behind that object. The drive calls
:meth:`MeasuringFunction.excite` on each SYNC (it returns the excitation of the coming
cycle, one sample per drive tick) and :meth:`MeasuringFunction.capture` after each plant step
(it copies the firmware's per-tick trace); :meth:`MeasuringFunction.measurement` returns the
excitation and the traces as arrays (:class:`Measurement`), as a vendor tool uploads them.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drivers.firmware_api import TRACE_SIGNALS, ExcitationPoint
from drivers.od import DeviceStateError, Value, ValueRangeError

_TWO_PI = 2.0 * math.pi
#: Longest measurement, s (0x2100.8).
MAX_DURATION_S = 600.0


class MeasurementStatus(enum.IntEnum):
    """0x2100.2 status of the measuring function."""

    IDLE = 0
    RUNNING = 1
    FINISHED = 2
    ABORTED = 3  # stopped by 0x2100.1 = 0 or by leaving Operation enabled


class Sweep(enum.IntEnum):
    """0x2100.3 excitation type."""

    LINEAR_CHIRP = 1  # instantaneous frequency linear in time
    EXPONENTIAL_CHIRP = 2  # instantaneous frequency exponential in time


@dataclass(frozen=True)
class Measurement:
    """Result of the measuring function (0x2100), one sample per drive tick.

    Attributes
    ----------
    tick_s : float
        Drive tick, s.
    start_time_ns : int
        Simulation time at the start of the first excited tick.
    point : ExcitationPoint
        Injection point.
    sweep : Sweep
        Chirp type.
    amplitude : float
        Excitation amplitude (N m at TORQUE, velocity unit at VELOCITY).
    f_start_Hz, f_end_Hz, duration_s : float
        Chirp parameters.
    excitation : numpy.ndarray
        Sample added during tick i.
    signals : dict[str, numpy.ndarray]
        ``TRACE_SIGNALS`` traces, sample i taken at the end of tick i (torque: applied
        during tick i).
    status : MeasurementStatus
        Status when the data were taken.
    """

    tick_s: float
    start_time_ns: int
    point: ExcitationPoint
    sweep: Sweep
    amplitude: float
    f_start_Hz: float
    f_end_Hz: float
    duration_s: float
    excitation: np.ndarray
    signals: dict[str, np.ndarray]
    status: MeasurementStatus

    @property
    def n_samples(self) -> int:
        """Recorded ticks."""
        return int(self.excitation.shape[0])

    @property
    def time_s(self) -> np.ndarray:
        """Start time of each tick, s (the trace sample i belongs to the end of tick i)."""
        return self.start_time_ns * 1e-9 + np.arange(self.n_samples) * self.tick_s


def chirp(
    t_s: np.ndarray, amplitude: float, f_start_Hz: float, f_end_Hz: float, duration_s: float,
    sweep: Sweep = Sweep.LINEAR_CHIRP,
) -> np.ndarray:
    """Chirp samples ``A·sin(φ(t))``.

    Linear: φ = 2π (f0 t + (f1 − f0) t² / 2T). Exponential: φ = 2π f0 (k^t − 1)/ln k with
    k = (f1/f0)^(1/T).
    """
    if sweep is Sweep.EXPONENTIAL_CHIRP:
        log_k = math.log(f_end_Hz / f_start_Hz) / duration_s
        phase = _TWO_PI * f_start_Hz * np.expm1(log_k * t_s) / log_k
    else:
        phase = _TWO_PI * (f_start_Hz * t_s + 0.5 * (f_end_Hz - f_start_Hz) / duration_s * t_s**2)
    return amplitude * np.sin(phase)


class MeasuringFunction:
    """The measuring function's state and buffers (see the module docstring).

    Parameters
    ----------
    tick_ns : int
        Drive tick, ns (one excitation and one trace sample per tick).
    ticks_per_cycle : int
        Drive ticks per bus cycle.
    """

    def __init__(self, tick_ns: int, ticks_per_cycle: int) -> None:
        self.tick_ns = tick_ns
        self.ticks_per_cycle = ticks_per_cycle
        self.status = MeasurementStatus.IDLE
        self.point = ExcitationPoint.NONE
        self.sweep = Sweep.LINEAR_CHIRP
        self.amplitude = 0.0
        self.f_start_Hz = 0.0
        self.f_end_Hz = 0.0
        self.duration_s = 0.0
        self.n_total = 0
        self.n_excited = 0  # ticks whose excitation was handed to the firmware
        self.n_traced = 0  # ticks whose trace was captured
        self.start_time_ns = 0
        self.excitation = np.zeros(0)
        self.trace = np.zeros((len(TRACE_SIGNALS), 0))

    @property
    def running(self) -> bool:
        """True while a measurement runs."""
        return self.status is MeasurementStatus.RUNNING

    def start(self, get: Callable[[int], Value], enabled: bool, state_name: str) -> None:
        """0x2100.1 = 1: validate the parameters (``get(sub)`` reads 0x2100.sub) and arm the
        chirp for the next SYNC.

        Raises
        ------
        drivers.od.DeviceStateError
            If the drive is not in Operation enabled (``state_name`` names its state).
        drivers.od.ValueRangeError
            For a frequency outside (0, Nyquist], an exponential chirp with f0 = f1, or a
            duration outside (0, 600] s; the message names the sub-index and the value.
        """
        if not enabled:
            raise DeviceStateError(
                f"measuring function start needs Operation enabled, drive is in {state_name}"
            )
        sweep = Sweep(int(get(3)))
        point = ExcitationPoint(int(get(4)))
        amplitude, f0, f1, duration = (float(get(s)) for s in (5, 6, 7, 8))
        nyquist = 0.5e9 / self.tick_ns
        if not 0.0 < f0 <= nyquist or not 0.0 < f1 <= nyquist:
            raise ValueRangeError(
                f"0x2100.6/7: chirp {f0}..{f1} Hz must lie in (0, {nyquist:.0f}] Hz"
            )
        if sweep is Sweep.EXPONENTIAL_CHIRP and f0 == f1:
            raise ValueRangeError(f"0x2100.3: exponential chirp needs f_start != f_end ({f0} Hz)")
        n_total = round(duration * 1e9 / self.tick_ns)
        if not 0 < n_total <= MAX_DURATION_S * 1e9 / self.tick_ns:
            raise ValueRangeError(f"0x2100.8: duration {duration} s must lie in (0, 600] s")
        self.status = MeasurementStatus.RUNNING
        self.point, self.sweep, self.amplitude = point, sweep, amplitude
        self.f_start_Hz, self.f_end_Hz, self.duration_s = f0, f1, duration
        self.n_total, self.n_excited, self.n_traced, self.start_time_ns = n_total, 0, 0, 0
        self.excitation = np.zeros(n_total)
        self.trace = np.zeros((len(TRACE_SIGNALS), n_total))

    def abort(self) -> None:
        """Stop a running measurement (0x2100.1 = 0, or the drive left Operation enabled)."""
        if self.running:
            self.status = MeasurementStatus.ABORTED

    def excite(self, now_ns: int) -> np.ndarray:
        """The excitation of the coming cycle, one sample per drive tick (zero past the
        duration); call on the SYNC that starts the cycle, while :attr:`running`."""
        tpc = self.ticks_per_cycle
        if self.n_excited == 0:
            self.start_time_ns = now_ns
        start = self.n_excited
        stop = min(start + tpc, self.n_total)
        ticks = np.arange(start, start + tpc)
        samples = chirp(ticks * (self.tick_ns * 1e-9), self.amplitude, self.f_start_Hz,
                        self.f_end_Hz, self.duration_s, self.sweep)
        samples[stop - start:] = 0.0  # past the duration
        self.excitation[start:stop] = samples[: stop - start]
        self.n_excited = stop
        return samples

    def capture(self, firmware_trace: np.ndarray) -> bool:
        """Copy the firmware's per-tick trace of the cycle just stepped; True when this
        finished the measurement."""
        if self.n_traced >= self.n_excited:
            return False
        start, stop = self.n_traced, self.n_excited
        self.trace[:, start:stop] = firmware_trace[:, : stop - start]
        self.n_traced = stop
        if self.running and self.n_traced >= self.n_total:
            self.status = MeasurementStatus.FINISHED
            return True
        return False

    def measurement(self) -> Measurement | None:
        """The last (or running) measurement, trimmed to the captured ticks; None if none
        ever ran."""
        if self.n_total == 0:
            return None
        n = self.n_traced
        return Measurement(
            tick_s=self.tick_ns * 1e-9, start_time_ns=self.start_time_ns, point=self.point,
            sweep=self.sweep, amplitude=self.amplitude, f_start_Hz=self.f_start_Hz,
            f_end_Hz=self.f_end_Hz, duration_s=self.duration_s,
            excitation=self.excitation[:n].copy(),
            signals={name: self.trace[i, :n].copy() for i, name in enumerate(TRACE_SIGNALS)},
            status=self.status,
        )
