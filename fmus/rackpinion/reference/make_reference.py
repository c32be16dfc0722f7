"""Regenerate the rack-and-pinion reference results from the linear model (no FMU involved).

The reference is the exact zero-order-hold discretisation (python-control
``sample_system(..., 'zoh')``) of the linear plant of docs/physics.md §2 with the default
parameters (``cosim.analysis.rackpinion_model.plant_ss``: two motors, mesh springs, carriage,
ram and 32 Hz mode), driven by fixed multisines of both motor torques and the tool-tip force
held over each 125 µs tick. The FMU integrates the same model with RK4, so it matches to
about 1e-7 of each signal's peak (tests/test_fmu_rackpinion.py allows 1e-6).

The expected modal values (``modes.toml``) are docs/physics.md's and the paper's; they are
checked by tests/test_rackpinion_model.py and are not written by this script.

Run from the repository root::

    .venv/bin/python fmus/rackpinion/reference/make_reference.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import control as ct
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))  # the repository root, for cosim

from cosim.analysis.rackpinion_model import PLANT_OUTPUTS, plant_ss

TICK_S = 125e-6
N_TICKS = 800  # 0.1 s
#: Multisines per input: frequencies (Hz) around the 32/35 Hz modes and the mesh modes,
#: amplitude per line (N m, N m, N), phases from SEED.
FREQS_HZ = ((20.0, 35.0, 50.0, 120.0), (25.0, 33.0, 70.0, 200.0), (30.0, 36.0, 80.0, 300.0))
AMPLITUDES = (2.0, 2.0, 100.0)
SEED = 1
#: Outputs stored (FMU names).
STORED = ("omega_m1", "omega_m2", "x_carriage", "x_tool", "a_tool", "F_mesh1", "F_mesh2")


def inputs() -> np.ndarray:
    """(N_TICKS, 3): T_m1, T_m2 (N m) and F_tool (N) per tick."""
    t = np.arange(N_TICKS) * TICK_S
    rng = np.random.default_rng(SEED)
    cols = []
    for freqs, amp in zip(FREQS_HZ, AMPLITUDES, strict=True):
        ph = rng.uniform(0.0, 2.0 * np.pi, len(freqs))
        cols.append(amp * np.sin(2 * np.pi * np.array(freqs)[:, None] * t + ph[:, None]).sum(0))
    return np.column_stack(cols)


def simulate(u: np.ndarray) -> np.ndarray:
    """Outputs at the end of each tick, columns :data:`STORED`."""
    sysd = ct.sample_system(plant_ss(), TICK_S, method="zoh")
    idx = [PLANT_OUTPUTS.index(n) for n in STORED]
    x = np.zeros(sysd.nstates)
    out = np.empty((u.shape[0], len(STORED)))
    for k in range(u.shape[0]):
        x = sysd.A @ x + sysd.B @ u[k]
        out[k] = (sysd.C @ x + sysd.D @ u[k])[idx]
    return out


def main() -> None:
    u = inputs()
    y = simulate(u)
    t = (np.arange(N_TICKS) + 1) * TICK_S  # outputs at the end of tick k
    header = "t_s,T_m1_Nm,T_m2_Nm,F_tool_N," + ",".join(STORED)
    np.savetxt(HERE / "open_loop_multisine.csv", np.column_stack([t, u, y]), delimiter=",",
               header=header, comments="", fmt="%.15g")  # fmt: skip


if __name__ == "__main__":
    main()
