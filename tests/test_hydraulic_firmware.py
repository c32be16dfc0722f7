"""Hydraulic axis firmware inside the press-brake FMU (the drive part, at FMU level).

Both controllers (``hy1_``/``hy2_``, fmus/pressbrake/hydraulic_axis.c) run in the FMU at the
125 µs drive tick; the test writes their position targets once per 1 ms bus cycle (no CAN).
The Python twin (drivers/hydraulic_firmware.py) steps the same FMU one tick at a time with
the firmware disabled, driving ``u1``/``u2`` itself.

Figures (defaults, docs/physics.md §3):

* fast path and Python twin agree to 1e-9 over a whole bending cycle (measured: identical);
* bending cycle, Y1 4 mm / Y2 10 mm into the sheet (6 mm offset, 0.132° tilt): final depth
  within 0.01 mm on both sides after the dwell, tilt within 2 × 0.01 mm / span of the
  program, no overshoot into the sheet beyond 0.05 mm, supply within 210 bar ± 10 %, cap
  pressure below the 200 bar limit;
* pressure limit 95 bar (the bend needs ≈ 99 / 105 bar): pA never exceeds it by more than
  1 bar and the ram stops short of the depth; force limit 150 kN in press mode likewise;
* a plain P loop (Kv 8 1/s, docs/physics.md's bound 2ζ_h·ω_h ≈ 9 1/s, no integral, no pressure
  feedback) misses the depth by more than 0.01 mm — the reason for the integral action.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from cosim.analysis import hydraulics as hyd
from cosim.errors import FmuCallError
from cosim.fmu import FmuSlave
from drivers.errors import FirmwareError
from drivers.hydraulic_firmware import (
    MODE_OFF,
    MODE_POSITION,
    MODE_PRESS,
    HydraulicAxisFirmware,
    HydraulicCommand,
    HydraulicGains,
)
from fmus.build import ensure_fmu

TICK_NS = 125_000
TICK_S = 125e-6
CYCLE_NS = 1_000_000
TICKS = 8
BAR = 1e5
P = hyd.PressBrakeParameters.defaults()
A_A, A_B = hyd.areas(P)
SHEET_TOP_M = 0.200  # fmus/pressbrake/variables.toml sheet_top
SPAN_M = 2.6
DEPTH1_M = 0.204  # 4 mm into the sheet at Y1
DEPTH2_M = 0.210  # 10 mm at Y2: 6 mm offset
DWELL_CYCLES = 300
OUTPUTS = (
    "y1",
    "y2",
    "pA1",
    "pA2",
    "p_supply",
    "hy1_force",
    "hy2_force",
    "tilt",
    "hy1_valve",
    "hy2_valve",
    "y1_enc",
    "y2_enc",
    "pB1",
    "pB2",
)


@pytest.fixture(scope="module")
def fmu_path() -> Path:
    return ensure_fmu("pressbrake")


def _move(x0_m: float, x1_m: float, v_max_m_s: float, acc_m_s2: float) -> np.ndarray:
    """Trapezoidal move from x0 to x1, sampled at the end of each 1 ms cycle."""
    dist = abs(x1_m - x0_m)
    sign = 1.0 if x1_m >= x0_m else -1.0
    t_acc = v_max_m_s / acc_m_s2
    if dist < v_max_m_s * t_acc:  # triangular
        t_acc = math.sqrt(dist / acc_m_s2)
        v_max_m_s = acc_m_s2 * t_acc
    t_const = (dist - v_max_m_s * t_acc) / v_max_m_s
    total = 2.0 * t_acc + t_const
    t = np.minimum(np.arange(1, math.ceil(total / 1e-3) + 1) * 1e-3, total)
    s = np.where(
        t < t_acc,
        0.5 * acc_m_s2 * t**2,
        np.where(
            t < t_acc + t_const,
            0.5 * acc_m_s2 * t_acc**2 + v_max_m_s * (t - t_acc),
            dist - 0.5 * acc_m_s2 * (total - t) ** 2,
        ),
    )
    return x0_m + sign * s


@dataclass
class BendProgram:
    """CNC bending cycle targets per 1 ms cycle (the CNC part of the press brake, test-side)."""

    y1: np.ndarray
    y2: np.ndarray
    dwell_end: int  # index of the last dwell cycle


def bend_program(depth1_m: float = DEPTH1_M, depth2_m: float = DEPTH2_M) -> BendProgram:
    """Rapid approach 60 mm/s to the speed-change point 5 mm above the sheet, pressing at
    10 mm/s (the Y1/Y2 offset ramped in while pressing), 0.3 s dwell, 0.3 mm decompression
    over 0.1 s, return at 50 mm/s to the top."""
    scp = SHEET_TOP_M - 5e-3
    rapid = _move(0.0, scp, 0.060, 0.5)
    mid = 0.5 * (depth1_m + depth2_m)
    press = _move(scp, mid, 0.010, 0.1)
    heave = np.concatenate([rapid, press])
    progress = np.concatenate([np.zeros(rapid.size), (press - scp) / (mid - scp)])
    half = 0.5 * (depth2_m - depth1_m)
    y1 = heave - half * progress
    y2 = heave + half * progress
    y1 = np.concatenate([y1, np.full(DWELL_CYCLES, depth1_m)])
    y2 = np.concatenate([y2, np.full(DWELL_CYCLES, depth2_m)])
    dwell_end = y1.size - 1
    lift = np.linspace(0.0, 0.3e-3, 101)[1:]
    y1 = np.concatenate([y1, depth1_m - lift])
    y2 = np.concatenate([y2, depth2_m - lift])
    up1 = _move(float(y1[-1]), 0.0, 0.050, 0.5)
    up2 = _move(float(y2[-1]), 0.0, 0.050 * y2[-1] / y1[-1], 0.5 * y2[-1] / y1[-1])
    n = max(up1.size, up2.size)
    up1 = np.concatenate([up1, np.full(n - up1.size + 200, 0.0)])
    up2 = np.concatenate([up2, np.full(n - up2.size + 200, 0.0)])
    return BendProgram(np.concatenate([y1, up1]), np.concatenate([y2, up2]), dwell_end)


PROGRAM = bend_program()


def run_fast(
    path: Path,
    program: BendProgram,
    parameters: dict[str, Any] | None = None,
    mode: int = MODE_POSITION,
    force_limit_N: float = 1e9,
) -> dict[str, np.ndarray]:
    """Both controllers in the FMU; targets written once per 1 ms cycle."""
    with FmuSlave(path) as fmu:
        fmu.initialize({"hy1_enable": True, "hy2_enable": True, **(parameters or {})})
        targets = fmu.real_port(
            ["hy1_position_target", "hy2_position_target", "hy1_force_limit", "hy2_force_limit"]
        )
        modes = fmu.integer_port(["hy1_mode", "hy2_mode"])
        out = fmu.real_port(list(OUTPUTS))
        flags = fmu.boolean_port(["hy1_limit_active", "hy2_limit_active"])
        modes.values[:] = (mode, mode)
        fmu.set_port(modes)
        rows, limited = [], []
        for c in range(program.y1.size):
            targets.values[:] = (program.y1[c], program.y2[c], force_limit_N, force_limit_N)
            fmu.set_port(targets)
            fmu.do_step(CYCLE_NS)
            rows.append(fmu.get_port(out).copy())
            limited.append(fmu.get_port(flags).copy())
    rec = np.array(rows)
    result = {name: rec[:, i] for i, name in enumerate(OUTPUTS)}
    lim = np.array(limited, dtype=bool)
    result["limit1"], result["limit2"] = lim[:, 0], lim[:, 1]
    return result


def run_python(path: Path, program: BendProgram, gains: HydraulicGains) -> dict[str, np.ndarray]:
    """The Python twin: firmware disabled in the FMU, one doStep per tick."""
    fw = (HydraulicAxisFirmware(gains), HydraulicAxisFirmware(gains))
    with FmuSlave(path) as fmu:
        fmu.initialize()
        valves = fmu.real_port(["u1", "u2"])
        out = fmu.real_port(list(OUTPUTS))
        o = fmu.get_port(out).copy()
        i_enc1, i_enc2 = OUTPUTS.index("y1_enc"), OUTPUTS.index("y2_enc")
        i_a1, i_a2 = OUTPUTS.index("pA1"), OUTPUTS.index("pA2")
        i_b1, i_b2 = OUTPUTS.index("pB1"), OUTPUTS.index("pB2")
        rows = []
        for c in range(program.y1.size):
            cmd1 = HydraulicCommand(MODE_POSITION, float(program.y1[c]))
            cmd2 = HydraulicCommand(MODE_POSITION, float(program.y2[c]))
            for k in range(TICKS):
                u1 = fw[0].tick(cmd1, o[i_enc1], o[i_a1], o[i_b1], TICK_S, k, TICKS)
                u2 = fw[1].tick(cmd2, o[i_enc2], o[i_a2], o[i_b2], TICK_S, k, TICKS)
                valves.values[:] = (u1, u2)
                fmu.set_port(valves)
                fmu.do_step(TICK_NS)
                o = fmu.get_port(out).copy()
            row = o.copy()
            row[OUTPUTS.index("hy1_valve")] = u1
            row[OUTPUTS.index("hy2_valve")] = u2
            rows.append(row)
    rec = np.array(rows)
    return {name: rec[:, i] for i, name in enumerate(OUTPUTS)}


@pytest.fixture(scope="module")
def bend(fmu_path: Path) -> dict[str, np.ndarray]:
    return run_fast(fmu_path, PROGRAM, {"hy1_p_limit": 200e5, "hy2_p_limit": 200e5})


# ====================================================================== build, twin


def test_fmu_still_validates_with_no_problems(fmu_path: Path) -> None:
    assert validate_fmu(str(fmu_path)) == []


def test_fast_path_matches_python_twin_over_a_stroke(
    fmu_path: Path, bend: dict[str, np.ndarray]
) -> None:
    twin = run_python(fmu_path, PROGRAM, HydraulicGains(A_A_m2=A_A, A_B_m2=A_B))
    for name in ("y1", "y2", "pA1", "pA2", "hy1_valve", "hy2_valve"):
        scale = BAR if name.startswith("p") else 1.0
        np.testing.assert_allclose(
            bend[name] / scale, twin[name] / scale, rtol=0, atol=1e-9, err_msg=name
        )
    # the comparison covers a real stroke: the valve was well open both ways
    assert bend["hy1_valve"].max() > 0.5 and bend["hy1_valve"].min() < -0.5


def test_twin_defaults_are_the_fmu_defaults(fmu_path: Path) -> None:
    g = HydraulicGains()
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        for fmi, field in (
            ("Kv", "Kv"),
            ("Ki", "Ki"),
            ("K_valve", "K_valve"),
            ("p_supply_nom", "p_supply_Pa"),
            ("dp_min", "dp_min_Pa"),
            ("K_dpf", "K_dpf_per_N"),
            ("tau_dpf", "tau_dpf_s"),
            ("e_band", "e_band_m"),
            ("K_pl", "K_pl_per_Pa"),
            ("p_limit", "p_limit_Pa"),
        ):
            for side in ("hy1_", "hy2_"):
                assert fmu.get(side + fmi) == getattr(g, field), side + fmi
    assert (g.A_A_m2, g.A_B_m2) == (A_A, A_B)


def test_traces_hold_each_ticks_valve_command(fmu_path: Path) -> None:
    n_cycles = 300  # into the rapid approach, valve opening
    gains = HydraulicGains(A_A_m2=A_A, A_B_m2=A_B)
    twin = HydraulicAxisFirmware(gains)
    with FmuSlave(fmu_path) as fast, FmuSlave(fmu_path) as slow:
        fast.initialize({"hy1_enable": True})
        slow.initialize()
        fast.set("hy1_mode", MODE_POSITION)
        trace = fast.real_port([f"hy1_tr_valve_{i}" for i in range(1, 17)])
        for c in range(n_cycles):
            fast.set("hy1_position_target", float(PROGRAM.y1[c]))
            fast.do_step(CYCLE_NS)
            cmd = HydraulicCommand(MODE_POSITION, float(PROGRAM.y1[c]))
            ticks = []
            for k in range(TICKS):
                u = twin.tick(
                    cmd, slow.get("y1_enc"), slow.get("pA1"), slow.get("pB1"), TICK_S, k, TICKS
                )
                ticks.append(u)
                slow.set("u1", u)
                slow.do_step(TICK_NS)
        tr = fast.get_port(trace).copy()
        # per tick of the last cycle: the twin's valve commands; slots beyond the 8 ticks 0
        np.testing.assert_allclose(tr[:TICKS], ticks, rtol=0, atol=1e-9)
        assert np.all(tr[TICKS:] == 0.0)
        assert tr[TICKS - 1] == fast.get("hy1_valve") and abs(tr[0] - tr[TICKS - 1]) > 0.0
        assert fast.get("hy2_valve") == 0.0  # Y2's controller is not enabled


# ====================================================================== bending cycle


def test_bending_cycle_reaches_depth_and_tilt(bend: dict[str, np.ndarray]) -> None:
    j = PROGRAM.dwell_end
    # final depth within 0.01 mm of the program on both sides (end of the dwell)
    assert abs(bend["y1"][j] - DEPTH1_M) < 0.01e-3, bend["y1"][j]
    assert abs(bend["y2"][j] - DEPTH2_M) < 0.01e-3, bend["y2"][j]
    # programmed tilt asin(6 mm / 2.6 m) = 2.31 mrad (0.132°), to the depth tolerance
    tilt_prog = math.asin((DEPTH2_M - DEPTH1_M) / SPAN_M)
    assert abs(bend["tilt"][j] - tilt_prog) < 2 * 0.01e-3 / SPAN_M
    assert abs(bend["tilt"]).max() < math.radians(3.0)
    # the ram really bent the sheet: cylinder force ≈ F_bend(d) − m g (docs/physics.md §3), less
    # the elastic springback of a few-µm overshoot (k_sheet_unload 1e9 N/m: 1 kN per µm)
    for side, depth in (("hy1_force", DEPTH1_M), ("hy2_force", DEPTH2_M)):
        d = depth - SHEET_TOP_M
        f_bend = 250e3 * (1.0 - math.exp(-d / 0.5e-3)) * (1.0 + 0.1 * d / 6e-3)
        expected = f_bend - 1200.0 * 9.81
        assert expected - 30e3 < bend[side][j] < expected + 5e3, (side, bend[side][j], expected)


def test_bending_cycle_no_overshoot_into_the_sheet(bend: dict[str, np.ndarray]) -> None:
    assert (bend["y1"] - DEPTH1_M).max() < 0.05e-3
    assert (bend["y2"] - DEPTH2_M).max() < 0.05e-3


def test_bending_cycle_supply_band_and_pressure_limit(bend: dict[str, np.ndarray]) -> None:
    p = bend["p_supply"]
    assert p.min() > 0.9 * 210e5 and p.max() < 1.1 * 210e5
    assert max(bend["pA1"].max(), bend["pA2"].max()) < 200e5
    assert not bend["limit1"].any() and not bend["limit2"].any()


def test_bending_cycle_returns_to_the_top(bend: dict[str, np.ndarray]) -> None:
    assert abs(bend["y1"][-1]) < 0.05e-3 and abs(bend["y2"][-1]) < 0.05e-3
    away = np.nonzero(np.maximum(bend["y1"], bend["y2"]) > 0.5e-3)[0]
    cycle_s = (away[-1] - away[0] + 1) * 1e-3
    # 195 mm at 60 mm/s, 12 mm at 10 mm/s, 0.4 s dwell and decompression, 210 mm at 50 mm/s
    assert 8.0 < cycle_s < 11.0, cycle_s


def test_pressure_limit_is_respected(fmu_path: Path) -> None:
    # the bend needs about 99 bar at Y1 and 105 bar at Y2; braking the return near the top
    # makes about 90 bar on the (then meter-out) cap side, which the override cannot lower
    limit = 95e5
    r = run_fast(fmu_path, PROGRAM, {"hy1_p_limit": limit, "hy2_p_limit": limit})
    assert max(r["pA1"].max(), r["pA2"].max()) < limit + 1 * BAR
    assert r["limit1"].any() and r["limit2"].any()
    j = PROGRAM.dwell_end
    assert r["y1"][j] < DEPTH1_M - 0.1e-3 and r["y2"][j] < DEPTH2_M - 0.1e-3


def test_press_mode_force_limit_is_respected(fmu_path: Path) -> None:
    limit = 150e3
    r = run_fast(fmu_path, PROGRAM, mode=MODE_PRESS, force_limit_N=limit)
    assert max(r["hy1_force"].max(), r["hy2_force"].max()) < limit * 1.02
    assert r["limit1"].any() and r["limit2"].any()
    assert r["y2"][PROGRAM.dwell_end] < DEPTH2_M - 0.1e-3


def test_plain_p_loop_leaves_a_load_error(fmu_path: Path) -> None:
    plain = {f"hy{i}_{k}": v for i in (1, 2) for k, v in (("Kv", 8.0), ("Ki", 0.0), ("K_dpf", 0.0))}
    r = run_fast(fmu_path, PROGRAM, plain)
    j = PROGRAM.dwell_end
    assert max(abs(r["y1"][j] - DEPTH1_M), abs(r["y2"][j] - DEPTH2_M)) > 0.01e-3


def _load_step(path: Path, parameters: dict[str, Any]) -> np.ndarray:
    """Hold mid-stroke (125 mm) and step 20 kN down on both sides; y1 per tick over 0.3 s."""
    with FmuSlave(path) as fmu:
        fmu.initialize(
            {
                "hy1_enable": True,
                "hy2_enable": True,
                "y1_start": 0.125,
                "y2_start": 0.125,
                **parameters,
            }
        )
        for side in ("hy1_", "hy2_"):
            fmu.set(side + "mode", MODE_POSITION)
            fmu.set(side + "position_target", 0.125)
        for _ in range(200):
            fmu.do_step(CYCLE_NS)
        fmu.set("F_ext1", 20e3)
        fmu.set("F_ext2", 20e3)
        y = []
        for _ in range(2400):
            fmu.do_step(TICK_NS)
            y.append(fmu.get("y1"))
    return np.array(y) - 0.125


def test_integral_action_removes_the_load_error(fmu_path: Path) -> None:
    # defaults (PI + pressure feedback): back within one 5 µm encoder count
    dy = _load_step(fmu_path, {})
    assert abs(dy[-1]) < 5e-6 and dy.max() > 50e-6  # it did deflect first
    # a plain P loop at docs/physics.md's bound (Kv 8 < 2ζ_h·ω_h ≈ 9 1/s) keeps a load error
    # beyond the bending tolerance (measured ≈ 0.1 mm)
    plain = {f"hy{i}_{k}": v for i in (1, 2) for k, v in (("Kv", 8.0), ("Ki", 0.0), ("K_dpf", 0.0))}
    assert _load_step(fmu_path, plain)[-1] > 10e-6


# ====================================================================== bad input


def test_off_mode_closes_the_valve(fmu_path: Path) -> None:
    r = run_fast(fmu_path, BendProgram(PROGRAM.y1[:50], PROGRAM.y2[:50], 0), mode=MODE_OFF)
    assert np.all(r["hy1_valve"] == 0.0) and np.all(r["hy2_valve"] == 0.0)


def test_bad_gain_or_mode_is_refused_naming_it(fmu_path: Path) -> None:
    with pytest.raises(FmuCallError, match="hy2_Kv"):
        run_fast(fmu_path, BendProgram(PROGRAM.y1[:2], PROGRAM.y2[:2], 0), {"hy2_Kv": -1.0})
    with pytest.raises(FmuCallError, match="hy1_mode = 7"):
        run_fast(fmu_path, BendProgram(PROGRAM.y1[:2], PROGRAM.y2[:2], 0), mode=7)
    with pytest.raises(FirmwareError, match="Kv"):
        HydraulicAxisFirmware(HydraulicGains(Kv=-1.0))
    with pytest.raises(FirmwareError, match="mode"):
        HydraulicCommand(mode=7).check("hy1_")
