"""Virtual commissioning of the ballscrew feed drive (textbook §6.6), beside its model.

The experiments are those of every torque-in servo axis (:mod:`cosim.commissioning.torque_axes`:
bring-up, mechanics FRF in CST, closed velocity-loop FRF in CSV without and with the
acceleration feedback s/ω0, a point-to-point move under the CNC position loop), run over the
bus only. What is the ballscrew's own is its analytic model: the python-control model of the
same parameters (:mod:`cosim.analysis.ballscrew_model`), continuous and discretised at the
drive tick as the firmware runs it, stands beside each measured figure with the deviation.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cosim.analysis.ballscrew_model import (
    BallscrewParameters,
    analytic_summary,
    ballscrew_parameters_from_plant,
)
from cosim.analysis.deviation import deviation_fields
from cosim.commissioning.result import CommissioningResult
from cosim.commissioning.session import CommissioningSession
from cosim.commissioning.torque_axes import AxisRun, run_torque_axes
from cosim.commissioning.verdict import Verdict, at_most
from cosim.scenario import Scenario

#: The entity of the axis, ``/{machine}/{axis}`` of the shipped machine file.
ENTITY = "/ballscrew/x"
#: The modal figures checked against the model discretised at the drive tick (as the
#: firmware runs), and the largest |deviation| accepted for each quantity, %.
MODEL_FIGURES = (
    ("open-loop motor mode", ("open_loop", "motor_mode")),
    ("table anti-resonance", ("open_loop", "table_antiresonance")),
    ("velocity loop", ("velocity_loop",)),
    ("velocity loop with active damping", ("velocity_loop_active_damping",)),
)
MODEL_TOLERANCE_PERCENT = {"wn_rad_s": 1.0, "zeta": 5.0, "peak_attenuation_dB": 5.0}
_QUANTITY = {"wn_rad_s": "ω_n", "zeta": "ζ", "peak_attenuation_dB": "peak attenuation"}


def _with_deviation(analytic: dict[str, Any], measured: dict[str, Any]) -> dict[str, Any]:
    out = dict(analytic)
    for key in ("wn_rad_s", "zeta", "peak_attenuation_dB"):
        if key in analytic and key in measured:
            out.update(deviation_fields(key, measured[key], analytic[key]))
    out.pop("poles_rad_s", None)
    return out


def _analytic_block(model: dict[str, Any], measured: dict[str, Any]) -> dict[str, Any]:
    ol = model["open_loop"]
    return {
        "open_loop": {
            "motor_mode": _with_deviation(ol["motor_mode"], measured["open_loop"]["motor_mode"]),
            "table_antiresonance": _with_deviation(
                ol["table_antiresonance"], measured["open_loop"]["table_antiresonance"]
            ),
        },
        "velocity_loop": _with_deviation(model["velocity_loop"], measured["velocity_loop"]),
        "velocity_loop_active_damping": _with_deviation(
            model["velocity_loop_active_damping"], measured["velocity_loop_active_damping"]
        ),
    }


def _parameters(
    scenario: Scenario, session: CommissioningSession
) -> tuple[BallscrewParameters, list[str]]:
    """The model of the plant FMU as it runs (every parameter value read back from it), and
    the plant parameters the model does not represent at their current values."""
    slave = session.machine.plant.slave
    values = {name: slave.get(name) for name in slave.variable_names
              if slave.variable(name).causality == "parameter"}  # fmt: skip
    g = scenario.drive.gains
    return ballscrew_parameters_from_plant(
        values, Ka=g.Ka, Kt=g.Kt, Kp=g.Kp, Ki=g.Ki,
        omega0=scenario.experiments.active_damping.omega0_rad_s,
    )


def _model(sc: Scenario, session: CommissioningSession, runs: list[AxisRun],
           measured: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The ``analytic`` section: the model of the first axis beside its measured figures."""
    params, unmodelled = _parameters(sc, session)
    model = analytic_summary(params, session.master.clock.tick_ns * 1e-9)
    m = measured[runs[0].name]
    return {
        "model": "python-control state space of the plant FMU's parameters",
        "unmodelled_parameters": unmodelled,
        "continuous": _analytic_block(model["continuous"], m),
        "discrete": _analytic_block(model["discrete"], m),
        "tick_s": model["tick_s"],
    }


def model_verdicts(summary: dict[str, Any]) -> list[Verdict]:
    """The deviation of each measured modal figure from the 8 kHz model
    (``analytic.discrete``): |deviation| in % against :data:`MODEL_TOLERANCE_PERCENT`."""
    out: list[Verdict] = []
    disc = summary["analytic"]["discrete"]
    for label, path in MODEL_FIGURES:
        block = disc
        for key in path:
            block = block[key]
        for q, tol in MODEL_TOLERANCE_PERCENT.items():
            dev = block.get(f"deviation_{q}_percent")
            if dev is not None:
                out.append(at_most(f"{label}: {_QUANTITY[q]} deviation from the 8 kHz model "
                                   "(absolute)", abs(dev), tol, "%"))
    return out


def run_ballscrew(
    scenario: Scenario, out_dir: Path, *, progress: bool = True
) -> CommissioningResult:
    """Run the ballscrew commissioning and write its results into ``out_dir``.

    Returns
    -------
    CommissioningResult

    Raises
    ------
    cosim.errors.CommissioningError
        If a step fails (bring-up, a drive fault, a refused target); the files written so
        far (recording, bus trace) are kept.
    """
    from cosim.commissioning.ballscrew_report import write_ballscrew_report

    return run_torque_axes(scenario, out_dir, progress=progress, model=_model,
                           report=write_ballscrew_report, criteria=model_verdicts)
