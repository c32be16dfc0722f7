"""``cosim tune rackpinion``: the proposal's margins recomputed here from the confirmation
run's raw traces with scipy and python-control alone, against the bounds; the predicted
tool-tip damping against Kp beside the paper's Table 2; the gains file; a refusal.

The tuning runs once per module through the CLI at the default bounds (45°, 6 dB, Ms 2, a
position-loop peak of 0.4 dB), with one shaker sweep instead of four in the confirmation;
each refusal runs the measurement only.
"""

from __future__ import annotations

import itertools
import json
import math
import tomllib
import warnings
from pathlib import Path
from typing import Any

import control as ct
import numpy as np
import pytest

from cosim.analysis.loop_tuning import MarginBounds
from cosim.cli import main
from cosim.machines import load_machine

QUIET = ["output.rerun=false", "output.bus_log=false"]
BOUNDS = MarginBounds()  # 45°, 6 dB, Ms 2
#: Table 2 (Ti 10 ms, Kv 1, preload 10 %): Kp N m s/rad -> (f Hz, ζ %).
TABLE2 = {0.5: (35.71, 3.2), 1.0: (35.71, 3.0), 2.5: (35.66, 2.7), 5.0: (35.95, 2.6)}
#: The shipped plant's own trend (docs/physics.md "A plant that reproduces Table 2").
PHYSICS = {0.5: (35.66, 3.20), 1.0: (35.75, 2.92), 2.5: (35.81, 2.72), 5.0: (35.82, 2.66)}


def _sets(items: list[str]) -> list[str]:
    return [x for s in items for x in ("--set", s)]


@pytest.fixture(scope="module")
def tuned(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("tune_rp") / "rackpinion"
    code = main(["tune", "rackpinion", "--no-progress", "--out", str(out),
                 *_sets([*QUIET, "experiments.shaker.repeats=1"])])
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    return code, out, summary


def _traces(out: Path) -> dict[str, np.ndarray]:
    with np.load(out / "confirmation" / "loops" / "traces.npz") as d:
        return {k: d[k] for k in d.files}


def _ratio(u: np.ndarray, y: np.ndarray, fs: float, band: tuple[float, float]
           ) -> tuple[np.ndarray, np.ndarray]:
    """y/u as the ratio of the transforms of the whole records (the chirps start and end at
    rest), on ``band``."""
    f = np.fft.rfftfreq(u.size, 1.0 / fs)
    H = np.fft.rfft(y - y.mean()) / np.fft.rfft(u - u.mean())
    keep = (f >= band[0]) & (f <= band[1])
    return f[keep], H[keep]


def _ct_margins(f: np.ndarray, L: np.ndarray) -> tuple[float, float, float]:
    """(phase margin °, gain margin dB, Ms) by python-control from an FRD (the smallest
    over all crossovers)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm, pm, sm, *_ = ct.stability_margins(ct.frd(L, 2 * np.pi * f))
    return float(pm), 20 * math.log10(gm), 1.0 / float(sm)


def test_the_proposal_is_confirmed_and_written(tuned: tuple[int, Path, dict[str, Any]]) -> None:
    code, out, s = tuned
    failed = [v["criterion"] for v in s["verdicts"] if not v["passed"] and not v["advisory"]]
    assert code == 0 and s["ok"], failed
    p = s["axes"]["x"]["proposal"]
    gains = tomllib.loads((out / "gains.toml").read_text(encoding="utf-8"))["rackpinion"]
    assert gains["Kp_Nms_rad"] == pytest.approx(p["Kp_Nms_rad"], rel=1e-5)
    assert gains["Kv_m_min_mm"] == pytest.approx(p["Kv_m_min_mm"], rel=1e-5)
    assert gains["Ti_s"] == pytest.approx(0.010)  # kept from the machine file
    # The fragment is a machine-file override the loader takes.
    sc = load_machine("rackpinion", [f"rackpinion.{k}={v}" for k, v in gains.items()])
    assert sc.rackpinion.Kp_Nms_rad == pytest.approx(gains["Kp_Nms_rad"])
    # The loops' breaking points and signs are the LFT's: assembled again, they give its
    # closed position loop.
    assert s["axes"]["x"]["loop_structure_deviation"] < 1e-9
    assert "Table 2" in (out / "report.md").read_text(encoding="utf-8")


def test_confirmed_velocity_loop_margins_meet_the_bounds(
        tuned: tuple[int, Path, dict[str, Any]]) -> None:
    """L = K/(τ1/v_set) − 1 from the set-point chirp and the master's torque, with K the
    drive's PI by python-control's Tustin (Ka = Kt = 1): the bounds, and the prediction
    from P within 1°, 0.5 dB and 2 % of Ms."""
    _, out, s = tuned
    tr = _traces(out)
    tick = float(tr["tick_s"])
    f, H = _ratio(tr["velocity_excitation_m_s"], tr["velocity_torque_Nm"], 1 / tick,
                  (3.0, 2850.0))
    Kp, Ki = float(tr["drive_Kp"]), float(tr["drive_Ki"])
    C = ct.c2d(ct.tf([Kp, Ki], [1.0, 0.0]), tick, method="tustin")
    K = np.asarray(C(np.exp(2j * np.pi * f * tick)), dtype=complex).reshape(f.shape)
    pm, gm, ms = _ct_margins(f, K / H - 1.0)
    assert pm >= BOUNDS.pm_deg and gm >= BOUNDS.gm_dB and ms <= BOUNDS.ms, (pm, gm, ms)
    pred = s["axes"]["x"]["proposal"]["predicted_on_confirmation_band"]
    assert pm == pytest.approx(pred["pm_deg"], abs=1.0)
    assert gm == pytest.approx(pred["gm_dB"], abs=0.5)
    assert ms == pytest.approx(pred["ms"], rel=0.02)


def test_confirmed_position_loop_margins_meet_the_bounds(
        tuned: tuple[int, Path, dict[str, Any]]) -> None:
    _, out, s = tuned
    tr = _traces(out)
    cycle = float(tr["cycle_s"])
    f, T = _ratio(tr["position_demand_m"], tr["position_actual_m"], 1 / cycle, (1.0, 150.0))
    pm, gm, ms = _ct_margins(f, T / (1.0 - T))
    assert pm >= BOUNDS.pm_deg and gm >= BOUNDS.gm_dB and ms <= BOUNDS.ms, (pm, gm, ms)
    pl = s["axes"]["x"]["position_loop"]
    assert pm == pytest.approx(pl["predicted_on_confirmation_band"]["pm_deg"], abs=1.0)
    assert gm == pytest.approx(pl["predicted_on_confirmation_band"]["gm_dB"], abs=0.5)
    assert float(np.max(np.abs(T))) <= 10 ** (0.4 / 20)  # the closed loop's peak bound
    assert pl["Kv_1_s"] == pytest.approx(float(tr["Kv_1_s"]))


def test_the_tool_tip_mode_is_confirmed_by_the_shaker(
        tuned: tuple[int, Path, dict[str, Any]]) -> None:
    """The shaker at the proposal against the LFT's prediction: 0.3 % and 0.1 pp."""
    tt = tuned[2]["axes"]["x"]["tool_tip"]
    pred, conf = tt["predicted"], tt["confirmed"]
    assert conf["f_Hz"] == pytest.approx(pred["f_Hz"], rel=0.003)
    assert 100 * conf["zeta"] == pytest.approx(100 * pred["zeta"], abs=0.1)


def test_predicted_tool_tip_damping_falls_with_kp_as_in_table2(
        tuned: tuple[int, Path, dict[str, Any]]) -> None:
    """From the measured P alone: at Table 2's gains ζ within 0.3 pp and f within 1 % of the
    paper, within 0.1 pp and 0.1 Hz of the shipped plant's trend (docs/physics.md), falling
    monotonically with Kp by 0.5 ± 0.15 pp from Kp 0.5 to 5 (the paper: 0.6 pp); and the
    margin-optimal proposal's ζ is below that at the smallest gain (it maximises the
    velocity loop's crossover, not the tool-tip damping)."""
    axis = tuned[2]["axes"]["x"]
    rows = {r["Kp_Nms_rad"]: r for r in axis["kp_sweep"]}
    zeta = []
    for kp, (f_paper, z_paper) in TABLE2.items():
        tool = rows[kp]["tool_tip"]
        assert 100 * tool["zeta"] == pytest.approx(z_paper, abs=0.3), kp
        assert tool["f_Hz"] == pytest.approx(f_paper, rel=0.01), kp
        f_ref, z_ref = PHYSICS[kp]
        assert 100 * tool["zeta"] == pytest.approx(z_ref, abs=0.1), kp
        assert tool["f_Hz"] == pytest.approx(f_ref, abs=0.1), kp
        zeta.append(100 * tool["zeta"])
    assert all(a > b for a, b in itertools.pairwise(zeta)), zeta
    assert zeta[0] - zeta[-1] == pytest.approx(0.5, abs=0.15)
    proposed = 100 * axis["proposal"]["tool_tip_predicted"]["zeta"]
    assert proposed < zeta[0]


@pytest.mark.parametrize(("option", "value", "message"), [
    ("--ms", "1.01", "no velocity gain Kp in"),
    ("--gm", "30", "leaves a position loop that meets them"),
])
def test_bounds_it_cannot_meet_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                           option: str, value: str, message: str) -> None:
    out = tmp_path / "strict"
    code = main(["tune", "rackpinion", option, value, "--no-progress", "--out", str(out),
                 *_sets(QUIET)])
    text = capsys.readouterr().out
    assert code == 1
    assert message in text and "relax the bounds" in text
    assert not (out / "gains.toml").exists() and not (out / "confirmation").exists()
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["ok"] is False and summary["status"] == "complete"
    assert message in summary["axes"]["x"]["error"]
