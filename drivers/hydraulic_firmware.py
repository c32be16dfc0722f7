"""Hydraulic axis firmware of the press brake (docs/physics.md §3): the Python twin.

The same algorithm runs in C inside the press-brake FMU (``fmus/pressbrake/hydraulic_axis.c``,
FMI variables ``hy1_*`` / ``hy2_*``), once per 125 µs drive tick, commanded once per 1 ms
bus cycle. :class:`HydraulicAxisFirmware` follows the C source operation for operation so
the two paths agree to rounding (tests/test_hydraulic_firmware.py checks 1e-9).

Control law, per tick k (0-based) of a cycle of n ticks (dt = tick):

1. Reference (CSP-like): the position target of the cycle is interpolated linearly from
   the previous cycle's target, ``x_ref = x_prev + (x_t - x_prev)(k + 1)/n``, and the
   velocity feed-forward is ``v_ff = (x_t - x_prev)/(n dt)`` (first active tick after OFF:
   ``x_prev := x_t``).
2. Position PI on the 0.005 mm encoder, ``e = x_ref - y_enc``, ``v_cmd = v_ff + Kv e + Ki I``,
   ``I = ∫ e dt``. The encoder is *not* differentiated: at 8 kHz one 5 µm count is 40 mm/s.
3. Valve, by meter-in flow linearisation (docs/physics.md §3 orifice law): going down
   ``u_pos = v_cmd A_A / (K sqrt(p_s - pA))``, going up ``v_cmd A_B / (K sqrt(p_s - pB))``
   (drop floored at ``dp_min``), so the loop gain in velocity stays Kv whatever the load
   pressure; minus the dynamic (high-passed) force
   feedback ``K_dpf (F - F_lp)``, with ``F = pA A_A - pB A_B`` from the two chamber pressure
   transducers and ``F_lp' = (F - F_lp)/tau_dpf`` (forward Euler).
4. Limit (min-select override): ``u_max = K_pl (p_limit - pA)``; in PRESS mode also
   ``u_max_F = (K_pl / A_A)(F_limit - F)``. ``u = min(u_pos, u_max)``, then ``u`` is clipped
   to the valve range ±1.
5. Anti-windup: the integral is only advanced when neither the limit nor the valve
   saturation clipped ``u`` in the direction the error pushes, and only while
   ``|e| <= e_band``: the transient lag while the oil column (β·A_A²/V_A ≈ 1.5e8 N/m) takes
   up the bending force must not charge the integral (with a hard 0.5 m/s² stop of the
   pressing ramp it cuts the Y1 overshoot into the sheet from 31 to 4 µm).

Why this structure: docs/physics.md §3 gives ζ_h ≈ 0.007 from leakage and viscous friction,
which bounds a plain P loop to Kv < 2ζ_h ω_h ≈ 9 1/s, and a P loop leaves a load error
(a 20 kN step at mid-stroke leaves ≈ 0.1 mm with Kv = 8). Hence position *PI* (defaults
Kv = 30 1/s, Ki = 300 1/s²): the integral removes the load error (bending depth within
2 µm). The flow linearisation keeps the loop gain at Kv from no load to the ≈ 100 bar of
the bend. The *dynamic pressure feedback* damps the hydraulic mode like a leakage orifice
without its static stiffness loss (the high-pass removes weight and bending force);
measured, its effect in this plant is modest (pressure ripple after a 20 kN step 2.9 vs
3.3 bar), because the open valve and the counterbalance valves already damp the mode in
motion, so it is kept as margin (``K_dpf_per_N = 0`` switches it off). Pressure feedback
rather than velocity feedback, because the encoder would need heavy filtering. The
min-select override is the usual press pressure limit: it only ever closes the valve
towards the cap side, so the cap pressure cannot exceed ``p_limit`` by more than the
override's small proportional droop; it cannot lower the cap pressure while the cap side
meters out (braking an upward move).

Modes: :data:`MODE_OFF` (valve 0, states cleared), :data:`MODE_POSITION` and
:data:`MODE_PRESS` (position control plus the force limit ``force_limit_N``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.errors import FirmwareError

#: Modes (the FMU's hy<i>_mode values).
MODE_OFF = 0
MODE_POSITION = 1
MODE_PRESS = 2
_MODES = (MODE_OFF, MODE_POSITION, MODE_PRESS)


@dataclass(frozen=True)
class HydraulicGains:
    """Gains and limits of one hydraulic axis (FMI parameters ``hy<i>_<field>``).

    Attributes
    ----------
    Kv : float
        Position loop gain, 1/s.
    Ki : float
        Position integral gain, 1/s² (velocity per position-error integral).
    K_valve : float
        Valve flow gain per metering edge at full opening, m³/(s·√Pa) (docs/physics.md §3).
    p_supply_Pa : float
        Nominal supply pressure for the flow linearisation, Pa.
    dp_min_Pa : float
        Floor of the metering drop in the flow linearisation, Pa (bounds the gain near stall).
    K_dpf_per_N : float
        Dynamic force (pressure) feedback gain, valve per N of high-passed cylinder force.
    tau_dpf_s : float
        Time constant of the high-pass of the force feedback, s.
    e_band_m : float
        The integral only runs while ``|e| <= e_band_m``, m.
    K_pl_per_Pa : float
        Gain of the pressure/force limit override, valve per Pa of margin.
    p_limit_Pa : float
        Cap-side (A) pressure limit, Pa (gauge).
    A_A_m2 : float
        Cap-side piston area, m² (to turn the pressure override gain into a force gain).
    A_B_m2 : float
        Rod-side piston area, m² (cylinder force from the two pressures).
    """

    Kv: float = 30.0
    Ki: float = 300.0
    K_valve: float = 6.75e-7
    p_supply_Pa: float = 210e5
    dp_min_Pa: float = 10e5
    K_dpf_per_N: float = 4e-6
    tau_dpf_s: float = 0.005
    e_band_m: float = 30e-6
    K_pl_per_Pa: float = 3e-7
    p_limit_Pa: float = 200e5
    A_A_m2: float = 0.031415926535897934
    A_B_m2: float = 0.016022122533307946

    def check(self, prefix: str = "") -> None:
        """Raise :class:`FirmwareError` naming ``prefix + field`` for a bad value."""
        positive = (
            "e_band_m",
            "K_valve",
            "p_supply_Pa",
            "dp_min_Pa",
            "tau_dpf_s",
            "K_pl_per_Pa",
            "p_limit_Pa",
            "A_A_m2",
            "A_B_m2",
        )
        for name in ("Kv", "Ki", "K_dpf_per_N", *positive):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0 or (name in positive and value == 0.0):
                rule = "must be > 0" if name in positive else "must be >= 0"
                raise FirmwareError(f"{prefix}{name} = {value!r} {rule}")


@dataclass(frozen=True)
class HydraulicCommand:
    """The cyclic command of one axis, held over a bus cycle.

    Attributes
    ----------
    mode : int
        :data:`MODE_OFF`, :data:`MODE_POSITION` or :data:`MODE_PRESS`.
    position_target_m : float
        Position target at the end of the cycle, m (down from the top of stroke).
    force_limit_N : float
        Cylinder force limit in :data:`MODE_PRESS`, N (+ down).
    """

    mode: int = MODE_OFF
    position_target_m: float = 0.0
    force_limit_N: float = 1e9

    def check(self, prefix: str = "") -> None:
        """Raise :class:`FirmwareError` naming the offending mode or target."""
        if self.mode not in _MODES:
            raise FirmwareError(f"{prefix}mode = {self.mode!r} is not one of {_MODES}")
        if not math.isfinite(self.position_target_m):
            raise FirmwareError(
                f"{prefix}position_target = {self.position_target_m!r} must be finite"
            )
        if not math.isfinite(self.force_limit_N):
            raise FirmwareError(f"{prefix}force_limit = {self.force_limit_N!r} must be finite")


class HydraulicAxisFirmware:
    """State and per-tick step of one hydraulic axis controller (twin of hydraulic_axis.c).

    Parameters
    ----------
    gains : HydraulicGains
        Checked on construction.
    """

    def __init__(self, gains: HydraulicGains) -> None:
        gains.check()
        self.gains = gains
        self.reset()

    def reset(self) -> None:
        """Power-on state: OFF, integral and filters cleared."""
        self.first = True
        self.integral_m_s = 0.0  # ∫ e dt, m s
        self.force_lp_N = 0.0
        self.x_prev_target_m = 0.0
        self.limited = False
        self.position_error_m = 0.0
        self.force_N = 0.0
        self.valve = 0.0

    def tick(
        self,
        command: HydraulicCommand,
        y_enc_m: float,
        pA_Pa: float,
        pB_Pa: float,
        dt_s: float,
        k: int,
        n: int,
    ) -> float:
        """One drive tick; returns the valve command (normalised, ±1) to hold over it.

        Parameters
        ----------
        command : HydraulicCommand
            The command of this bus cycle.
        y_enc_m : float
            Encoder position at the tick start, m.
        pA_Pa, pB_Pa : float
            Cap- and rod-side pressures at the tick start, Pa.
        dt_s : float
            Drive tick, s.
        k, n : int
            Tick index in the cycle (0-based) and ticks per cycle.
        """
        g = self.gains
        force = pA_Pa * g.A_A_m2 - pB_Pa * g.A_B_m2
        self.force_N = force
        self.limited = False
        if command.mode == MODE_OFF:
            self.reset()
            self.force_N = force
            return 0.0
        if self.first:
            self.first = False
            self.x_prev_target_m = command.position_target_m
            self.force_lp_N = force
            self.integral_m_s = 0.0
        x_t = command.position_target_m
        x_p = self.x_prev_target_m
        x_ref = x_p + (x_t - x_p) * (k + 1) / n
        v_ff = (x_t - x_p) / (n * dt_s)
        e = x_ref - y_enc_m
        v_cmd = v_ff + g.Kv * e + g.Ki * self.integral_m_s
        # meter-in flow linearisation: Q = K u sqrt(p_s - p_in), Q = A v
        if v_cmd >= 0.0:
            dp = g.p_supply_Pa - pA_Pa
            area = g.A_A_m2
        else:
            dp = g.p_supply_Pa - pB_Pa
            area = g.A_B_m2
        dp = max(dp, g.dp_min_Pa)
        u_pos = v_cmd * area / (g.K_valve * math.sqrt(dp))
        u_pos = u_pos - g.K_dpf_per_N * (force - self.force_lp_N)
        self.force_lp_N = self.force_lp_N + (force - self.force_lp_N) * (dt_s / g.tau_dpf_s)
        u_max = g.K_pl_per_Pa * (g.p_limit_Pa - pA_Pa)
        if command.mode == MODE_PRESS:
            u_max_f = (g.K_pl_per_Pa / g.A_A_m2) * (command.force_limit_N - force)
            u_max = min(u_max, u_max_f)
        u = u_pos
        if u > u_max:
            u = u_max
            self.limited = True
        clipped_up = u > 1.0
        clipped_down = u < -1.0
        if clipped_up:
            u = 1.0
        elif clipped_down:
            u = -1.0
        # conditional integration: no windup while a limit holds the valve back
        # and none outside the error band (the transient lag while the oil column and the
        # sheet take up the bending force must not charge the integral: overshoot)
        if (
            not ((self.limited or clipped_up) and e > 0.0)
            and not (clipped_down and e < 0.0)
            and -g.e_band_m <= e <= g.e_band_m
        ):
            self.integral_m_s = self.integral_m_s + e * dt_s
        if k == n - 1:
            self.x_prev_target_m = x_t
        self.position_error_m = e
        self.valve = u
        return u
