"""Loop shaping from measured FRFs: margins, and the gains that give the most bandwidth.

The drive's velocity loop runs at the drive tick ``T`` exactly as the firmware does
(:mod:`drivers.firmware`): at the start of tick ``k`` the feedback is

    v_fb[k] = scale·(θ[k] − θ[k−1])/T + acc_gain·a_load[k]

(the motor angle and the load acceleration sampled at the tick start), the PI acts by
Tustin, ``C(z) = Kp + Ki·T/2·(z + 1)/(z − 1)``, the current loop is the gain ``Ka`` or a
Tustin lag of ``current_tau``, and the torque ``Kt·i`` is held over the tick. The loop
plant the PI sees, velocity feedback per newton metre, is taken from a torque-chirp trace
(the drive's measuring function, in open loop or added behind the PI in closed loop,
:class:`LoopPlant`): the trace holds the torque applied during tick ``k`` and the motor velocity and load
acceleration at its end, so

    P_v(z) = z⁻¹·(scale·(1 + z⁻¹)/2·H_ω(z) + acc_gain·H_a(z)),

where ``H_ω`` and ``H_a`` are the H1 estimates from the torque to those samples: the angle
difference over a tick is the mean velocity over it, the trapezoid of the two velocity
samples (exact while the held torque changes the velocity linearly, as it does an
inertia's). The open loop is ``L = C·Ka·F·Kt·P_v`` (:func:`velocity_loop`), nothing fitted.

The CNC's position loop runs at the bus cycle ``Tc``: the position latched at SYNC ``n``
forms the velocity command, which the drive applies from SYNC ``n + 1`` over one cycle, so

    L_p(z) = Kv·z⁻¹·Tc/(z − 1)·T_v(ω)

with ``T_v`` the measured closed velocity loop from the velocity set-point to the position
feedback's velocity (:func:`position_loop`).

Margins (:func:`loop_margins`) are read from the frequency response on the measured band
only, on the unwrapped phase (starting in (−360°, 0°] at the lowest frequency, as a loop
with integrators does): the phase margin at every gain crossover, the gain margin at every phase crossover
where ``|L| < 1``, and the maximum sensitivity ``Ms = max |1/(1 + L)|``. A loop whose
``|L|`` is still above ``1/GM`` at the top of the band cannot be certified and does not
meet its bounds. The closed loops are measured again at the proposed gains
(:func:`loop_from_closed_loop`, :func:`loop_from_tracking`) and their margins recomputed.

The tuners search with scipy: :func:`tune_velocity_pi` over the crossover frequency, the
integral corner ``Ki/Kp`` as a fraction of it and the acceleration-feedback gain,
:func:`tune_position_gain` over ``Kv``; each keeps a small design reserve inside the bounds
(:data:`DESIGN_RESERVE`) so that a confirmation measurement meets the bounds themselves.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import control as ct
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize

from cosim.analysis.frf import Frf, h1_frf
from cosim.errors import AnalysisError

__all__ = [
    "AGREEMENT",
    "DESIGN_RESERVE",
    "DriveLoop",
    "LoopMargins",
    "LoopPlant",
    "MarginBounds",
    "PiProposal",
    "TuningError",
    "bandwidth_Hz",
    "controller_response",
    "current_loop_tf",
    "load_velocity_loop",
    "loop_from_closed_loop",
    "loop_from_tracking",
    "loop_margins",
    "loop_plant_from_trace",
    "margin_slack",
    "pi_tf",
    "position_loop",
    "tune_position_gain",
    "tune_velocity_pi",
    "velocity_loop",
]

_TWO_PI = 2.0 * math.pi


class TuningError(AnalysisError):
    """The bounds cannot be met on the measured FRF, or they are not valid bounds (the
    message names the bound and the best the loop reaches)."""


@dataclass(frozen=True)
class MarginBounds:
    """Stability-margin bounds of a tuned loop.

    Attributes
    ----------
    pm_deg : float
        Least phase margin, degrees (0..90).
    gm_dB : float
        Least gain margin, dB (> 0).
    ms : float
        Largest maximum sensitivity ``max |1/(1 + L)|`` (> 1; 2 is 6 dB).
    """

    pm_deg: float = 45.0
    gm_dB: float = 6.0
    ms: float = 2.0

    def __post_init__(self) -> None:
        for name, lo, hi in (("pm_deg", 0.0, 90.0), ("gm_dB", 0.0, math.inf),
                             ("ms", 1.0, math.inf)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo < v < hi):
                bound = f"in ({lo:g}, {hi:g})" if math.isfinite(hi) else f"> {lo:g}"
                why = " (|1/(1 + L)| reaches 1 wherever L is small: Ms < 1 is impossible)" \
                    if name == "ms" and isinstance(v, (int, float)) and v <= 1.0 else ""
                raise TuningError(f"{name} = {v!r} must be finite and {bound}{why}")

    def tightened(self, reserve: MarginBounds) -> MarginBounds:
        """These bounds with a design reserve: ``pm + reserve.pm``, ``gm + reserve.gm``,
        ``ms / reserve.ms``."""
        return MarginBounds(min(self.pm_deg + reserve.pm_deg, 89.9),
                            self.gm_dB + reserve.gm_dB, max(self.ms / reserve.ms, 1.0001))


#: What the tuners keep inside the bounds, so that the confirmation run, measured with its
#: own noise and leakage, meets the bounds themselves: 1.5°, 0.5 dB and Ms 3 % lower.
DESIGN_RESERVE = MarginBounds(pm_deg=1.5, gm_dB=0.5, ms=1.03)


@dataclass(frozen=True)
class LoopMargins:
    """Margins of an open loop ``L`` on a measured band.

    Attributes
    ----------
    pm_deg : float
        Smallest phase margin over the gain crossovers, degrees (NaN: no crossover).
    crossover_Hz : float
        Highest gain crossover, where ``|L|`` falls through 1, Hz (a loop whose ``|L|`` dips
        below 1 at an anti-resonance and rises again crosses several times; ``pm_deg`` is
        the least over all of them).
    first_crossover_Hz : float
        Lowest gain crossover, Hz: up to it ``|L| > 1`` from the lowest frequency of the
        band on (the band where the loop rejects disturbances and tracks); NaN when ``|L|``
        is below 1 at the bottom of the band.
    gm_dB : float
        Smallest gain margin over the phase crossovers with ``|L| < 1``, dB (inf: none in
        the band and ``|L|`` below 1 at its top).
    phase_crossover_Hz : float
        Where that gain margin is, Hz (NaN: none).
    ms : float
        Maximum sensitivity ``max |1/(1 + L)|`` over the band.
    ms_Hz : float
        Where it is, Hz.
    bandwidth_Hz : float
        First frequency where the closed loop ``|L/(1 + L)|`` falls below −3 dB, Hz (NaN:
        not in the band).
    mt : float
        Peak of the closed loop ``max |L/(1 + L)|`` (1: no resonance peak).
    top_gain_dB : float
        ``20·log10 |L|`` at the top of the band. Above the band ``|L|`` is not known, so
        ``gm_dB`` is at most ``−top_gain_dB``.
    band_Hz : tuple of float
        The band the margins are read on.
    """

    pm_deg: float
    crossover_Hz: float
    first_crossover_Hz: float
    gm_dB: float
    phase_crossover_Hz: float
    ms: float
    ms_Hz: float
    bandwidth_Hz: float
    mt: float
    top_gain_dB: float
    band_Hz: tuple[float, float]

    def violations(self, bounds: MarginBounds) -> list[str]:
        """What does not meet ``bounds``, one line each (empty: all met)."""
        out = []
        if not self.pm_deg >= bounds.pm_deg:  # NaN fails too
            out.append(f"phase margin {self.pm_deg:.1f}° < {bounds.pm_deg:g}°")
        if not self.gm_dB >= bounds.gm_dB:
            out.append(f"gain margin {self.gm_dB:.2f} dB < {bounds.gm_dB:g} dB")
        if not self.ms <= bounds.ms:
            out.append(f"Ms {self.ms:.3f} > {bounds.ms:g}")
        return out

    def as_dict(self) -> dict[str, float | list[float]]:
        """Summary values (JSON: inf and NaN as given)."""
        d = asdict(self)
        d["band_Hz"] = list(self.band_Hz)
        return d


def _crossings(x: NDArray[np.float64], level: float) -> NDArray[np.int64]:
    """Indices i with x[i] and x[i+1] on either side of ``level`` (or x[i+1] on it)."""
    a = x[:-1] - level
    b = x[1:] - level
    return np.flatnonzero((a * b < 0) | ((b == 0) & (a != 0)))


def _interp_at(i: int, x: NDArray[np.float64], level: float,
               y: NDArray[np.float64]) -> float:
    """``y`` linearly interpolated where ``x`` crosses ``level`` between i and i+1."""
    dx = x[i + 1] - x[i]
    t = 0.0 if dx == 0 else (level - x[i]) / dx
    return float(y[i] + t * (y[i + 1] - y[i]))


def loop_margins(f_Hz: ArrayLike, L: ArrayLike) -> LoopMargins:
    """Phase margin, gain margin, Ms and bandwidth of the open loop ``L`` on ``f_Hz``.

    Parameters
    ----------
    f_Hz : array_like
        The band, Hz, increasing.
    L : array_like of complex
        The open loop there (negative feedback: the closed loop is ``L/(1 + L)``).

    Returns
    -------
    LoopMargins

    Raises
    ------
    AnalysisError
        For mismatched or non-finite data.
    """
    f = np.asarray(f_Hz, dtype=float)
    Lc = np.asarray(L, dtype=complex)
    if f.ndim != 1 or f.shape != Lc.shape or f.size < 3:
        raise AnalysisError(f"f_Hz and L must be 1-D of the same length >= 3, got "
                            f"{f.shape} and {Lc.shape}")
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(Lc))):
        raise AnalysisError("f_Hz and L must be finite")
    mag = np.abs(Lc)
    logf = np.log(f)
    db = 20.0 * np.log10(np.maximum(mag, 1e-300))
    phase = np.unwrap(np.angle(Lc))
    # Bring the phase at the lowest frequency into (−360°, 0°] (a loop with integrators
    # starts between −180° and −90°), keeping the unwrapped shape.
    phase = phase - _TWO_PI * math.ceil(phase[0] / _TWO_PI)
    pm = math.nan
    wc = math.nan
    w_first = math.nan
    for i in _crossings(db, 0.0):
        # On the unwrapped phase, not modulo 360°: a loop whose phase has gone round past
        # −180° (a delay, a resonance) has a negative margin there, not a wrapped one.
        margin = math.degrees(_interp_at(int(i), db, 0.0, phase)) + 180.0
        if not margin >= pm:
            pm = margin if math.isnan(pm) else min(pm, margin)
        if db[i] > 0.0:  # |L| falls through 1 here
            wc = math.exp(_interp_at(int(i), db, 0.0, logf))  # the last one wins
            if math.isnan(w_first) and db[0] > 0.0:
                w_first = wc
    gm = math.inf
    wpc = math.nan
    lo = math.floor(np.min(phase) / _TWO_PI) - 1
    hi = math.ceil(np.max(phase) / _TWO_PI) + 1
    for k in range(lo, hi + 1):
        level = -math.pi + _TWO_PI * k
        for i in _crossings(phase, level):
            g = _interp_at(int(i), phase, level, db)
            if g < 0.0 and -g < gm:
                gm = -g
                wpc = math.exp(_interp_at(int(i), phase, level, logf))
    # Above the band |L| is unknown: a gain margin is certified only up to the loop gain
    # at the top of the band (a loop still at 0 dB or above there has none).
    if -db[-1] < gm:
        gm, wpc = -float(db[-1]), math.nan
    S = 1.0 / (1.0 + Lc)
    j = int(np.argmax(np.abs(S)))
    T = np.abs(Lc * S)
    below = np.flatnonzero(T < 1.0 / math.sqrt(2.0))
    bw = float(f[below[0]]) if below.size and below[0] > 0 else math.nan
    return LoopMargins(pm_deg=pm, crossover_Hz=wc, first_crossover_Hz=w_first,
                       gm_dB=float(gm), phase_crossover_Hz=wpc,
                       ms=float(np.abs(S[j])), ms_Hz=float(f[j]), bandwidth_Hz=bw,
                       mt=float(np.max(T)),
                       top_gain_dB=float(db[-1]), band_Hz=(float(f[0]), float(f[-1])))


def _z(f_Hz: NDArray[np.float64], tick_s: float) -> NDArray[np.complex128]:
    return np.exp(1j * _TWO_PI * f_Hz * tick_s)


def pi_tf(Kp: float, Ki: float, tick_s: float) -> ct.TransferFunction:
    """The firmware's velocity PI by Tustin, ``Kp + Ki·T/2·(z + 1)/(z − 1)``, as a discrete
    python-control transfer function (V per velocity unit)."""
    h = Ki * tick_s / 2.0
    return ct.tf([Kp + h, h - Kp], [1.0, -1.0], tick_s)


def current_loop_tf(Ka: float, current_tau_s: float, tick_s: float) -> ct.TransferFunction:
    """The firmware's current loop: the gain ``Ka`` (A/V), or ``Ka`` through the Tustin
    first-order lag of ``current_tau_s``."""
    if current_tau_s <= 0.0:
        return ct.tf([Ka], [1.0], tick_s)
    den = 2.0 * current_tau_s + tick_s
    return ct.tf([Ka * tick_s / den, Ka * tick_s / den],
                 [1.0, -(2.0 * current_tau_s - tick_s) / den], tick_s)


def _eval(sys: ct.TransferFunction, f_Hz: NDArray[np.float64]) -> NDArray[np.complex128]:
    return np.asarray(sys(_z(f_Hz, float(sys.dt))), dtype=complex).reshape(f_Hz.shape)


@dataclass(frozen=True, eq=False)
class LoopPlant:
    """The velocity loop's plant as the firmware sees it, from a torque-chirp trace.

    Attributes
    ----------
    f_Hz : ndarray
        The trusted band of the measurement, Hz.
    H_omega : ndarray of complex
        Torque → motor velocity at the tick end, (rad/s)/(N m).
    H_acc : ndarray of complex or None
        Torque → load acceleration at the tick end, (velocity unit/s)/(N m); None without
        an acceleration signal.
    H_load : ndarray of complex
        Torque → load velocity at the tick end, (velocity unit)/(N m): what the closed
        loop's bandwidth is read on.
    coherence : ndarray
        γ² of ``H_omega``.
    tick_s : float
        Drive tick, s.
    feedback_scale : float
        Velocity unit per motor rad/s (the load travel per radian for a table in m/s).
    """

    f_Hz: NDArray[np.float64]
    H_omega: NDArray[np.complex128]
    H_acc: NDArray[np.complex128] | None
    H_load: NDArray[np.complex128]
    coherence: NDArray[np.float64]
    tick_s: float
    feedback_scale: float

    def feedback(self, acc_gain_s: float = 0.0) -> NDArray[np.complex128]:
        """``P_v``: velocity feedback per N m with the acceleration feedback ``acc_gain_s``
        (velocity unit/(N m))."""
        zi = 1.0 / _z(self.f_Hz, self.tick_s)
        # (θ[k] − θ[k−1])/T is the mean velocity over tick k−1: the trapezoid of the two
        # samples, exact while the torque held over a tick changes the velocity linearly.
        p = self.feedback_scale * (1.0 + zi) / 2.0 * self.H_omega
        if acc_gain_s != 0.0:
            if self.H_acc is None:
                raise AnalysisError(f"acc_gain_s = {acc_gain_s!r} needs an acceleration "
                                    "trace, which this measurement has not")
            p = p + acc_gain_s * self.H_acc
        return np.asarray(p * zi, dtype=complex)


def _band(f: NDArray[np.float64], f_lo: float, f_hi: float) -> NDArray[np.bool_]:
    return (f >= f_lo) & (f <= f_hi)


def loop_plant_from_trace(
    torque_Nm: ArrayLike,
    omega_m_rad_s: ArrayLike,
    v_load: ArrayLike,
    a_load: ArrayLike | None,
    tick_s: float,
    feedback_scale: float,
    band_Hz: Sequence[float],
    nperseg: int,
    excitation: ArrayLike | None = None,
    sweep_samples: int | None = None,
) -> LoopPlant:
    """The velocity loop's plant from a torque-chirp trace of the drive's measuring
    function (one sample per tick; the torque applied during the tick, the velocity and
    acceleration at its end).

    In open loop (cyclic synchronous torque) the responses are referred to the torque. In
    closed loop (the chirp added to the velocity loop's torque, ``excitation`` given) the
    torque is not the loop's input alone, so each response is referred to the excitation
    and divided by the torque's: ``H = (y/e)/(T/e)``, unbiased by the loop.

    Parameters
    ----------
    torque_Nm, omega_m_rad_s, v_load, a_load : array_like
        The trace (N m, rad/s, velocity unit, velocity unit/s); ``a_load`` None without an
        acceleration signal.
    tick_s : float
        Drive tick, s.
    feedback_scale : float
        Velocity unit per motor rad/s.
    band_Hz : (float, float)
        The part of the chirp's band to keep, Hz.
    nperseg : int
        Welch segment, samples.
    excitation : array_like, optional
        The injected torque chirp of a closed-loop measurement, N m.
    sweep_samples : int, optional
        The samples of each sweep of a trace of several taken apart
        (:func:`~cosim.analysis.frf.h1_frf`).

    Returns
    -------
    LoopPlant
    """
    fs = 1.0 / tick_s
    ys = [np.asarray(omega_m_rad_s, dtype=float), np.asarray(v_load, dtype=float)]
    if a_load is not None:
        ys.append(np.asarray(a_load, dtype=float))
    if excitation is None:
        frf = h1_frf(torque_Nm, np.column_stack(ys), fs, nperseg=nperseg, detrend="linear")
        H_all = frf.H
        coherence = frf.coherence
    else:
        ys.append(np.asarray(torque_Nm, dtype=float))
        frf = h1_frf(excitation, np.column_stack(ys), fs, nperseg=nperseg, detrend="linear",
                     sweep_samples=sweep_samples)
        H_all = frf.H[:, :-1] / frf.H[:, -1:]
        coherence = frf.coherence
    keep = _band(frf.f_Hz, float(band_Hz[0]), float(band_Hz[1]))
    if np.count_nonzero(keep) < 8:
        raise AnalysisError(f"band {list(band_Hz)} Hz holds {np.count_nonzero(keep)} FRF "
                            f"lines of the measurement (spacing {fs / nperseg:g} Hz)")
    H = H_all[keep]
    assert coherence is not None
    return LoopPlant(f_Hz=frf.f_Hz[keep], H_omega=H[:, 0], H_load=H[:, 1],
                     H_acc=H[:, 2] if a_load is not None else None,
                     coherence=coherence[keep][:, 0], tick_s=tick_s,
                     feedback_scale=feedback_scale)


@dataclass(frozen=True)
class DriveLoop:
    """What of the drive shapes the velocity loop besides the PI.

    Attributes
    ----------
    Ka : float
        Current amplifier, A/V.
    Kt : float
        Torque constant, N m/A.
    current_tau_s : float
        Current-loop lag (0: the gain ``Ka``).
    """

    Ka: float
    Kt: float
    current_tau_s: float = 0.0


def controller_response(Kp: float, Ki: float, drive: DriveLoop, f_Hz: NDArray[np.float64],
                        tick_s: float) -> NDArray[np.complex128]:
    """``Kt·F(z)·C(z)``: the torque per velocity-unit error of the firmware, N m per
    velocity unit, at ``f_Hz``."""
    c = ct.series(pi_tf(Kp, Ki, tick_s), current_loop_tf(drive.Ka, drive.current_tau_s, tick_s))
    return drive.Kt * _eval(c, f_Hz)


def bandwidth_Hz(f_Hz: ArrayLike, T: ArrayLike) -> float:
    """The first frequency where ``|T|`` falls below −3 dB (1/√2), Hz; the top of the band
    when it never does."""
    f = np.asarray(f_Hz, dtype=float)
    below = np.flatnonzero(np.abs(np.asarray(T)) < 1.0 / math.sqrt(2.0))
    return float(f[below[0]]) if below.size else float(f[-1])


def load_velocity_loop(plant: LoopPlant, L: ArrayLike, Kp: float, Ki: float,
                       drive: DriveLoop) -> NDArray[np.complex128]:
    """The closed loop from the velocity set-point to the load velocity,
    ``K·H_load/(1 + L)`` with ``K = Kt·F·C``."""
    K = controller_response(Kp, Ki, drive, plant.f_Hz, plant.tick_s)
    return np.asarray(K * plant.H_load / (1.0 + np.asarray(L)), dtype=complex)


def velocity_loop(plant: LoopPlant, Kp: float, Ki: float, acc_gain_s: float,
                  drive: DriveLoop) -> NDArray[np.complex128]:
    """The open velocity loop ``L = Kt·F·C·P_v`` on the plant's band."""
    return controller_response(Kp, Ki, drive, plant.f_Hz, plant.tick_s) \
        * plant.feedback(acc_gain_s)


def loop_from_closed_loop(excitation: ArrayLike, torque_Nm: ArrayLike, Kp: float, Ki: float,
                          drive: DriveLoop, tick_s: float, band_Hz: Sequence[float],
                          nperseg: int, sweep_samples: int | None = None) -> Frf:
    """The open velocity loop measured in closed loop: a chirp added to the velocity
    set-point and the torque traced give ``T/r = K/(1 + L)`` with ``K = Kt·F·C`` known, so
    ``L = K/(T/r) − 1`` (no plant model, no open-loop measurement).

    ``sweep_samples``: a record of several sweeps taken apart
    (:func:`~cosim.analysis.frf.h1_frf`).

    Returns
    -------
    Frf
        ``L`` on ``band_Hz``, with the coherence of ``T/r``.
    """
    frf = h1_frf(excitation, torque_Nm, 1.0 / tick_s, nperseg=nperseg, detrend="linear",
                 sweep_samples=sweep_samples)
    keep = _band(frf.f_Hz, float(band_Hz[0]), float(band_Hz[1]))
    f = frf.f_Hz[keep]
    K = controller_response(Kp, Ki, drive, f, tick_s)
    assert frf.coherence is not None
    return Frf(f, K / frf.H[keep] - 1.0, frf.coherence[keep], "e", ("v_fb",))


def loop_from_tracking(demand: ArrayLike, actual: ArrayLike, cycle_s: float,
                       band_Hz: Sequence[float], nperseg: int) -> Frf:
    """The open loop of a unity-feedback tracking loop from its demand and actual value
    (same instants): ``T = x/x_d``, ``L = T/(1 − T)``."""
    frf = h1_frf(demand, actual, 1.0 / cycle_s, nperseg=nperseg, detrend="linear")
    keep = _band(frf.f_Hz, float(band_Hz[0]), float(band_Hz[1]))
    T = frf.H[keep]
    assert frf.coherence is not None
    return Frf(frf.f_Hz[keep], T / (1.0 - T), frf.coherence[keep], "e", ("x",))


def position_loop(f_Hz: ArrayLike, T_v: ArrayLike, Kv_1_s: float,
                  cycle_s: float) -> NDArray[np.complex128]:
    """The CNC position loop ``L_p = Kv·z⁻¹·Tc/(z − 1)·T_v`` at the bus cycle ``Tc``."""
    f = np.asarray(f_Hz, dtype=float)
    z = _z(f, cycle_s)
    return np.asarray(Kv_1_s * cycle_s / (z * (z - 1.0)) * np.asarray(T_v, dtype=complex))


# ----------------------------------------------------------------- tuners


@dataclass(frozen=True)
class PiProposal:
    """A velocity-loop design.

    Attributes
    ----------
    Kp : float
        Proportional gain, V per velocity unit.
    Ki : float
        Integral gain, V per (velocity unit · s).
    acc_gain_s : float
        Acceleration feedback, s (0: none).
    margins : LoopMargins
        Predicted from the measured plant.
    load_bandwidth_Hz : float
        Predicted −3 dB bandwidth of the load velocity over the velocity set-point, Hz
        (the top of the band when it stays above).
    load_peak : float
        Predicted peak of ``|v_load/v_set|`` (1: no resonance peak).
    """

    Kp: float
    Ki: float
    acc_gain_s: float
    margins: LoopMargins
    load_bandwidth_Hz: float = math.nan
    load_peak: float = math.nan


def margin_slack(m: LoopMargins, b: MarginBounds) -> float:
    """A continuous measure that is >= 0 iff the bounds hold (degrees-ish scale) and the
    loop gain is above 1 at the bottom of the band (a loop that does not track there is no
    design)."""
    if not math.isfinite(m.first_crossover_Hz):
        return -90.0
    pm = m.pm_deg - b.pm_deg if math.isfinite(m.pm_deg) else -90.0
    gm = (m.gm_dB - b.gm_dB) * 5.0 if math.isfinite(m.gm_dB) else 90.0
    ms = (b.ms - m.ms) * 100.0
    return min(pm, gm, ms)


def _boundary(g: Callable[[float], float], grid: NDArray[np.float64]) -> float | None:
    """The largest x of ``grid`` (increasing) with ``g(x) >= 0``, moved by
    :func:`scipy.optimize.brentq` to the boundary before the next grid point; None if no
    grid point qualifies."""
    vals = np.array([g(float(x)) for x in grid])
    ok = np.flatnonzero(vals >= 0.0)
    if ok.size == 0:
        return None
    i = int(ok[-1])
    x = float(grid[i])
    if i + 1 < grid.size and vals[i + 1] < 0.0:
        root = optimize.brentq(g, x, float(grid[i + 1]), xtol=abs(x) * 1e-5 + 1e-9)
        if g(root) >= 0.0:
            x = root
    return x


#: What the velocity-loop tuner maximises, by name.
OBJECTIVES: dict[str, Callable[[PiProposal], float]] = {
    "bandwidth": lambda p: p.load_bandwidth_Hz,
    "crossover": lambda p: p.margins.crossover_Hz,
    "first_crossover": lambda p: p.margins.first_crossover_Hz,
}


#: The crossover-over-integral-corner ratios tried (the PI's integral time ``Kp/Ki`` is
#: ``ratio/(2π·fc)``): 4 is a stiff integral, 100 little more than a P controller.
INTEGRAL_RATIOS = (4.0, 5.0, 6.3, 8.0, 10.0, 12.5, 16.0, 20.0, 25.0, 32.0, 40.0, 50.0,
                   63.0, 80.0, 100.0)


class _VelocityDesigns:
    """The velocity loop ``L = Kp·(1 + ωi·q(z))·Kt·F(z)·P_v`` on the plant's band, with the
    Tustin integrator ``q = T/2·(z + 1)/(z − 1)`` and the current loop ``F`` evaluated once."""

    def __init__(self, plant: LoopPlant, drive: DriveLoop) -> None:
        self.plant = plant
        f = plant.f_Hz
        self.logf = np.log(f)
        self.q = _eval(ct.tf([plant.tick_s / 2.0, plant.tick_s / 2.0], [1.0, -1.0],
                             plant.tick_s), f)
        self.KF = drive.Kt * _eval(current_loop_tf(drive.Ka, drive.current_tau_s,
                                                   plant.tick_s), f)
        self._P: dict[float, NDArray[np.complex128]] = {}

    def P(self, acc: float) -> NDArray[np.complex128]:
        if acc not in self._P:
            self._P[acc] = self.plant.feedback(acc)
        return self._P[acc]

    def design(self, fc_Hz: float, ratio: float, acc: float) -> PiProposal:
        """Kp with |L(fc)| = 1, Ki = Kp·2π·fc/ratio (a ratio <= 0: Ki = Kp·(−ratio), a fixed
        integral corner in rad/s)."""
        wi = _TWO_PI * fc_Hz / ratio if ratio > 0.0 else -ratio
        unit = (1.0 + wi * self.q) * self.KF * self.P(acc)
        x = math.log(fc_Hz)
        u_fc = complex(np.interp(x, self.logf, unit.real), np.interp(x, self.logf, unit.imag))
        Kp = 1.0 / abs(u_fc)
        L = Kp * unit
        T_load = Kp * (1.0 + wi * self.q) * self.KF * self.plant.H_load / (1.0 + L)
        f = self.plant.f_Hz
        return PiProposal(Kp, Kp * wi, acc, loop_margins(f, L), bandwidth_Hz(f, T_load),
                          float(np.max(np.abs(T_load))))


def tune_velocity_pi(
    plant: LoopPlant,
    drive: DriveLoop,
    bounds: MarginBounds,
    *,
    acc_gains_s: Sequence[float] = (0.0,),
    integral_ratios: Sequence[float] = INTEGRAL_RATIOS,
    bandwidth_share: float = 0.95,
    max_load_peak: float = 1.12,
    integral_corner_rad_s: float | None = None,
    objective: str = "bandwidth",
    reserve: MarginBounds = DESIGN_RESERVE,
) -> tuple[PiProposal, list[PiProposal]]:
    """The velocity PI (and acceleration feedback) with the most bandwidth that meets
    ``bounds`` on the measured plant, and within that the most integral action.

    The bandwidth is that of the load velocity over the velocity set-point
    (:func:`load_velocity_loop`), as the closed velocity loop is measured. For each
    acceleration-feedback gain and each integral ratio the crossover ``fc`` is searched
    over the band (a grid, then :func:`scipy.optimize.brentq` on the boundary of the
    bounds); at each ``fc``, ``Kp`` makes ``|L(fc)| = 1`` and ``Ki = Kp·2π·fc/ratio``; the
    feasible design of the highest bandwidth is kept. Of the designs whose bandwidth
    reaches ``bandwidth_share`` of the highest, the one with the smallest ratio (the
    stiffest integral) is taken; its
    acceleration gain is then refined by :func:`scipy.optimize.minimize_scalar` between
    the neighbouring grid values.

    Parameters
    ----------
    plant : LoopPlant
        From the torque-chirp trace.
    drive : DriveLoop
        ``Ka``, ``Kt`` and the current-loop lag.
    bounds : MarginBounds
        The user's bounds (the design keeps ``reserve`` inside them).
    acc_gains_s : sequence of float
        Acceleration-feedback gains to try, s (``(0.0,)``: none).
    integral_ratios : sequence of float
        Crossover over integral corner, each > 1 (:data:`INTEGRAL_RATIOS`).
    integral_corner_rad_s : float, optional
        A fixed integral corner ``Ki/Kp``, rad/s, instead of ``integral_ratios`` (e.g. the
        machine file's).
    bandwidth_share : float
        The share of the highest bandwidth a stiffer integral may leave (0..1].
    max_load_peak : float
        Largest peak of ``|v_load/v_set|`` (>= 1; 1.12 is 1 dB): the load's mode must stay
        damped in closed loop, or the first −3 dB frequency rewards a resonance. The design
        keeps ``reserve.ms`` inside it too.
    reserve : MarginBounds
        Design reserve (:data:`DESIGN_RESERVE`).

    Returns
    -------
    best : PiProposal
    per_acc : list of PiProposal
        For each grid value of ``acc_gains_s`` that has one, its design at the chosen
        integral ratio.

    Raises
    ------
    TuningError
        If no crossover in the band meets the bounds; the message gives the best margins.
    """
    target = bounds.tightened(reserve)
    if not (math.isfinite(max_load_peak) and max_load_peak >= 1.0):
        raise TuningError(f"max_load_peak = {max_load_peak!r} must be finite and >= 1 (a "
                          "closed loop that passes its set-point has |v_load/v_set| = 1 at "
                          "low frequencies)")
    peak_target = max(max_load_peak / reserve.ms, 1.0)
    ratios = sorted(float(r) for r in integral_ratios)
    if not ratios or ratios[0] <= 1.0:
        raise TuningError(f"integral_ratios = {list(integral_ratios)!r} must be > 1")
    if integral_corner_rad_s is not None:
        if not (math.isfinite(integral_corner_rad_s) and integral_corner_rad_s >= 0.0):
            raise TuningError(f"integral_corner_rad_s = {integral_corner_rad_s!r} must be "
                              "finite and >= 0")
        ratios = [-integral_corner_rad_s]  # design(): a fixed corner
    if not 0.0 < bandwidth_share <= 1.0:
        raise TuningError(f"bandwidth_share = {bandwidth_share!r} must be in (0, 1]")
    designs = _VelocityDesigns(plant, drive)
    if objective not in OBJECTIVES:
        raise TuningError(f"objective = {objective!r} must be one of {', '.join(OBJECTIVES)}")
    score = OBJECTIVES[objective]
    f = plant.f_Hz
    # A crossover needs band above and below it to read the margins around it.
    lo_fc, hi_fc = float(f[0]) * 1.5, float(f[-1]) / 1.5
    fc_grid = np.geomspace(lo_fc, hi_fc, 100)
    closest: list[PiProposal] = []

    def best_fc(ratio: float, acc: float) -> PiProposal | None:
        """The feasible design of the highest load bandwidth (then crossover): over the
        grid, and on the boundary of the bounds past the last feasible grid point."""
        feasible: list[PiProposal] = []

        def g(fc: float) -> float:
            p = designs.design(fc, ratio, acc)
            closest.append(p)
            s = min(margin_slack(p.margins, target), (peak_target - p.load_peak) * 100.0)
            if s >= 0.0:
                feasible.append(p)
            return s

        _boundary(g, fc_grid)
        if not feasible:
            return None
        return max(feasible, key=lambda p: (score(p), p.margins.crossover_Hz))

    table = {(float(a), r): best_fc(r, float(a)) for a in acc_gains_s for r in ratios}
    found = [p for p in table.values() if p is not None]
    if not found:
        q = max(closest, key=lambda p: min(margin_slack(p.margins, target),
                                           (peak_target - p.load_peak) * 100.0))
        m = q.margins
        raise TuningError(
            f"no velocity-loop crossover in {lo_fc:.0f}..{hi_fc:.0f} Hz meets phase margin "
            f">= {bounds.pm_deg:g}°, gain margin >= {bounds.gm_dB:g} dB, Ms <= "
            f"{bounds.ms:g} and a load-velocity peak <= {max_load_peak:g} (with the design "
            f"reserve {reserve.pm_deg:g}°, {reserve.gm_dB:g} dB, /{reserve.ms:g}); the "
            f"closest design has phase margin {m.pm_deg:.1f}°, gain margin {m.gm_dB:.2f} dB, "
            f"Ms {m.ms:.3f}, peak {q.load_peak:.3f}: relax the bounds")
    top = max(score(p) for p in found)
    good = [(r, p) for (_, r), p in table.items()
            if p is not None and score(p) >= bandwidth_share * top]
    ratio = min(r for r, _ in good)
    best = max((p for r, p in good if r == ratio),
               key=lambda p: (score(p), p.margins.crossover_Hz))
    per_acc = [p for (_, r), p in table.items() if r == ratio and p is not None]
    grid = sorted(float(a) for a in acc_gains_s)
    if len(grid) >= 3 and best.acc_gain_s > 0.0:
        k = grid.index(best.acc_gain_s)
        a0, a1 = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]

        def neg_bw(acc: float) -> float:
            p = best_fc(ratio, acc)
            return 0.0 if p is None else -score(p)

        res = optimize.minimize_scalar(neg_bw, bounds=(a0, a1), method="bounded",
                                       options={"xatol": (a1 - a0) * 0.02, "maxiter": 12})
        refined = best_fc(ratio, float(res.x))
        if refined is not None and score(refined) > score(best):
            best = refined
    return best, per_acc


def tune_position_gain(
    f_Hz: ArrayLike,
    T_v: ArrayLike,
    cycle_s: float,
    bounds: MarginBounds,
    *,
    max_peak: float = 1.12,
    reserve: MarginBounds = DESIGN_RESERVE,
) -> tuple[float, LoopMargins]:
    """The largest CNC position gain ``Kv`` (1/s) whose loop :func:`position_loop` meets
    ``bounds`` on the measured closed velocity loop ``T_v``, and whose closed loop
    ``|x/x_d|`` peaks at most ``max_peak`` (1.12, 1 dB: a position loop that does not
    resonate, as contouring needs; the design keeps ``reserve.ms`` inside it).

    Raises
    ------
    TuningError
        If no ``Kv`` in 0.1..10000 1/s meets them.
    """
    f = np.asarray(f_Hz, dtype=float)
    tv = np.asarray(T_v, dtype=complex)
    target = bounds.tightened(reserve)
    peak = max(max_peak / reserve.ms, 1.0)

    def margins(Kv: float) -> LoopMargins:
        return loop_margins(f, position_loop(f, tv, Kv, cycle_s))

    grid = np.geomspace(0.1, 1e4, 241)
    seen: list[tuple[float, float, LoopMargins]] = []

    def g(Kv: float) -> float:
        m = margins(Kv)
        # The crossover must be inside the band: the smallest gains cross below it.
        s = min(margin_slack(m, target), (peak - m.mt) * 100.0) if math.isfinite(
            m.crossover_Hz) else -90.0
        seen.append((s, Kv, m))
        return s

    Kv = _boundary(g, grid)
    if Kv is None:
        _, k, m = max(seen, key=lambda skm: skm[0])
        raise TuningError(
            f"no position gain Kv in 0.1..10000 1/s meets phase margin >= {bounds.pm_deg:g}°, "
            f"gain margin >= {bounds.gm_dB:g} dB, Ms <= {bounds.ms:g} and a closed-loop peak "
            f"<= {max_peak:g} on the measured velocity loop ({f[0]:g}..{f[-1]:g} Hz); the "
            f"closest (Kv {k:.3g} 1/s) has {m.pm_deg:.1f}°, {m.gm_dB:.2f} dB, Ms {m.ms:.3f}, "
            f"peak {m.mt:.3f}: relax the bounds")
    return Kv, margins(Kv)


#: How far a confirmation may differ from its prediction: 3°, 1 dB, Ms within 8 %.
AGREEMENT = MarginBounds(pm_deg=3.0, gm_dB=1.0, ms=1.08)
