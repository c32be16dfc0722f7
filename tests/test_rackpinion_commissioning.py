"""The rack-and-pinion axis through the whole stack against the paper (docs/physics.md §2).

Each point is a full commissioning run: two CiA 402 drives brought up over the virtual bus,
M_T written by SDO, the axis held by the CNC's position loop on the scale, a shaker chirp at
the tool tip (25→100 Hz, 20 s, 4 sweeps, 70→60 N) traced synchronously, H1 accelerance and a
two-mode fit. Tolerances: see docs/physics.md §2.
"""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from cosim.sweep import SweepResult, parse_param, run_sweep

pytestmark = pytest.mark.slow

TABLE2_ZETA = {0.5: 0.032, 1.0: 0.030, 2.5: 0.027, 5.0: 0.026}


@pytest.fixture(scope="module")
def kp_sweep(tmp_path_factory: pytest.TempPathFactory) -> SweepResult:
    out = tmp_path_factory.mktemp("kp-sweep")
    return run_sweep("rackpinion", [parse_param("Kp=0.5,1,2.5,5")], out, jobs=2)


def _simulated(result: SweepResult) -> list[dict]:
    return sorted((r for r in result.rows if r["source"] == "simulated"), key=lambda r: r["Kp"])


def test_table2_damping_falls_with_kp_and_matches_the_paper(kp_sweep: SweepResult) -> None:
    rows = _simulated(kp_sweep)
    zetas = [r["zeta"] for r in rows]
    assert all(a > b for a, b in itertools.pairwise(zetas)), zetas  # monotonic fall
    for row in rows:
        assert abs(row["zeta"] - TABLE2_ZETA[row["Kp"]]) <= 0.003, row  # ±0.3 pp
        assert abs(row["f_Hz"] - 35.7) <= 0.01 * 35.7, row
        assert 0.9 * 24e6 <= row["modal_stiffness_N_per_m"] <= 1.1 * 25e6, row


def test_table_csv_has_the_documented_columns(kp_sweep: SweepResult) -> None:
    assert kp_sweep.out_dir is not None
    with open(kp_sweep.out_dir / "table.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        assert reader.fieldnames == ["Kp", "f_Hz", "zeta", "modal_stiffness_N_per_m",
                                     "modal_mass_kg", "source"]
        rows = list(reader)
    assert [float(r["Kp"]) for r in rows] == [0.5, 0.5, 1.0, 1.0, 2.5, 2.5, 5.0, 5.0]
    assert [r["source"] for r in rows] == ["simulated", "lft"] * 4
    assert float(rows[0]["zeta"]) == pytest.approx(kp_sweep.rows[0]["zeta"])
    assert (kp_sweep.out_dir / "frf_overlay.png").stat().st_size > 0
    # by default a point writes its summary and two plots (170 KB), no 150 MB recording, no
    # 60 MB bus.log, no report; nor does the identification
    assert kp_sweep.summary()["record"] == "summary"
    for point in ("Kp0.5", "Kp1", "Kp2.5", "Kp5"):
        files = sorted(f.name for f in (kp_sweep.out_dir / "points" / point).iterdir())
        assert files == ["frf_tool_tip.png", "preload_torques.png", "summary.json"], files
    assert not list(kp_sweep.out_dir.rglob("*.rrd")) and not list(kp_sweep.out_dir.rglob("*.log"))


def test_record_full_keeps_each_points_whole_run(tmp_path: Path) -> None:
    short = ["experiments.shaker.repeats=1", "experiments.shaker.duration_s=4",
             "experiments.shaker.settle_s=0.2"]
    full = run_sweep("rackpinion", [parse_param("Kp=1")], tmp_path, overrides=short, jobs=1,
                     lft=False, record="full")
    assert full.summary()["record"] == "full"
    point = tmp_path / "points" / "Kp1"
    for name in ("summary.json", "report.md", "recording.rrd", "bus.log"):
        assert (point / name).stat().st_size > 0, name
    from cosim.errors import ScenarioError

    with pytest.raises(ScenarioError, match="record = 'all'"):
        run_sweep("rackpinion", [parse_param("Kp=1")], tmp_path / "x", record="all")


def test_preload_gives_static_torques_of_opposite_sign(kp_sweep: SweepResult) -> None:
    assert kp_sweep.out_dir is not None
    summary = json.loads((kp_sweep.out_dir / "points" / "Kp2.5" / "summary.json").read_text())
    pre = summary["preload"]
    assert pre["M_T_Nm"] == pytest.approx(7.0)
    assert pre["torque_master_Nm"] == pytest.approx(7.0, rel=0.02)
    assert pre["torque_slave_Nm"] == pytest.approx(-7.0, rel=0.02)
    # Two drives at 1 ms on 1 Mbit/s: the bus load is reported. The slave sends TPDO1 only
    # (its velocity and scale are not read), so the cycle fits: the PDOs and SYNC take
    # 69.0 % (69.26 % with the heartbeats, as `cosim busload` counts), below the 80 % limit.
    assert summary["bus"]["axes"] == 2
    assert summary["bus"]["load_percent_cyclic_budget"] == pytest.approx(69.0, abs=0.01)


def test_ti_and_kv_change_the_mode_much_less_than_kp(kp_sweep: SweepResult,
                                                      tmp_path: Path) -> None:
    fast = ["experiments.shaker.repeats=2"]
    ti = run_sweep("rackpinion", [parse_param("Ti=0.005,0.05")], tmp_path / "ti",
                   overrides=["rackpinion.Kp_Nms_rad=2.5", *fast], jobs=2, lft=False)
    kv = run_sweep("rackpinion", [parse_param("Kv=0.5,2")], tmp_path / "kv",
                   overrides=["rackpinion.Kp_Nms_rad=2.5", *fast], jobs=2, lft=False)
    rows = _simulated(kp_sweep)
    dz_kp = abs(rows[0]["zeta"] - rows[-1]["zeta"])
    for other in (ti, kv):
        dz = abs(other.rows[0]["zeta"] - other.rows[1]["zeta"])
        df = abs(other.rows[0]["f_Hz"] - other.rows[1]["f_Hz"])
        assert dz < 0.35 * dz_kp, (other.rows, dz, dz_kp)
        assert df < 0.5, other.rows


def test_sweep_on_a_dask_cluster_equals_the_local_run(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    short = ["experiments.shaker.repeats=1", "experiments.shaker.duration_s=4",
             "experiments.shaker.settle_s=0.2"]
    params = [parse_param("Kp=1,5")]
    local = run_sweep("rackpinion", params, tmp_path / "local", overrides=short, jobs=1,
                      lft=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        remote = run_sweep("rackpinion", params, tmp_path / "dask", overrides=short,
                           dask_address=cluster.scheduler_address, lft=False)
    assert remote.workers == 2
    # Lockstep runs are a pure function of the scenario: bit-identical on any worker.
    assert [r["zeta"] for r in remote.rows] == [r["zeta"] for r in local.rows]
    assert [r["f_Hz"] for r in remote.rows] == [r["f_Hz"] for r in local.rows]


def test_bad_sweep_parameter_is_named(tmp_path: Path) -> None:
    from cosim.errors import ScenarioError

    with pytest.raises(ScenarioError, match="Kp"):
        parse_param("Kp=0.5,fast")
    with pytest.raises(ScenarioError, match="rackpinion.Kpp"):
        run_sweep("rackpinion", [parse_param("rackpinion.Kpp=1")], tmp_path)


def _compliance(result: SweepResult, kp: float, source: str) -> tuple[np.ndarray, np.ndarray]:
    (d,) = [d for d in result.frfs if d["point"]["Kp"] == kp and d["source"] == source]
    return d["f_Hz"], d["compliance"]


@pytest.mark.parametrize("kp", [0.5, 5.0])
def test_lft_prediction_matches_the_direct_simulation(kp_sweep: SweepResult, kp: float) -> None:
    """The paper's method: P identified at low gains (Kp 0.05, Ti 50 ms, Kv 1, 10 %), the
    closed loop at Kp predicted by the lower LFT, against the run at that Kp."""
    f_sim, x_sim = _compliance(kp_sweep, kp, "simulated")
    f_lft, x_lft = _compliance(kp_sweep, kp, "lft")
    band = (f_lft >= 25.0) & (f_lft <= 100.0)
    sim_on_grid = np.interp(f_lft, f_sim, x_sim.real) + 1j * np.interp(f_lft, f_sim, x_sim.imag)
    peak = np.max(np.abs(sim_on_grid[band]))
    assert np.max(np.abs(x_lft[band] - sim_on_grid[band])) <= 0.03 * peak
    lft = next(r for r in kp_sweep.rows if r["Kp"] == kp and r["source"] == "lft")
    sim = next(r for r in kp_sweep.rows if r["Kp"] == kp and r["source"] == "simulated")
    assert abs(lft["zeta"] - sim["zeta"]) < 0.002
    assert abs(lft["f_Hz"] - sim["f_Hz"]) < 0.05


def test_identified_plant_round_trips_through_uff58(kp_sweep: SweepResult, tmp_path: Path) -> None:
    """P is written as UFF58; a sweep given that file (as a user gives FRFs measured on a real
    machine) predicts the same closed loop without identifying anything."""
    from cosim.analysis.uff import read_uff58

    assert kp_sweep.out_dir is not None
    uff = kp_sweep.out_dir / "P_identified.uff"
    P = read_uff58(uff)
    assert P.input_names == ("F_tool", "T_m1", "T_m2")
    assert "x_tool" in P.output_names
    again = run_sweep("rackpinion", [parse_param("Kp=5")], tmp_path / "from-uff",
                      overrides=["experiments.shaker.repeats=1", "experiments.shaker.duration_s=4",
                                 "experiments.shaker.settle_s=0.2"], jobs=1, plant_uff=uff)
    lft_again = next(r for r in again.rows if r["source"] == "lft")
    lft_first = next(r for r in kp_sweep.rows if r["Kp"] == 5.0 and r["source"] == "lft")
    assert lft_again["zeta"] == pytest.approx(lft_first["zeta"], rel=1e-4)
    assert lft_again["f_Hz"] == pytest.approx(lft_first["f_Hz"], rel=1e-6)


def test_sweep_with_chatter_lobes(tmp_path: Path) -> None:
    """The servo gains change the limiting depth of cut (the paper's future work)."""
    from cosim.sweep import ChatterSpec

    short = ["experiments.shaker.repeats=1", "experiments.shaker.duration_s=10",
             "experiments.shaker.settle_s=0.5"]
    res = run_sweep("rackpinion", [parse_param("Kp=0.5,5")], tmp_path, overrides=short,
                    jobs=2, lft=False, chatter=ChatterSpec.parse("Ks=2e9,teeth=4"))
    a = {r["Kp"]: r["a_lim_min_m"] for r in res.rows}
    assert 1e-4 < a[5.0] < a[0.5] < 5e-3  # more damping at low Kp: a deeper stable cut
    with open(tmp_path / "table.csv", newline="") as fh:
        assert csv.DictReader(fh).fieldnames[-1] == "a_lim_min_m"
    assert (tmp_path / "chatter_lobes.png").stat().st_size > 0
