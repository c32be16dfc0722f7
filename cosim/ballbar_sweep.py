"""``cosim sweep --ballbar``: the circular test over a grid of CNC gains and feeds.

Each point is one ``cosim ballbar`` run (:func:`cosim.ballbar.run_ballbar`) with the point's
values, run in parallel on the local cores; the result is the table of the circular
deviation G, the radial deviation F, the radius change and the ellipse per point
(``table.csv``, ``table.md``), beside the first-order theory of the point's loops. The swept
names are those of the test:

* ``radius`` (mm), ``feed`` (mm/min), ``kv_x``, ``kv_y`` (1/s), ``feedforward`` (0..1);
* or any dotted machine-file key (``plant.F_c_x``), passed to the point as ``--set``.
"""

from __future__ import annotations

import csv
import math
import multiprocessing
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.errors import ScenarioError

#: The test's own parameters, with their unit on the command line.
BALLBAR_PARAMS = {"radius": "mm", "feed": "mm/min", "kv_x": "1/s", "kv_y": "1/s",
                  "feedforward": ""}
#: What a point's row holds besides the swept values.
ROW_FIGURES = ("G_m", "F_m", "radius_change_m", "ellipse_axes_difference_m",
               "ellipse_orientation_deg", "max_reversal_spike_m", "theory_ellipse_m",
               "theory_radius_loss_m", "realtime_factor")


@dataclass(frozen=True)
class BallbarDefaults:
    """The test of every point before its swept values (``--radius``, ``--feed``, ...)."""

    radius_mm: float = 25.0
    feed_mm_min: float = 2000.0
    kv: tuple[float, float] | None = None  # None: experiments.move.Kv_1_s on both axes
    feedforward: float | None = None  # None: experiments.move.feedforward
    ccw: bool = True


@dataclass
class BallbarSweepResult:
    """The rows of a ballbar sweep."""

    names: list[str]
    rows: list[dict[str, Any]] = field(default_factory=list)
    wall_time_s: float = 0.0
    workers: int = 1

    def summary(self) -> dict[str, Any]:
        """The sweep's ``summary.json`` content (the run folder adds status and times)."""
        return {"kind": "ballbar", "params": self.names, "points": len(self.rows),
                "workers": self.workers, "wall_time_s": self.wall_time_s, "rows": self.rows}


def run_ballbar_point(scenario: str, overrides: list[str], point: dict[str, float],
                      defaults: BallbarDefaults, out_dir: str) -> dict[str, Any]:
    """One point in a worker: load the machine with the point's ``--set`` items, run the
    circular test with its test values, return its row (module-level for the pool)."""
    from cosim.ballbar import BallbarSpec, run_ballbar
    from cosim.machines import load_machine

    sets = [*overrides, *(f"{k}={v!r}" for k, v in point.items() if k not in BALLBAR_PARAMS),
            "output.rerun=false", "output.bus_log=false", "output.report=false",
            "output.dcf=false"]
    sc = load_machine(scenario, sets)
    mv = sc.experiments.move
    kv = defaults.kv or (mv.Kv_1_s, mv.Kv_1_s)
    spec = BallbarSpec(
        radius_m=point.get("radius", defaults.radius_mm) * 1e-3,
        feed_m_s=point.get("feed", defaults.feed_mm_min) / 60e3,
        ccw=(defaults.ccw,),
        Kv_1_s=(point.get("kv_x", kv[0]), point.get("kv_y", kv[1])),
        feedforward=point.get("feedforward", mv.feedforward if defaults.feedforward is None
                              else defaults.feedforward),
    )
    out = run_ballbar(sc, Path(out_dir), spec, progress=False)
    r = out.runs[0].result
    th = out.theory
    loss = th["radius_loss_delayed_m"] or th["radius_loss_first_order_m"]
    return {
        **point,
        "G_m": r.circular_deviation_G_m, "F_m": r.radial_deviation_F_m,
        "radius_change_m": r.radius_change_m,
        "ellipse_axes_difference_m": r.ellipse_axes_difference_m,
        "ellipse_orientation_deg": r.ellipse_orientation_deg,
        "max_reversal_spike_m": max((abs(v) for v in r.reversal_spikes_m.values()
                                     if math.isfinite(v)), default=math.nan),
        "theory_ellipse_m": th["ellipse_axes_difference_m"],
        "theory_radius_loss_m": sum(loss) / 2.0,
        "realtime_factor": out.realtime_factor,
    }


def check_ballbar_params(names: Sequence[str], scenario: Any) -> None:
    """Refuse a swept name that is neither a test parameter nor a machine-file key.

    Raises
    ------
    ScenarioError
        Naming the parameter and what is accepted.
    """
    for name in names:
        if name in BALLBAR_PARAMS:
            continue
        if "." not in name:
            raise ScenarioError(
                f"--param {name}: a ballbar sweep takes {', '.join(BALLBAR_PARAMS)} or a "
                "dotted machine-file key (plant.F_c_x)")


def run_ballbar_sweep(scenario: str, params: Sequence[Any], out_dir: Path, *,
                      overrides: Sequence[str] = (), defaults: BallbarDefaults | None = None,
                      jobs: int | None = None) -> BallbarSweepResult:
    """Run the circular test at every point and write ``table.csv`` and ``table.md``.

    Parameters
    ----------
    scenario : str
        Shipped machine name or machine-file path (two axes).
    params : sequence of cosim.sweep.SweepParameter
        Swept parameters; the points are their Cartesian product.
    out_dir : Path
        Output folder; each point's results go to ``points/<label>/``.
    overrides : sequence of str
        ``KEY=VALUE`` applied to every point (``--set``).
    defaults : BallbarDefaults, optional
        The test of every point before its swept values.
    jobs : int, optional
        Local worker processes (default: the number of cores).

    Returns
    -------
    BallbarSweepResult

    Raises
    ------
    ScenarioError
        For a bad parameter or machine file, before any point runs.
    """
    from cosim.ballbar import BallbarSpec
    from cosim.cnc.part_program_plan import xy_axes
    from cosim.machines import load_machine
    from cosim.sweep import _point_label, _points

    defaults = defaults or BallbarDefaults()
    names = [p.name for p in params]
    sc = load_machine(scenario, list(overrides))
    check_ballbar_params(names, sc)
    xy_axes(sc)
    points = _points(params)
    mv = sc.experiments.move
    kv = defaults.kv or (mv.Kv_1_s, mv.Kv_1_s)
    for point in points:  # every point's test values, checked before any runs
        BallbarSpec(point.get("radius", defaults.radius_mm) * 1e-3,
                    point.get("feed", defaults.feed_mm_min) / 60e3, (defaults.ccw,),
                    (point.get("kv_x", kv[0]), point.get("kv_y", kv[1])),
                    point.get("feedforward", mv.feedforward if defaults.feedforward is None
                              else defaults.feedforward)).check()
        load_machine(scenario, [*overrides, *(f"{k}={v!r}" for k, v in point.items()
                                              if k not in BALLBAR_PARAMS)], check_fmu=False)
    out_dir.mkdir(parents=True, exist_ok=True)
    tasks = [(scenario, list(overrides), point, defaults,
              str(out_dir / "points" / _point_label(point))) for point in points]
    workers = max(1, min(jobs or os.cpu_count() or 1, len(tasks)))
    t0 = time.perf_counter()
    if workers == 1:
        rows = [run_ballbar_point(*t) for t in tasks]
    else:
        # spawned workers, as the commissioning sweep's (no copy of this process's threads)
        with ProcessPoolExecutor(workers,
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            rows = list(pool.map(run_ballbar_point, *zip(*tasks, strict=True)))
    result = BallbarSweepResult(names, rows, time.perf_counter() - t0, workers)
    write_ballbar_table(result, out_dir)
    return result


def write_ballbar_table(result: BallbarSweepResult, out_dir: Path) -> None:
    """``table.csv`` (SI units) and ``table.md`` (µm)."""
    header = [*result.names, *ROW_FIGURES]
    with open(out_dir / "table.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=header)
        writer.writeheader()
        for row in result.rows:
            writer.writerow({k: row[k] for k in header})
    titles = [f"{n} [{BALLBAR_PARAMS[n]}]" if BALLBAR_PARAMS.get(n) else n
              for n in result.names]
    titles += ["G [µm]", "F [µm]", "ΔR [µm]", "ellipse [µm]", "ellipse [°]",
               "max spike [µm]", "theory: ellipse [µm]", "theory: radius loss [µm]"]
    lines = ["| " + " | ".join(titles) + " |", "|" + "---|" * len(titles)]
    for row in result.rows:
        cells = [f"{row[n]:g}" for n in result.names] + [
            f"{1e6 * row['G_m']:.2f}", f"{1e6 * row['F_m']:.2f}",
            f"{1e6 * row['radius_change_m']:.2f}", f"{1e6 * row['ellipse_axes_difference_m']:.2f}",
            f"{row['ellipse_orientation_deg']:.1f}", f"{1e6 * row['max_reversal_spike_m']:.2f}",
            f"{1e6 * row['theory_ellipse_m']:.2f}", f"{1e6 * row['theory_radius_loss_m']:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", (f"{len(result.rows)} circular tests on {result.workers} worker(s) in "
              f"{result.wall_time_s:.1f} s wall time. Theory: the first-order loops (the radius "
              "loss with the loop's bus delay where there is no feed-forward).")]
    (out_dir / "table.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
