"""Auto-tuning of the rack-and-pinion master–slave axis from its measured open-loop P
(``cosim tune rackpinion``).

1. **measurement run** (``measurement/``): the paper's low-gain identification
   (:func:`cosim.commissioning.identification.run_identification`: the shaker at the tool
   tip and a torque chirp on each drive), with its chirps widened to
   :data:`MEASUREMENT_CHIRP_HZ` so that the identified MIMO plant ``P`` (F_tool, T_m1, T_m2
   in; x_tool, ω1, ω2, x_scale out) covers the velocity loop's crossovers and its phase
   crossover.
2. **design** from ``P`` alone, by the lower LFT with the firmware's controller FRFs
   (:func:`cosim.analysis.rackpinion_controller.velocity_loop_controller_frf`, Tustin at
   the 8 kHz tick; :func:`~cosim.analysis.rackpinion_controller.position_controller_frf`,
   the 1 kHz position loop with its cycle of delay):

   * **the velocity loop's L** is the loop the master drive's PI sees from the common
     velocity set-point φ̇set (the slave follows the master's set-point, the torque
     equalisation runs): closing the velocity loop of ``P`` (position loop open) gives
     ``τ1/φ̇set = M/(1 + L)`` with ``M`` the master's PI, so ``L = M/(τ1/φ̇set) − 1``
     (:meth:`PlantLoops.velocity_loop`; the encoder difference taken as the tick samples
     relate it, :class:`PlantLoops`' ``sampled_feedback``). It is what a set-point chirp of the drive's
     measuring function and its torque trace recompute
     (:func:`cosim.analysis.loop_tuning.loop_from_closed_loop`), and with identical drives
     it is the common-mode return ratio (both torques broken together). Ti is kept
     (``integral_ratio`` None) or set to ``ratio/(2π·fc)``; ``Kp`` (N m s/rad) is the
     largest on a log grid, refined by :func:`scipy.optimize.brentq` on the boundary, whose
     ``L`` meets the bounds tightened by :data:`~cosim.analysis.loop_tuning.DESIGN_RESERVE`;
     of the feasible gains the one of the highest first crossover is proposed. The load
     velocity's peak ``|v_carriage/v_set|`` is reported and judged advisory
     (:func:`design_velocity` says why).
   * **the position loop** ``L_p = K_pos·x_scale/φ̇set`` on the predicted closed velocity
     loop at that ``Kp`` (:meth:`PlantLoops.position_loop`); ``Kv`` by
     :func:`~cosim.analysis.loop_tuning.tune_position_gain` (its loop
     ``Kv·Tc·z⁻¹/(z − 1)·T_v`` is this one for ``T_v = L_p(Kv = 1)·z(z − 1)/Tc``).
   * ``Kp`` must also leave a position loop that meets the bounds (``--loop both``: some
     ``Kv``; ``--loop velocity``: the machine file's): the carriage hangs on the two soft
     drives, and the higher ``Kp``, the less damped its mode in ``x_scale/φ̇set``.
   * both loops are checked against :func:`cosim.analysis.lft.predict_closed_loop`: the
     closed position loop ``x_scale/x_set`` assembled from them equals the LFT's
     (:func:`structure_check`).
   * for every ``Kp`` of :data:`KP_SWEEP` (the paper's Table 2 gains among them) and the
     proposal, the tool-tip compliance is predicted by the LFT and its modes fitted as the
     linear model's are (:func:`predicted_tool_tip`), beside Table 2.
3. **confirmation** (``confirmation/``): the shipped commissioning job
   (:func:`cosim.commissioning.rackpinion.run_rackpinion`) at the proposed ``Kp`` and
   ``Kv`` (bring-up writes them by SDO): its shaker test gives the tool-tip mode, compared
   with the prediction. Its data hold no loop-breaking signal, so a small extra run
   (``confirmation/loops/``, its traces in ``traces.npz``) measures the closed velocity
   loop with a chirp on the velocity set-point (the drive's measuring function; ``L``
   recomputed from the torque trace alone, :func:`velocity_loop_from_trace`) and the closed
   position loop with a chirp on the position demand (``L_p = T/(1 − T)``,
   :func:`position_loop_from_trace`).
4. **verdicts**: the confirmed margins against the bounds and against their predictions;
   the tool-tip mode against its prediction; the commissioning job's own verdicts. A
   proposal that fails is reported failed and no gains file is written.
5. **files**: ``summary.json``, ``report.md`` and, when confirmed, ``gains.toml`` (a
   ``[rackpinion]`` machine-file fragment).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import optimize

from cosim.analysis.frf import Frf, h1_frf
from cosim.analysis.lft import MimoFrf, PlantInterface, lower_lft, predict_closed_loop
from cosim.analysis.lft_algebra import zoh_factor
from cosim.analysis.loop_tuning import (
    AGREEMENT,
    DESIGN_RESERVE,
    DriveLoop,
    LoopMargins,
    MarginBounds,
    TuningError,
    controller_response,
    loop_margins,
    margin_slack,
    position_loop,
    tune_position_gain,
)
from cosim.analysis.modal import fit_modes
from cosim.analysis.rackpinion_controller import (
    ControllerSettings,
    position_controller_frf,
    velocity_loop_controller_frf,
)
from cosim.commissioning.rackpinion import (
    ENTITY,
    KV_UNIT_1_S,
    MODEL_TOLERANCE,
    TOOL_MODE_HZ,
    controller_settings,
    drive_scenario,
    pinion_radius_m,
)
from cosim.commissioning.result import CommissioningResult
from cosim.commissioning.tuning import DemandChirp
from cosim.commissioning.verdict import Verdict, at_least, at_most
from cosim.errors import OutputWriteError
from cosim.report import Section, Table, write_report
from cosim.scenario import Scenario
from drivers.preload import pi_tustin_response

#: The paper's Table 2 (Ti 10 ms, Kv 1, preload 10 %): Kp (N m s/rad) -> tool-tip f (Hz),
#: ζ (fraction).
TABLE2: dict[float, tuple[float, float]] = {0.5: (35.71, 0.032), 1.0: (35.71, 0.030),
                                            2.5: (35.66, 0.027), 5.0: (35.95, 0.026)}
#: The velocity gains the sweep table predicts, N m s/rad (Table 2's and beyond).
KP_SWEEP: tuple[float, ...] = (0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 20.0)
#: The Kp search grid, N m s/rad.
KP_GRID: NDArray[np.float64] = np.geomspace(0.05, 200.0, 97)
#: The identification's chirps (shaker and both torque chirps) in the measurement run, Hz,
#: and the band of the identified P (the identification keeps 5 Hz either side of it).
MEASUREMENT_CHIRP_HZ = (0.5, 3000.0)
MEASUREMENT_BAND_HZ = (6.5, 2900.0)
#: Their duration, s: a linear sweep over 0.5–3000 Hz must dwell long enough at the low
#: frequencies (the position loop's crossover near 2 Hz) for a clean P there; 4 s sweeps
#: give phase jumps below 10 Hz that the margins' unwrapped phase does not survive.
MEASUREMENT_SWEEP_S = 20.0
#: Lines and position gains (1/s) the velocity design's check for a feasible position loop
#: uses.
POSITION_CHECK_LINES = 300
POSITION_CHECK_KV: NDArray[np.float64] = np.geomspace(0.5, 2000.0, 37)
#: The band the loops are designed and predicted on, Hz (within P's band).
DESIGN_BAND_HZ = (1.5, 2900.0)
#: Frequencies of P the loops are evaluated on (log-spaced lines of the measured grid).
DESIGN_LINES = 1500
#: The confirmation's velocity-set-point chirp, Hz (up to 0.75 of the tick's Nyquist
#: frequency), its analysis band, and its duration, s.
VELOCITY_CHIRP_HZ = (2.0, 3000.0)
VELOCITY_BAND_HZ = (3.0, 2850.0)
VELOCITY_CHIRP_S = 8.0
#: Bus cycles the preload settles for before the velocity chirp.
SETTLE_CYCLES = 500
#: The share of the torque limit the velocity chirp's predicted peak torque takes.
CHIRP_TORQUE_SHARE = 0.3
#: The lowest frequency the position loop is designed on, Hz: its crossover lies above it,
#: inside the band the confirmation reads the loop on.
POSITION_DESIGN_FLOOR_HZ = 2.0
#: The confirmation's position-demand chirp: amplitude (m), duration (s), band (Hz) and the
#: band its loop is read on (Hz).
POSITION_CHIRP_M = 20e-6
POSITION_CHIRP_S = 8.0
POSITION_CHIRP_HZ = (0.3, 250.0)
POSITION_BAND_HZ = (1.0, 150.0)
#: Line spacing of the predicted tool-tip compliance the modes are fitted on, Hz: the same
#: modes as on the linear model's 0.1 Hz grid (to 1 mHz and 0.001 pp), 20 times faster.
TOOL_LINE_HZ = 0.25
GAINS_TOML = "gains.toml"


# ---------------------------------------------------------------------------- the loops


def settings_for(sc: Scenario, Kp_Nms_rad: float, Ti_s: float | None = None,
                 Kv_m_min_mm: float | None = None) -> ControllerSettings:
    """The machine file's controller (:func:`cosim.commissioning.rackpinion.controller_settings`)
    with velocity gain ``Kp_Nms_rad`` (N m s/rad), integral time ``Ti_s`` (s) and position
    gain ``Kv_m_min_mm`` ((m/min)/mm); None keeps the file's."""
    rp = sc.rackpinion
    rp = dataclasses.replace(rp, Kp_Nms_rad=Kp_Nms_rad,
                             Ti_s=rp.Ti_s if Ti_s is None else Ti_s,
                             Kv_m_min_mm=rp.Kv_m_min_mm if Kv_m_min_mm is None else Kv_m_min_mm)
    c: ControllerSettings = controller_settings(dataclasses.replace(sc, rackpinion=rp))
    return c


class PlantLoops:
    """The loops of the master–slave axis from an open-loop P, by the lower LFT.

    Parameters
    ----------
    P : MimoFrf
        Inputs F_tool, T_m1, T_m2; outputs at least omega_m1, omega_m2, x_scale.
    interface : PlantInterface
        What P's torque inputs and velocity outputs are
        (:func:`cosim.commissioning.identification.plant_interface` for a measured P).
    sampled_feedback : bool, optional
        The encoder difference as the sampled sequences relate it: ``(1 + z⁻¹)/2`` on the
        motor velocity sampled at the tick ends (exact while the held torque changes the
        velocity linearly over a tick, as :class:`cosim.analysis.loop_tuning.LoopPlant`
        takes it) in place of the controller FRF's ``H_zoh``, which is the mean of a
        continuous velocity. They differ by ``tan(x)/x``, ``x = πfT``: 0.01 % at 35 Hz,
        5 % at 1 kHz, 27 % at 2 kHz. Default: True for a P from tick traces
        (``interface.torque_hold_in_plant``), whose velocity outputs are those samples.
    """

    def __init__(self, P: MimoFrf, interface: PlantInterface,
                 sampled_feedback: bool | None = None) -> None:
        self.P = P.select(inputs=("F_tool", "T_m1", "T_m2"))
        self.interface = interface
        self.f_Hz = self.P.f_Hz
        self.names = self.P.output_names
        self.ny = len(self.names)
        self.sampled_feedback = (interface.torque_hold_in_plant if sampled_feedback is None
                                 else sampled_feedback)

    def velocity_controller(self, c: ControllerSettings) -> NDArray[np.complex128]:
        """K of the velocity-loop LFT (rows τ1, τ2; columns φ̇set, M_T, ω1, ω2):
        :func:`~cosim.analysis.rackpinion_controller.velocity_loop_controller_frf`, with the
        encoder difference of :attr:`sampled_feedback`."""
        K = velocity_loop_controller_frf(c, self.f_Hz, self.interface)
        if self.sampled_feedback and c.sampled and not \
                self.interface.velocity_difference_in_plant:
            T = c.velocity_tick_s
            zi = np.exp(-2j * math.pi * self.f_Hz * T)
            K[:, :, 2:] *= ((1.0 + zi) / 2.0 / zoh_factor(self.f_Hz, T))[:, None, None]
        return K

    def velocity_closed(self, c: ControllerSettings) -> NDArray[np.complex128]:
        """The closed velocity loop (position loop open), as
        :func:`~cosim.analysis.lft.predict_closed_loop` closes it first: shape
        ``(n_f, n_outputs + 2, 3)``, rows P's outputs then T_m1, T_m2 (N m), columns
        F_tool (N), φ̇set (rad/s), M_T (N m)."""
        G = self.P.H
        nf, ny = self.f_Hz.size, self.ny
        o = {n: i for i, n in enumerate(self.names)}
        Pv = np.zeros((nf, ny + 6, 5), dtype=complex)
        Pv[:, :ny, 0] = G[:, :, 0]
        Pv[:, :ny, 3:] = G[:, :, 1:]
        Pv[:, ny, 3] = Pv[:, ny + 1, 4] = 1.0
        Pv[:, ny + 2, 1] = Pv[:, ny + 3, 2] = 1.0
        for row, name in ((ny + 4, "omega_m1"), (ny + 5, "omega_m2")):
            Pv[:, row, 0] = G[:, o[name], 0]
            Pv[:, row, 3:] = G[:, o[name], 1:]
        return lower_lft(Pv, self.velocity_controller(c), n_u=2, n_y=4)

    def master_pi(self, c: ControllerSettings) -> NDArray[np.complex128]:
        """The master's velocity PI as K holds it, N m per rad/s (Tustin at the tick; with
        the torque hold when P does not hold it)."""
        M = pi_tustin_response(c.Kp, c.Ti_s, self.f_Hz, c.velocity_tick_s if c.sampled
                               else None)
        if c.sampled and not self.interface.torque_hold_in_plant:
            M = M * zoh_factor(self.f_Hz, c.velocity_tick_s)
        return np.asarray(M, dtype=complex)

    def velocity_loop(self, c: ControllerSettings,
                      V: NDArray[np.complex128] | None = None) -> NDArray[np.complex128]:
        """``L = M/(τ1/φ̇set) − 1``: the velocity loop as the master's PI sees it from the
        common set-point (negative feedback: ``τ1/φ̇set = M/(1 + L)``)."""
        V = self.velocity_closed(c) if V is None else V
        return np.asarray(self.master_pi(c) / V[:, self.ny, 1] - 1.0, dtype=complex)

    def load_velocity(self, c: ControllerSettings,
                      V: NDArray[np.complex128] | None = None) -> NDArray[np.complex128]:
        """The carriage velocity over the velocity set-point, ``jω·x_scale/(r·φ̇set)``
        (both in m/s: the firmware's set-point is ``r·φ̇set``)."""
        V = self.velocity_closed(c) if V is None else V
        jw = 2j * math.pi * self.f_Hz
        x = V[:, self.names.index("x_scale"), 1]
        return np.asarray(jw * x / self.interface.r_pinion_m_per_rad, dtype=complex)

    def position_loop(self, c: ControllerSettings,
                      V: NDArray[np.complex128] | None = None) -> NDArray[np.complex128]:
        """``L_p = K_pos·x_scale/φ̇set`` on the closed velocity loop (the CNC's
        ``φ̇set = Kv·(x_set − x_scale)/r`` at the bus cycle, one cycle of delay)."""
        V = self.velocity_closed(c) if V is None else V
        k = position_controller_frf(c, self.f_Hz, self.interface)
        return np.asarray(k * V[:, self.names.index("x_scale"), 1], dtype=complex)

    def compliance(self, c: ControllerSettings) -> Frf:
        """The predicted tool-tip compliance x_tool/F_tool (m/N), both loops closed."""
        return predict_closed_loop(self.P, c, self.interface).element("x_tool", "F_tool")


def structure_check(loops: PlantLoops, c: ControllerSettings) -> float:
    """The largest relative deviation of the closed position loop ``x_scale/x_set``
    assembled from :meth:`PlantLoops.velocity_loop` (master and, by the same definition,
    slave) and :meth:`PlantLoops.position_loop` from the one of
    :func:`~cosim.analysis.lft.predict_closed_loop`: the loops' breaking points and signs
    are the LFT's when it is at rounding level. (With the LFT's own encoder difference,
    ``H_zoh``, whatever ``loops.sampled_feedback`` says.)"""
    loops = PlantLoops(loops.P, loops.interface, sampled_feedback=False)
    V = loops.velocity_closed(c)
    ny = loops.ny
    M = loops.master_pi(c)
    L1 = loops.velocity_loop(c, V)
    kps, tis = c.slave_gains
    S = loops.master_pi(dataclasses.replace(c, Kp=kps, Ti_s=tis))
    L2 = S / V[:, ny + 1, 1] - 1.0
    xs = loops.names.index("x_scale")
    G = loops.P.H
    # x_scale per φ̇set from the two loops' torques, T_mi/φ̇set = PI_i/(1 + L_i).
    x_phi = G[:, xs, 1] * M / (1.0 + L1) + G[:, xs, 2] * S / (1.0 + L2)
    Lp = position_controller_frf(c, loops.f_Hz, loops.interface) * x_phi
    T_mine = Lp / (1.0 + Lp)
    T_lft = predict_closed_loop(loops.P, c, loops.interface).element("x_scale", "x_set").H
    return float(np.max(np.abs(T_mine - T_lft) / np.abs(T_lft)))


# ---------------------------------------------------------------------------- the design


@dataclass(frozen=True)
class VelocityPoint:
    """One velocity gain, predicted from P.

    Attributes
    ----------
    Kp_Nms_rad : float
        Velocity PI gain, N m s/rad.
    Ti_s : float
        Integral time, s.
    margins : LoopMargins
        Of the velocity loop on the design band.
    load_peak : float
        Peak of ``|v_carriage/v_set|``.
    """

    Kp_Nms_rad: float
    Ti_s: float
    margins: LoopMargins
    load_peak: float


class VelocityDesigns:
    """The velocity loop at any Kp (N m s/rad), with the integral time of the options."""

    def __init__(self, loops: PlantLoops, sc: Scenario, integral_ratio: float | None) -> None:
        self.loops, self.sc, self.ratio = loops, sc, integral_ratio
        self.seen: list[VelocityPoint] = []

    def Ti_s(self, Kp: float) -> float:
        """The file's Ti, or ``ratio/(2π·fc)`` at the first crossover (three fixed-point
        steps from the file's Ti)."""
        Ti = self.sc.rackpinion.Ti_s
        if self.ratio is None:
            return Ti
        for _ in range(3):
            m = loop_margins(self.loops.f_Hz, self.loops.velocity_loop(
                settings_for(self.sc, Kp, Ti)))
            fc = m.first_crossover_Hz if math.isfinite(m.first_crossover_Hz) else m.crossover_Hz
            if not math.isfinite(fc):
                break
            Ti = self.ratio / (2.0 * math.pi * fc)
        return Ti

    def point(self, Kp: float) -> VelocityPoint:
        """The predicted velocity loop at ``Kp``."""
        Ti = self.Ti_s(Kp)
        c = settings_for(self.sc, Kp, Ti)
        V = self.loops.velocity_closed(c)
        L = self.loops.velocity_loop(c, V)
        p = VelocityPoint(Kp, Ti, loop_margins(self.loops.f_Hz, L),
                          float(np.max(np.abs(self.loops.load_velocity(c, V)))))
        self.seen.append(p)
        return p


def design_velocity(designs: VelocityDesigns, bounds: MarginBounds,
                    grid: Sequence[float] = tuple(KP_GRID),
                    accept: Callable[[VelocityPoint], str] | None = None,
                    explain: Callable[[VelocityPoint], str] | None = None) -> VelocityPoint:
    """The Kp of the highest first crossover that meets ``bounds`` (with
    :data:`~cosim.analysis.loop_tuning.DESIGN_RESERVE`), and that ``accept`` accepts.

    ``accept(point)`` returns an empty string for a point it accepts, else why not (the
    position loop that must be designed on it); the feasible points are tried from the
    highest first crossover down, and the first accepted is the design. ``explain(point)``
    (default ``accept``) says why the last one was not, for the message.

    The load velocity's peak is not a bound here: the carriage hangs on the two soft
    drives (their mode near the tool-tip mode), a resonance the motors' velocity PIs do not
    damp, so ``|v_carriage/v_set|`` peaks well above 1 dB at any gain (it is reported, and
    judged advisory).

    Raises
    ------
    TuningError
        If no Kp of the grid meets them (the message gives the closest).
    """
    target = bounds.tightened(DESIGN_RESERVE)
    feasible: list[VelocityPoint] = []

    def g(Kp: float) -> float:
        p = designs.point(Kp)
        s = margin_slack(p.margins, target)
        if s >= 0.0:
            feasible.append(p)
        return s

    xs = np.asarray(grid, dtype=float)
    vals = np.array([g(float(x)) for x in xs])
    for i in np.flatnonzero(vals >= 0.0):  # each feasible run's upper boundary
        if i + 1 < xs.size and vals[i + 1] < 0.0:
            root = optimize.brentq(g, float(xs[i]), float(xs[i + 1]), xtol=xs[i] * 1e-5)
            g(root)
    if not feasible:
        q = max(designs.seen, key=lambda p: margin_slack(p.margins, target))
        m = q.margins
        raise TuningError(
            f"no velocity gain Kp in {xs[0]:g}..{xs[-1]:g} N m s/rad meets phase margin >= "
            f"{bounds.pm_deg:g}°, gain margin >= {bounds.gm_dB:g} dB and Ms <= {bounds.ms:g} "
            f"on the measured plant (with the design reserve {DESIGN_RESERVE.pm_deg:g}°, "
            f"{DESIGN_RESERVE.gm_dB:g} dB, /{DESIGN_RESERVE.ms:g}); the closest (Kp "
            f"{q.Kp_Nms_rad:.3g} N m s/rad) has phase margin {m.pm_deg:.1f}°, gain margin "
            f"{m.gm_dB:.2f} dB, Ms {m.ms:.3f}: relax the bounds")
    ranked = sorted(feasible, key=lambda p: (p.margins.first_crossover_Hz, p.Kp_Nms_rad),
                    reverse=True)
    if accept is None:
        return ranked[0]
    for k, p in enumerate(ranked):
        if not accept(p):
            return p if k == 0 else _refine(designs, target, accept, p, ranked[k - 1])
    why = (explain or accept)(ranked[-1])
    raise TuningError(f"no velocity gain that meets the bounds leaves a position loop that "
                      f"meets them ({len(ranked)} tried, Kp {ranked[-1].Kp_Nms_rad:.3g}.."
                      f"{ranked[0].Kp_Nms_rad:.3g} N m s/rad); at Kp "
                      f"{ranked[-1].Kp_Nms_rad:.3g} N m s/rad: {why}")


def _refine(designs: VelocityDesigns, target: MarginBounds,
            accept: Callable[[VelocityPoint], str], good: VelocityPoint,
            bad: VelocityPoint, steps: int = 8) -> VelocityPoint:
    """Bisect Kp (geometrically) between an accepted feasible point and the next higher one
    ``accept`` refused: the accepted feasible point nearest the refused one."""
    lo, hi = good.Kp_Nms_rad, bad.Kp_Nms_rad
    for _ in range(steps):
        mid = math.sqrt(lo * hi)
        p = designs.point(mid)
        if margin_slack(p.margins, target) >= 0.0 and not accept(p):
            lo, good = mid, p
        else:
            hi = mid
    return good


def position_equivalent(loops: PlantLoops, c: ControllerSettings,
                        cycle_s: float) -> NDArray[np.complex128]:
    """``T_v`` such that :func:`cosim.analysis.loop_tuning.position_loop` with ``Kv`` (1/s)
    is :meth:`PlantLoops.position_loop` at that Kv: ``L_p(Kv = 1)·z(z − 1)/Tc``."""
    c1 = dataclasses.replace(c, Kv=1.0)
    z = np.exp(2j * math.pi * loops.f_Hz * cycle_s)
    return np.asarray(loops.position_loop(c1) * z * (z - 1.0) / cycle_s, dtype=complex)


def predicted_tool_tip(loops: PlantLoops, c: ControllerSettings, band_Hz: tuple[float, float],
                       n_modes: int) -> dict[str, float]:
    """The predicted tool-tip mode (f Hz, ζ fraction) at ``c``: the LFT's compliance on
    lines :data:`TOOL_LINE_HZ` apart across the shaker's band, fitted as the linear model's
    Table 2 is (:func:`cosim.analysis.rackpinion_model.tool_tip_modes`: with its
    neighbours, residual terms, uniform weights)."""
    frf = loops.compliance(c)
    f = frf.f_Hz
    step = max(1, round(TOOL_LINE_HZ / float(np.median(np.diff(f)))))
    keep = np.flatnonzero((f >= band_Hz[0] - 1.0) & (f <= band_Hz[1] + 1.0))[::step]
    frf = dataclasses.replace(frf, f_Hz=f[keep], H=frf.H[keep])
    fit = fit_modes(frf, band_Hz, n_modes, frf_kind="compliance", weights="uniform")
    tool = min(fit.modes, key=lambda m: abs(m.f_Hz - TOOL_MODE_HZ))
    return {"f_Hz": tool.f_Hz, "zeta": tool.zeta}


# ---------------------------------------------------------------------------- the runs


@dataclass
class RackPinionTuning:
    """What was measured, proposed and confirmed."""

    P: MimoFrf | None = None
    Kp_Nms_rad: float = math.nan
    Ti_s: float = math.nan
    Kv_m_min_mm: float = math.nan
    predicted: LoopMargins | None = None
    predicted_on_confirmation_band: LoopMargins | None = None
    load_peak_predicted: float = math.nan
    Kv_predicted: LoopMargins | None = None
    Kv_predicted_on_confirmation_band: LoopMargins | None = None
    file_predicted: LoopMargins | None = None
    file_Kv_predicted: LoopMargins | None = None
    sweep: list[dict[str, Any]] = field(default_factory=list)
    tool_predicted: dict[str, float] = field(default_factory=dict)
    structure_deviation: float = math.nan
    confirmed: LoopMargins | None = None
    load_peak_confirmed: float = math.nan
    Kv_confirmed: LoopMargins | None = None
    tool_confirmed: dict[str, float] = field(default_factory=dict)
    commissioning: CommissioningResult | None = None
    frfs: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    error: str = ""


def _design_lines(P: MimoFrf) -> MimoFrf:
    """P on :data:`DESIGN_BAND_HZ`, thinned to about :data:`DESIGN_LINES` log-spaced lines."""
    Pb = P.band(*DESIGN_BAND_HZ)
    f = Pb.f_Hz
    want = np.geomspace(f[0], f[-1], DESIGN_LINES)
    idx = np.unique(np.searchsorted(f, want).clip(0, f.size - 1))
    return dataclasses.replace(Pb, f_Hz=f[idx], H=Pb.H[idx],
                               coherence=None if Pb.coherence is None else Pb.coherence[idx])


def measurement_scenario(sc: Scenario) -> Scenario:
    """The machine file with the identification's chirps widened to
    :data:`MEASUREMENT_CHIRP_HZ`, one sweep of :data:`MEASUREMENT_SWEEP_S` each."""
    sh = dataclasses.replace(sc.experiments.shaker, f_start_Hz=MEASUREMENT_CHIRP_HZ[0],
                             f_end_Hz=MEASUREMENT_CHIRP_HZ[1], duration_s=MEASUREMENT_SWEEP_S,
                             repeats=1, band_Hz=list(MEASUREMENT_BAND_HZ))
    return dataclasses.replace(sc, experiments=dataclasses.replace(sc.experiments, shaker=sh))


def _design(t: RackPinionTuning, sc: Scenario, opts: Any) -> None:
    from cosim.commissioning.identification import plant_interface

    assert t.P is not None
    iface = plant_interface(sc)
    loops = PlantLoops(_design_lines(t.P), iface)
    sh = sc.experiments.shaker
    shaker_band = (float(sh.band_Hz[0]), float(sh.band_Hz[1]))
    # The tool-tip prediction on P's own (fine) grid around the shaker's band.
    tool_loops = PlantLoops(t.P.band(shaker_band[0] - 2.0, shaker_band[1] + 2.0), iface)
    cycle_s = sc.timing.bus_cycle_us * 1e-6
    rp = sc.rackpinion
    designs = VelocityDesigns(loops, sc, opts.integral_ratio)
    c_file = settings_for(sc, rp.Kp_Nms_rad)
    t.file_predicted = loop_margins(loops.f_Hz, loops.velocity_loop(c_file))
    # The position loop: from POSITION_DESIGN_FLOOR_HZ (its crossover above it, where the
    # confirmation reads it) to below the bus cycle's Nyquist frequency.
    pos = (loops.f_Hz >= POSITION_DESIGN_FLOOR_HZ) & (loops.f_Hz < 0.45 / cycle_s)
    t.file_Kv_predicted = loop_margins(loops.f_Hz[pos], loops.position_loop(c_file)[pos])
    t.structure_deviation = structure_check(loops, c_file)
    for Kp in KP_SWEEP:
        p = designs.point(Kp)
        c = settings_for(sc, Kp, p.Ti_s)
        tool = predicted_tool_tip(tool_loops, c, shaker_band, sh.n_modes)
        paper = TABLE2.get(Kp)
        t.sweep.append({"Kp_Nms_rad": Kp, "Ti_s": p.Ti_s, "velocity_loop": p.margins.as_dict(),
                        "load_peak": p.load_peak, "tool_tip": tool,
                        "table2": None if paper is None else
                        {"f_Hz": paper[0], "zeta": paper[1]}})

    def kv_design(p: VelocityPoint) -> tuple[float, LoopMargins]:
        Tv = position_equivalent(loops, settings_for(sc, p.Kp_Nms_rad, p.Ti_s), cycle_s)
        return tune_position_gain(loops.f_Hz[pos], Tv[pos], cycle_s, opts.bounds,
                                  max_peak=opts.max_position_peak)

    # The search's check: on fewer lines (the position loop lives below ~150 Hz) and a
    # coarser Kv grid than tune_position_gain's, which then designs on the one accepted.
    fp = loops.f_Hz[pos]
    coarse = np.unique(np.searchsorted(fp, np.geomspace(fp[0], fp[-1], POSITION_CHECK_LINES)
                                       ).clip(0, fp.size - 1))
    target = opts.bounds.tightened(DESIGN_RESERVE)
    peak = max(opts.max_position_peak / DESIGN_RESERVE.ms, 1.0)

    def position_reason(p: VelocityPoint) -> str:
        try:
            kv_design(p)
        except TuningError as err:
            return str(err)
        return ""

    def leaves_position_loop(p: VelocityPoint) -> str:
        Tv = position_equivalent(loops, settings_for(sc, p.Kp_Nms_rad, p.Ti_s), cycle_s)
        for Kv in POSITION_CHECK_KV:
            m = loop_margins(fp[coarse], position_loop(fp[coarse], Tv[pos][coarse],
                                                       float(Kv), cycle_s))
            if math.isfinite(m.crossover_Hz) and min(margin_slack(m, target),
                                                     (peak - m.mt) * 100.0) >= 0.0:
                return position_reason(p)  # tune_position_gain designs it
        return "no position gain of the check meets the bounds"

    def keeps_file_position_loop(p: VelocityPoint) -> str:
        m = loop_margins(loops.f_Hz[pos], loops.position_loop(
            settings_for(sc, p.Kp_Nms_rad, p.Ti_s))[pos])
        bad = m.violations(opts.bounds.tightened(DESIGN_RESERVE))
        if not m.mt <= max(opts.max_position_peak / DESIGN_RESERVE.ms, 1.0):
            bad.append(f"closed-loop peak {m.mt:.3f} > {opts.max_position_peak:.3g}")
        if not bad:
            return ""
        return (f"the position loop at the machine file's Kv {rp.Kv_m_min_mm:g} (m/min)/mm "
                f"has {', '.join(bad)} (with the design reserve): relax the bounds, or tune "
                "the position gain too (--loop both)")

    if opts.loop == "position":  # the machine file's velocity gains
        best = VelocityPoint(rp.Kp_Nms_rad, rp.Ti_s, t.file_predicted,
                             float(np.max(np.abs(loops.load_velocity(c_file)))))
    else:
        both = opts.loop == "both"
        best = design_velocity(designs, opts.bounds,
                               accept=leaves_position_loop if both else keeps_file_position_loop,
                               explain=position_reason if both else None)
    t.Kp_Nms_rad, t.Ti_s = best.Kp_Nms_rad, best.Ti_s
    t.predicted, t.load_peak_predicted = best.margins, best.load_peak
    c = settings_for(sc, t.Kp_Nms_rad, t.Ti_s)
    L = loops.velocity_loop(c)
    t.frfs["predicted"] = (loops.f_Hz, L)
    band = (loops.f_Hz >= VELOCITY_BAND_HZ[0]) & (loops.f_Hz <= VELOCITY_BAND_HZ[1])
    t.predicted_on_confirmation_band = loop_margins(loops.f_Hz[band], L[band])
    if opts.loop == "velocity":
        t.Kv_m_min_mm = rp.Kv_m_min_mm
        Lp = loops.position_loop(settings_for(sc, t.Kp_Nms_rad, t.Ti_s))
        t.Kv_predicted = loop_margins(loops.f_Hz[pos], Lp[pos])
    else:
        Kv_1_s, t.Kv_predicted = kv_design(best)
        t.Kv_m_min_mm = Kv_1_s / KV_UNIT_1_S
    c = settings_for(sc, t.Kp_Nms_rad, t.Ti_s, t.Kv_m_min_mm)
    Lp = loops.position_loop(c)
    t.frfs["position_predicted"] = (loops.f_Hz, Lp)
    pb = (loops.f_Hz >= POSITION_BAND_HZ[0]) & (loops.f_Hz <= POSITION_BAND_HZ[1])
    t.Kv_predicted_on_confirmation_band = loop_margins(loops.f_Hz[pb], Lp[pb])
    t.tool_predicted = predicted_tool_tip(tool_loops, c, shaker_band, sh.n_modes)
    # For the confirmation's chirp amplitude: the master's torque per set-point, N m/(m/s).
    V = loops.velocity_closed(c)
    t.frfs["torque_per_v_set"] = (loops.f_Hz, V[:, loops.ny, 1] / iface.r_pinion_m_per_rad)


def velocity_loop_from_trace(excitation_m_s: np.ndarray, torque_Nm: np.ndarray,
                             v_load_m_s: np.ndarray, Kp: float, Ki: float, drive: DriveLoop,
                             tick_s: float) -> tuple[Frf, np.ndarray]:
    """The open velocity loop from one set-point chirp and the master's torque it drove,
    ``L = K/(τ1/v_set) − 1`` with ``K`` the drive's PI (Tustin), as
    :func:`cosim.analysis.loop_tuning.loop_from_closed_loop` forms it, but estimated over
    the whole sweep at once (boxcar: the chirp starts from rest and the axis is at rest
    again at its end, so the ratio of the transforms is leakage-free; a Welch average of
    1 s segments is not, where the chirp sweeps through the carriage's mode in a tenth of
    a second and it rings for longer); and the load velocity over the set-point
    ``v_carriage/v_set`` on the same band.

    Parameters
    ----------
    excitation_m_s, torque_Nm, v_load_m_s : ndarray
        The trace at the tick: the chirp on the velocity set-point (m/s), the master's
        torque (N m), the carriage velocity (m/s).
    Kp, Ki : float
        The drive's PI, N m/(m/s) and N m/m.
    drive : DriveLoop
        ``Ka``, ``Kt``, current loop.
    tick_s : float
        Drive tick, s.

    Returns
    -------
    L : Frf
        On :data:`VELOCITY_BAND_HZ`.
    load : ndarray of complex
        ``v_carriage/v_set`` there.
    """
    n = len(excitation_m_s)
    frf = h1_frf(excitation_m_s, np.column_stack([torque_Nm, v_load_m_s]), 1.0 / tick_s,
                 nperseg=n, noverlap=0, window="boxcar", detrend="constant")
    keep = (frf.f_Hz >= VELOCITY_BAND_HZ[0]) & (frf.f_Hz <= VELOCITY_BAND_HZ[1])
    f = frf.f_Hz[keep]
    K = controller_response(Kp, Ki, drive, f, tick_s)
    H = frf.H[keep]
    return Frf(f, K / H[:, 0] - 1.0, None, "e", ("v_fb",)), H[:, 1]


def position_loop_from_trace(demand_m: np.ndarray, actual_m: np.ndarray,
                             cycle_s: float) -> Frf:
    """The open position loop ``L_p = T/(1 − T)`` from the demand chirp and the latched
    scale (``T = x/x_d``), over the whole record at once (boxcar: the tapered chirp starts
    and ends at rest), on :data:`POSITION_BAND_HZ`."""
    n = len(demand_m)
    frf = h1_frf(demand_m, actual_m, 1.0 / cycle_s, nperseg=n, noverlap=0, window="boxcar",
                 detrend="constant")
    keep = (frf.f_Hz >= POSITION_BAND_HZ[0]) & (frf.f_Hz <= POSITION_BAND_HZ[1])
    T = frf.H[keep]
    return Frf(frf.f_Hz[keep], T / (1.0 - T), None, "e", ("x",))


def _loops_run(t: RackPinionTuning, sc: Scenario, out_dir: Path, progress: bool) -> None:
    """The closed velocity loop (set-point chirp) and the closed position loop (demand
    chirp) at the proposed gains, written by SDO at bring-up."""
    from cosim.commissioning.session import CommissioningSession
    from cosim.machine import OBJ_TENSION_TORQUE
    from drivers.cia402 import OperationMode
    from drivers.firmware_api import ExcitationPoint

    rp = dataclasses.replace(sc.rackpinion, Kp_Nms_rad=t.Kp_Nms_rad, Ti_s=t.Ti_s,
                             Kv_m_min_mm=t.Kv_m_min_mm)
    dsc = drive_scenario(dataclasses.replace(sc, rackpinion=rp))
    g = dsc.drive.gains
    drive = DriveLoop(Ka=g.Ka, Kt=g.Kt, current_tau_s=g.current_tau_s)
    f, tv = t.frfs["torque_per_v_set"]
    keep = (f >= VELOCITY_CHIRP_HZ[0]) & (f <= VELOCITY_CHIRP_HZ[1])
    amp = CHIRP_TORQUE_SHARE * g.torque_limit_Nm / float(np.max(np.abs(tv[keep])))
    out_dir.mkdir(parents=True, exist_ok=True)
    session = CommissioningSession(dsc, out_dir, entity=ENTITY, blueprint_images=[],
                                   total_sim_s=VELOCITY_CHIRP_S + POSITION_CHIRP_S + 2.0,
                                   progress=progress)
    with session:
        session.configure(OperationMode.CSV)
        session.enable()
        session.sdo_write((OBJ_TENSION_TORQUE, 1, rp.preload_percent))
        session.event(f"proposed gains: Kp {t.Kp_Nms_rad:.6g} N m s/rad, Ti {t.Ti_s:.6g} s "
                      f"(drive Kp {g.Kp:.6g}, Ki {g.Ki:.6g}), Kv {t.Kv_m_min_mm:.6g} (m/min)/mm")
        session.run(SETTLE_CYCLES)  # the preload settles (CSV, set-point 0)
        session.step_done("bring-up (CSV) and preload")
        m = session.measure(ExcitationPoint.VELOCITY, amp, VELOCITY_CHIRP_HZ[0],
                            VELOCITY_CHIRP_HZ[1], VELOCITY_CHIRP_S, repeats=1, node=0)
        L, load = velocity_loop_from_trace(m.excitation, m.signals["torque_Nm"],
                                           m.signals["v_load_m_s"], g.Kp, g.Ki, drive,
                                           m.tick_s)
        t.confirmed = loop_margins(L.f_Hz, L.H)
        t.frfs["confirmed"] = (L.f_Hz, L.H)
        t.load_peak_confirmed = float(np.max(np.abs(load)))
        session.step_done("velocity loop at the proposal")
        cycle_s = session.master.clock.cycle_ns * 1e-9
        Kv_1_s = t.Kv_m_min_mm * KV_UNIT_1_S
        x0 = session.cnc.axis.actual.scale_position_m
        session.run(50, lambda t_ns, a: Kv_1_s * (x0 - a.scale_position_m))
        chirp = DemandChirp(Kv_1_s, x0, True, session.master.clock.time_ns * 1e-9 + 2 * cycle_s,
                            POSITION_CHIRP_S, POSITION_CHIRP_M, POSITION_CHIRP_HZ)
        session.run(math.ceil((POSITION_CHIRP_S + 0.2) / cycle_s), chirp)
        d, x = np.asarray(chirp.demand), np.asarray(chirp.actual)
        Lp = position_loop_from_trace(d, x, cycle_s)
        t.Kv_confirmed = loop_margins(Lp.f_Hz, Lp.H)
        t.frfs["position_confirmed"] = (Lp.f_Hz, Lp.H)
        t.frfs["position_traces"] = (d, x)
        session.step_done("position loop at the proposal")
        session.stop()
    np.savez_compressed(out_dir / "traces.npz", velocity_excitation_m_s=m.excitation,
                        velocity_torque_Nm=m.signals["torque_Nm"],
                        velocity_v_load_m_s=m.signals["v_load_m_s"], tick_s=m.tick_s,
                        position_demand_m=d, position_actual_m=x, cycle_s=cycle_s,
                        drive_Kp=g.Kp, drive_Ki=g.Ki, Kv_1_s=Kv_1_s)


def _confirmation(t: RackPinionTuning, sc: Scenario, out_dir: Path, progress: bool) -> None:
    from cosim.commissioning.rackpinion import run_rackpinion

    rp = dataclasses.replace(sc.rackpinion, Kp_Nms_rad=t.Kp_Nms_rad, Ti_s=t.Ti_s,
                             Kv_m_min_mm=t.Kv_m_min_mm)
    res = run_rackpinion(dataclasses.replace(sc, rackpinion=rp), out_dir, progress=progress)
    t.commissioning = res
    m = res.summary["tool_tip_mode"]
    t.tool_confirmed = {"f_Hz": float(m["f_Hz"]), "zeta": float(m["zeta"])}
    _loops_run(t, sc, out_dir / "loops", progress)


def tuning_verdicts(t: RackPinionTuning, opts: Any) -> list[Verdict]:
    """The confirmed margins against the bounds and their predictions (on the band each
    was measured on), the load peak, the tool-tip mode against its prediction, and the
    commissioning job's own verdicts."""
    b = opts.bounds
    out: list[Verdict] = []
    for loop, conf, pred in (("velocity loop", t.confirmed, t.predicted_on_confirmation_band),
                             ("position loop", t.Kv_confirmed,
                              t.Kv_predicted_on_confirmation_band)):
        if conf is None or pred is None:
            continue
        out += [
            at_least(f"{loop}: phase margin (confirmation run)", conf.pm_deg, b.pm_deg, "deg"),
            at_least(f"{loop}: gain margin (confirmation run)", conf.gm_dB, b.gm_dB, "dB"),
            at_most(f"{loop}: Ms (confirmation run)", conf.ms, b.ms, ""),
            at_most(f"{loop}: |phase margin − predicted|", abs(conf.pm_deg - pred.pm_deg),
                    AGREEMENT.pm_deg, "deg"),
            at_most(f"{loop}: |Ms / predicted − 1|", abs(conf.ms / pred.ms - 1.0),
                    AGREEMENT.ms - 1.0, ""),
        ]
        if math.isfinite(conf.gm_dB) and math.isfinite(pred.gm_dB):
            out.append(at_most(f"{loop}: |gain margin − predicted|",
                               abs(conf.gm_dB - pred.gm_dB), AGREEMENT.gm_dB, "dB"))
        if loop == "velocity loop" and opts.loop != "position":
            out.append(at_most("velocity loop: peak of |v_carriage/v_set| (confirmation run; "
                               "the carriage's mode on the drives, not damped by the motors' "
                               "PIs)", t.load_peak_confirmed, opts.max_load_peak, "",
                               advisory=True))
        if loop == "position loop" and opts.loop != "velocity":
            out.append(at_most("position loop: peak of |x/x_d| (confirmation run)", conf.mt,
                               opts.max_position_peak, ""))
    if t.tool_confirmed and t.tool_predicted:
        c, p = t.tool_confirmed, t.tool_predicted
        out.append(at_most("tool-tip mode: |f / predicted − 1| (confirmation run)",
                           abs(100.0 * (c["f_Hz"] / p["f_Hz"] - 1.0)),
                           MODEL_TOLERANCE["f_Hz"], "%"))
        out.append(at_most("tool-tip mode: |ζ − predicted| (confirmation run, percentage "
                           "points)", abs(100.0 * (c["zeta"] - p["zeta"])),
                           MODEL_TOLERANCE["zeta"], "pp"))
    if t.commissioning is not None:
        out += [dataclasses.replace(v, criterion=f"commissioning at the proposal: {v.criterion}")
                for v in t.commissioning.verdicts]
    return out


def _m(m: LoopMargins | None) -> dict[str, Any] | None:
    return None if m is None else m.as_dict()


def _summary(t: RackPinionTuning, sc: Scenario, opts: Any) -> dict[str, Any]:
    rp = sc.rackpinion
    r = pinion_radius_m(sc)
    proposal = None
    if math.isfinite(t.Kp_Nms_rad) and t.predicted is not None:
        proposal = {"Kp_Nms_rad": t.Kp_Nms_rad, "Ti_s": t.Ti_s, "Kv_m_min_mm": t.Kv_m_min_mm,
                    # the drive's gains (N m/(m/s), N m/m), as the CLI's lines print them
                    "Kp": t.Kp_Nms_rad / r, "Ki": t.Kp_Nms_rad / (t.Ti_s * r),
                    "acc_gain_s": 0.0, "predicted": t.predicted.as_dict(),
                    "predicted_on_confirmation_band": _m(t.predicted_on_confirmation_band),
                    "load_peak_predicted": t.load_peak_predicted,
                    "tool_tip_predicted": t.tool_predicted}
    axis = {
        "error": t.error or None,
        "file_gains": {"Kp_Nms_rad": rp.Kp_Nms_rad, "Ti_s": rp.Ti_s,
                       "Kv_m_min_mm": rp.Kv_m_min_mm},
        "file_velocity_loop": {"predicted": _m(t.file_predicted)},
        "proposal": proposal,
        "velocity_loop_confirmed": _m(t.confirmed),
        "load_peak_confirmed": t.load_peak_confirmed,
        "position_loop": {"file_Kv_1_s": rp.Kv_m_min_mm * KV_UNIT_1_S,
                          "file_Kv_predicted": _m(t.file_Kv_predicted),
                          "Kv_1_s": t.Kv_m_min_mm * KV_UNIT_1_S,
                          "Kv_m_min_mm": t.Kv_m_min_mm,
                          "predicted": _m(t.Kv_predicted),
                          "predicted_on_confirmation_band":
                              _m(t.Kv_predicted_on_confirmation_band),
                          "confirmed": _m(t.Kv_confirmed)},
        "tool_tip": {"predicted": t.tool_predicted, "confirmed": t.tool_confirmed},
        "kp_sweep": t.sweep,
        "loop_structure_deviation": t.structure_deviation,
    }
    return {
        "machine": sc.machine.name,
        "command": "tune",
        "loop": opts.loop,
        "bounds": dataclasses.asdict(opts.bounds),
        "max_load_peak": opts.max_load_peak,
        "max_position_peak": opts.max_position_peak,
        "integral_ratio": opts.integral_ratio,
        "measurement": {"chirp_Hz": list(MEASUREMENT_CHIRP_HZ),
                        "band_Hz": list(MEASUREMENT_BAND_HZ),
                        "design_band_Hz": list(DESIGN_BAND_HZ)},
        "axes": {sc.axes[0].name: axis},
    }


def write_gains_toml(path: Path, t: RackPinionTuning) -> Path:
    """``gains.toml``: the ``[rackpinion]`` machine-file fragment of the proposal.

    Raises
    ------
    OutputWriteError
        If it cannot be written.
    """
    text = ("# cosim tune: the confirmed proposal; paste into the machine file or give with "
            "--set\n[rackpinion]\n"
            f"Kp_Nms_rad = {t.Kp_Nms_rad:.6g}       # velocity PI gain, N m s/rad\n"
            f"Ti_s = {t.Ti_s:.6g}             # velocity PI integral time, s\n"
            f"Kv_m_min_mm = {t.Kv_m_min_mm:.6g}      # position gain on the scale, "
            "(m/min)/mm\n")
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as err:
        raise OutputWriteError(f"cannot write {path}: {err}") from err
    return path


def run_rackpinion_tune(scenario: Scenario, out_dir: Path, options: Any = None, *,
                        progress: bool = True) -> CommissioningResult:
    """Measure P, design Kp and Kv from it, confirm them, and write the results (see the
    module docstring).

    Parameters
    ----------
    scenario : Scenario
        A ``rackpinion`` machine file.
    out_dir : Path
        ``measurement/``, ``confirmation/``, ``summary.json``, ``report.md`` and, when
        confirmed, ``gains.toml`` go here.
    options : cosim.commissioning.tuning.TuneOptions, optional
        Bounds, peaks, integral ratio and which loops (default: its defaults).
    progress : bool
        Show progress bars.

    Returns
    -------
    CommissioningResult
        ``ok`` False when no design meets the bounds (nothing is confirmed) or the
        confirmation fails; its verdicts say which.

    Raises
    ------
    cosim.errors.CommissioningError
        If a run fails; the files so far are kept.
    """
    from cosim.commissioning.identification import run_identification
    from cosim.commissioning.tuning import TuneOptions

    opts = options or TuneOptions()
    t_wall0 = time.perf_counter()
    t = RackPinionTuning()
    t.P = run_identification(measurement_scenario(scenario), out_dir / "measurement",
                             progress=progress)
    verdicts: list[Verdict] = []
    try:
        _design(t, scenario, opts)
    except TuningError as err:
        t.error = str(err)
        loop = "position" if math.isfinite(t.Kp_Nms_rad) else "velocity"
        verdicts.append(at_least(f"{loop} loop: a design meets the bounds", 0.0, 1.0, ""))
    if not t.error:
        _confirmation(t, scenario, out_dir / "confirmation", progress)
        verdicts = tuning_verdicts(t, opts)
    summary = _summary(t, scenario, opts)
    result = CommissioningResult(summary, out_dir, verdicts, artifacts={"tuning": t})
    files: dict[str, str] = {}
    if result.ok:
        write_gains_toml(out_dir / GAINS_TOML, t)
        files["gains"] = GAINS_TOML
    summary["files"] = files
    summary["wall_time_s"] = time.perf_counter() - t_wall0
    result.write_summary()
    if scenario.output.report:
        write_tuning_report(result, scenario, out_dir)
    return result


# ---------------------------------------------------------------------------- the report


def _pct(z: float | None) -> float | None:
    return None if z is None else 100.0 * z


def write_tuning_report(result: CommissioningResult, sc: Scenario, out_dir: Path) -> Path:
    """``report.md``: the verdicts, the Kp sweep beside Table 2, the proposal, predicted
    against confirmed, and the open loops' Bode plots."""
    from cosim.commissioning.verdict import verdict_section

    t: RackPinionTuning = result.artifacts["tuning"]
    s = result.summary
    b = s["bounds"]
    rp = sc.rackpinion
    sections = [verdict_section(result.verdicts)]
    head = Section("Method", [
        ("The open-loop plant P (tool-tip force and both motor torques in; tool tip, motor "
        "velocities and scale out) is identified at the paper's low gains with the chirps "
        f"widened to {MEASUREMENT_CHIRP_HZ[0]:g}–{MEASUREMENT_CHIRP_HZ[1]:g} Hz "
        "(`measurement/P_identified.uff`). Every loop is predicted from P by the lower LFT "
        "with the firmware's controller (Tustin at the tick, the position loop at the bus "
        "cycle with its cycle of delay). The velocity loop's L is the loop the master's PI "
        "sees from the common velocity set-point, `L = M/(τ1/φ̇set) − 1` (the slave follows "
        "the set-point; the torque equalisation runs); the position loop is "
        "`L_p = K_pos·x_scale/φ̇set` on the closed velocity loop. Assembled again, they give "
        "the LFT's closed position loop to a relative deviation of "
        f"{t.structure_deviation:.1e}."),
        f"Bounds: phase margin ≥ {b['pm_deg']:g}°, gain margin ≥ {b['gm_dB']:g} dB, Ms ≤ "
        f"{b['ms']:g} for both loops, |x/x_d| ≤ {s['max_position_peak']:.3g}; the design "
        f"keeps {DESIGN_RESERVE.pm_deg:g}°, {DESIGN_RESERVE.gm_dB:g} dB and Ms "
        f"/{DESIGN_RESERVE.ms:g} inside them. |v_carriage/v_set| ≤ "
        f"{s['max_load_peak']:.3g} is advisory: the carriage's mode on the two drives is "
        "not damped by the motors' velocity PIs. Kp is the gain of the highest first "
        "crossover (|L| > 1 from the bottom of the band up to it) that meets the bounds and "
        "leaves a position loop that meets them (with the proposed Kv, or with the machine "
        "file's under `--loop velocity`); Ti "
        + ("is the machine file's." if s["integral_ratio"] is None else
           f"is crossover/{s['integral_ratio']:g}."),
    ])
    sections.append(head)
    rows: list[Sequence[object]] = []
    for row in t.sweep:
        v = row["velocity_loop"]
        tool, paper = row["tool_tip"], row["table2"] or {}
        rows.append([row["Kp_Nms_rad"], tool["f_Hz"], _pct(tool["zeta"]), paper.get("f_Hz"),
                     _pct(paper.get("zeta")), v["first_crossover_Hz"], v["crossover_Hz"],
                     v["pm_deg"], v["gm_dB"], v["ms"], row["load_peak"]])
    if math.isfinite(t.Kp_Nms_rad) and t.predicted is not None and t.tool_predicted:
        m = t.predicted
        rows.append([f"**{t.Kp_Nms_rad:.4g} (proposal)**", t.tool_predicted["f_Hz"],
                     _pct(t.tool_predicted["zeta"]), None, None, m.first_crossover_Hz,
                     m.crossover_Hz, m.pm_deg, m.gm_dB, m.ms, t.load_peak_predicted])
    sweep = Section("Velocity gain against the tool-tip mode (Table 2)", [
        (f"Predicted from P at Ti {rp.Ti_s * 1e3:g} ms, Kv {rp.Kv_m_min_mm:g} (m/min)/mm, "
        f"preload {rp.preload_percent:g} %; the tool-tip mode fitted with its neighbour on "
        "the shaker's band as the linear model's Table 2 is (residual terms, uniform "
        f"weights); velocity-loop margins on {DESIGN_BAND_HZ[0]:g}–{DESIGN_BAND_HZ[1]:g} Hz, "
        "the least phase margin over all crossovers."),
        _finding(t)],
        [Table(["Kp [N m s/rad]", "f pred. [Hz]", "ζ pred. [%]", "f Table 2 [Hz]",
                "ζ Table 2 [%]", "first crossover [Hz]", "last crossover [Hz]",
                "phase margin [°]", "gain margin [dB]", "Ms", "|v_carriage/v_set| peak"],
               rows)])
    sections.append(sweep)
    if t.error:
        sections.append(Section("No proposal", [t.error]))
    else:
        def mrow(name: str, m: LoopMargins | None) -> list[object]:
            if m is None:
                return [name, None, None, None, None]
            return [name, m.crossover_Hz, m.pm_deg, m.gm_dB, m.ms]

        tc, tp = t.tool_confirmed, t.tool_predicted
        sections.append(Section("Proposal, predicted and confirmed", [
            (f"Machine file: Kp {rp.Kp_Nms_rad:g} N m s/rad, Ti {rp.Ti_s * 1e3:g} ms, Kv "
            f"{rp.Kv_m_min_mm:g} (m/min)/mm. Proposal: Kp {t.Kp_Nms_rad:.4g} N m s/rad, Ti "
            f"{t.Ti_s * 1e3:.4g} ms, Kv {t.Kv_m_min_mm:.4g} (m/min)/mm "
            f"({t.Kv_m_min_mm * KV_UNIT_1_S:.4g} 1/s)."),
            ("Confirmed: the commissioning job at the proposal (`confirmation/`: the shaker "
            "gives the tool-tip mode) and a chirp on the velocity set-point and one on the "
            "position demand (`confirmation/loops/`), their open loops recomputed from the "
            f"traces alone; margins on {VELOCITY_BAND_HZ[0]:g}–{VELOCITY_BAND_HZ[1]:g} Hz "
            f"(velocity) and {POSITION_BAND_HZ[0]:g}–{POSITION_BAND_HZ[1]:g} Hz (position).")],
            [Table(["loop", "crossover [Hz]", "phase margin [°]", "gain margin [dB]", "Ms"], [
                mrow("velocity, machine file (predicted)", t.file_predicted),
                mrow("velocity, proposal (predicted)", t.predicted_on_confirmation_band),
                mrow("velocity, proposal (confirmed)", t.confirmed),
                mrow("position, machine file (predicted)", t.file_Kv_predicted),
                mrow("position, proposal (predicted)", t.Kv_predicted_on_confirmation_band),
                mrow("position, proposal (confirmed)", t.Kv_confirmed)]),
             Table(["tool-tip mode", "f [Hz]", "ζ [%]"], [
                 ["predicted", tp.get("f_Hz"), _pct(tp.get("zeta"))],
                 ["confirmed (shaker)", tc.get("f_Hz"), _pct(tc.get("zeta"))]])],
            _plots(t, out_dir)))
        if s.get("files"):
            sections.append(Section("Gains", [(f"`{GAINS_TOML}`: the `[rackpinion]` fragment "
                                              "of the confirmed proposal.")]))
        else:
            sections.append(Section("Gains", ["No gains file: the proposal did not pass."]))
    return write_report(out_dir / "report.md", f"Tuning of {sc.machine.name}", sections)


def _finding(t: RackPinionTuning) -> str:
    """What the sweep says about the damping optimum against the margin optimum."""
    if not t.sweep:
        return ""
    z = [row["tool_tip"]["zeta"] for row in t.sweep]
    kp = [row["Kp_Nms_rad"] for row in t.sweep]
    best = kp[int(np.argmax(z))]
    text = (f"Predicted tool-tip damping falls from {100 * z[0]:.2f} % at Kp {kp[0]:g} to "
            f"{100 * z[-1]:.2f} % at Kp {kp[-1]:g}; it is highest at the smallest gain of the "
            f"sweep (Kp {best:g}), as Table 2 implies.")
    if t.tool_predicted and math.isfinite(t.Kp_Nms_rad):
        text += (f" The margin-optimal tuner maximises the velocity loop's first crossover, "
                 "which rises with Kp, and proposes the highest Kp its bounds allow, "
                 f"Kp {t.Kp_Nms_rad:.3g} N m s/rad, where the predicted tool-tip damping is "
                 f"{100 * t.tool_predicted['zeta']:.2f} %: it does not find the damping "
                 "optimum (the damping needs its own objective).")
    return text


def _plots(t: RackPinionTuning, out_dir: Path) -> list[tuple[str, Path]]:
    from cosim.plots import bode_plot

    out: list[tuple[str, Path]] = []

    def frf(key: str) -> Frf | None:
        if key not in t.frfs:
            return None
        f, H = t.frfs[key]
        return Frf(f, H, None, "e", ("L",))

    for conf_key, pred_key, name, file in (
            ("confirmed", "predicted", "velocity", "tune_velocity_loop.png"),
            ("position_confirmed", "position_predicted", "position", "tune_position_loop.png")):
        conf, pred = frf(conf_key), frf(pred_key)
        if conf is None:
            continue
        path = out_dir / file
        bode_plot(path, [conf], {f"{name} loop predicted from P": pred} if pred else {},
                  f"Open {name} loop at the proposal", labels=[f"{name} loop, confirmation run"],
                  quantities=["L"], show_coherence=False)
        out.append(((f"open {name} loop: predicted from P (dashed) and recomputed from the "
                    "confirmation run (solid)"), path))
    return out

