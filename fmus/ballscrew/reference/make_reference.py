"""Regenerate the ballscrew reference results from the linear model (no FMU involved).

The reference is the exact zero-order-hold discretisation (python-control
``sample_system(..., 'zoh')``) of the two-inertia model of docs/physics.md §1 with the default
parameters, driven by a fixed torque multisine held over each 125 µs tick. The FMU
integrates the same model with RK4 sub-steps, so it must match to about 1e-6 relative
(tests/test_fmu_ballscrew.py uses 1e-5).

Run from the repository root::

    .venv/bin/python fmus/ballscrew/reference/make_reference.py
"""

from __future__ import annotations

from pathlib import Path

import control as ct
import numpy as np

HERE = Path(__file__).resolve().parent
#: Default parameters (docs/physics.md §1): J_m, J_L in kg m², k in N m/rad, c in N m s/rad.
J_M, J_L, K_T, C, H_P = 5.0853e-4, 2.6274e-4, 418.15, 0.0121, 0.020
TICK_S = 125e-6
N_TICKS = 800
#: Multisine: frequencies (Hz) around and between the zero (200.8 Hz) and pole (247.3 Hz).
FREQS_HZ = (40.0, 90.0, 170.0, 200.0, 247.0, 260.0, 400.0, 600.0)
AMPLITUDE_NM = 0.02
SEED = 0


def linear_model() -> ct.StateSpace:
    """States [θm, ωm, θL, ωL]; input T_m; outputs ωm, x_table, v_table, a_table."""
    r_g = H_P / (2.0 * np.pi)
    a = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-K_T / J_M, -C / J_M, K_T / J_M, C / J_M],
            [0.0, 0.0, 0.0, 1.0],
            [K_T / J_L, C / J_L, -K_T / J_L, -C / J_L],
        ]
    )
    b = np.array([[0.0], [1.0 / J_M], [0.0], [0.0]])
    c = np.vstack([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, r_g, 0.0], [0.0, 0.0, 0.0, r_g], r_g * a[3]])
    d = np.zeros((4, 1))
    return ct.ss(a, b, c, d)


def multisine() -> np.ndarray:
    """Torque per tick, N m."""
    t = np.arange(N_TICKS) * TICK_S
    phases = np.random.default_rng(SEED).uniform(0.0, 2.0 * np.pi, len(FREQS_HZ))
    f = np.asarray(FREQS_HZ)[:, None]
    return AMPLITUDE_NM * np.sin(2.0 * np.pi * f * t[None, :] + phases[:, None]).sum(axis=0)


def main() -> None:
    sysd = ct.sample_system(linear_model(), TICK_S, "zoh")
    u = multisine()
    x = np.zeros(4)
    rows = []
    for k in range(N_TICKS):
        x = sysd.A @ x + sysd.B[:, 0] * u[k]
        # FMU outputs after tick k: new state, torque of tick k
        y = sysd.C @ x + sysd.D[:, 0] * u[k]
        rows.append([(k + 1) * TICK_S, u[k], *y])
    header = "t_s,T_m_Nm,omega_m_rad_s,x_table_m,v_table_m_s,a_table_m_s2"
    np.savetxt(HERE / "open_loop_multisine.csv", np.array(rows), delimiter=",", header=header,
               comments="", fmt="%.17g")  # fmt: skip


if __name__ == "__main__":
    main()
