"""Sweeps of controller parameters: the paper's Table 1 and Table 2 (``cosim sweep``).

Every point of the sweep is a full commissioning run of the scenario with the point's
overrides (bring-up over the bus, shaker at the tool tip, H1 FRF, modal fit), run in parallel
on the local cores (a process pool) or on a Dask distributed cluster. The result is one row
per point and source in ``table.csv`` and ``table.md``, and the FRFs overlaid in
``frf_overlay.png``. Beside each simulated row stands the paper's prediction (``source`` =
``lft``): the closed loop at the point's gains from the open-loop P identified once at low
gains (:mod:`cosim.commissioning.identification`), or read from a UFF58 file.

Parameter names on the command line are the paper's (``Kp``, ``Ti`` in s, ``Kv`` in
(m/min)/mm, ``preload`` in %) or any dotted scenario key.
"""

from __future__ import annotations

import csv
import ctypes
import itertools
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cosim.cli_warnings import one_line
from cosim.errors import ScenarioError
from cosim.run_folder import step_done

#: Short names of the paper's parameters -> scenario keys.
PARAM_ALIASES = {
    "Kp": "rackpinion.Kp_Nms_rad",
    "Ti": "rackpinion.Ti_s",
    "Kv": "rackpinion.Kv_m_min_mm",
    "preload": "rackpinion.preload_percent",
}
#: What a sweep point writes (``cosim sweep --record``): its summary, or its whole run.
RECORD_CHOICES = ("summary", "full")
TABLE_COLUMNS = ("f_Hz", "zeta", "modal_stiffness_N_per_m", "modal_mass_kg", "source")


@dataclass(frozen=True)
class SweepParameter:
    """One ``--param NAME=v1,v2,...``."""

    name: str
    key: str
    values: tuple[float, ...]


def parse_param(spec: str) -> SweepParameter:
    """Parse ``Kp=0.5,1,2.5,5``.

    Raises
    ------
    ScenarioError
        If the spec has no ``=``, no values, or a value that is not a finite number.
    """
    if "=" not in spec:
        raise ScenarioError(f"--param {spec!r}: expected NAME=v1,v2,...")
    name, text = (part.strip() for part in spec.split("=", 1))
    if not name:
        raise ScenarioError(f"--param {spec!r}: empty name")
    values = []
    for item in text.split(","):
        try:
            v = float(item)
        except ValueError:
            raise ScenarioError(f"--param {name}: {item!r} is not a number") from None
        if not math.isfinite(v):
            raise ScenarioError(f"--param {name}: {item!r} is not finite")
        values.append(v)
    if not values:
        raise ScenarioError(f"--param {name}: no values")
    return SweepParameter(name, PARAM_ALIASES.get(name, name), tuple(values))


@dataclass(frozen=True)
class ChatterSpec:
    """Cutter and material for the stability lobes of ``cosim sweep --chatter``.

    Attributes
    ----------
    K_s_N_per_m2 : float
        Tangential cutting coefficient of the material, N/m² (about 2e9 for steel).
    n_teeth : int
        Teeth of the cutter.
    directional_factor : float
        μ of a_lim = −1/(2·K_s·Re(μ·G)) (1: cutting along the measured direction).
    """

    K_s_N_per_m2: float = 2e9
    n_teeth: int = 4
    directional_factor: float = 1.0

    @classmethod
    def parse(cls, text: str) -> ChatterSpec:
        """Parse ``Ks=2e9,teeth=4[,mu=1]``.

        Raises
        ------
        ScenarioError
            For an unknown key or a bad number (named).
        """
        values: dict[str, Any] = {}
        names = {"Ks": "K_s_N_per_m2", "teeth": "n_teeth", "mu": "directional_factor"}
        for item in filter(None, (x.strip() for x in text.split(","))):
            key, _, val = item.partition("=")
            if key not in names:
                raise ScenarioError(f"--chatter {item!r}: keys are {', '.join(names)}")
            try:
                values[names[key]] = int(val) if key == "teeth" else float(val)
            except ValueError:
                raise ScenarioError(f"--chatter {key} = {val!r} is not a number") from None
        spec = cls(**values)
        if not (math.isfinite(spec.K_s_N_per_m2) and spec.K_s_N_per_m2 > 0) or spec.n_teeth < 1:
            raise ScenarioError(f"--chatter {text!r}: need Ks > 0 and teeth >= 1")
        return spec


@dataclass
class SweepResult:
    """Rows of the sweep and where they were written."""

    params: list[SweepParameter]
    rows: list[dict[str, Any]] = field(default_factory=list)
    frfs: list[dict[str, Any]] = field(default_factory=list)
    wall_time_s: float = 0.0
    workers: int = 1
    out_dir: Path | None = None
    plant: Any = None  # the open-loop P (MimoFrf) the lft rows were predicted from
    record: str = "summary"  # what each point wrote (RECORD_CHOICES)

    def summary(self) -> dict[str, Any]:
        """The sweep's ``summary.json`` content (the run folder adds status and times)."""
        return {
            "params": {p.name: {"key": p.key, "values": list(p.values)} for p in self.params},
            "points": sum(1 for r in self.rows if r.get("source") == "simulated"),
            "workers": self.workers, "wall_time_s": self.wall_time_s,
            "lft": self.plant is not None, "record": self.record, "rows": self.rows,
        }


def run_point(scenario: str, overrides: list[str], out_dir: str) -> dict[str, Any]:
    """One sweep point in a worker: load the scenario, run its commissioning, return the
    fitted tool-tip mode and the FRF (module-level so process pools and Dask can send it)."""
    from cosim.machines import load_machine, run_commissioning

    sc = load_machine(scenario, overrides)
    result = run_commissioning(sc, Path(out_dir), progress=False)
    frf = result.artifacts["frf"]
    band = sc.experiments.shaker.band_Hz
    keep = (frf.f_Hz >= band[0] - 5) & (frf.f_Hz <= band[1] + 5)
    w = 2 * np.pi * frf.f_Hz[keep]
    compliance = -np.asarray(frf.H)[keep].reshape(-1) / w**2
    coherence = None if frf.coherence is None else np.asarray(frf.coherence)[keep].reshape(-1)
    return {
        "tool_tip_mode": result.summary["tool_tip_mode"],
        "realtime_factor": result.summary["realtime_factor"],
        "f_Hz": frf.f_Hz[keep],
        "compliance": compliance,
        "coherence": coherence,  # that of the accelerance: a/F and X/F differ by -ω²
    }


def run_identification_task(scenario: str, overrides: list[str], out_dir: str) -> Any:
    """The low-gain identification of the open-loop P in a worker (writes its UFF58 file)."""
    from cosim.commissioning.identification import run_identification
    from cosim.scenario import load_scenario

    sc = load_scenario(scenario, overrides)
    return run_identification(sc, Path(out_dir))


def lft_prediction(P: Any, sc: Any) -> tuple[Any, dict[str, float]]:
    """Predicted tool-tip compliance of scenario ``sc`` from P, and its fitted 35 Hz mode."""
    from cosim.analysis.lft import predict_compliance
    from cosim.commissioning.identification import plant_interface
    from cosim.commissioning.rackpinion import (
        controller_settings,
        fit_tool_tip_modes,
        mode_dict,
    )

    pred = predict_compliance(P, controller_settings(sc), plant_interface(sc))
    sh = sc.experiments.shaker
    tool, _, _ = fit_tool_tip_modes(pred, (float(sh.band_Hz[0]), float(sh.band_Hz[1])),
                                    sh.n_modes, frf_kind="compliance")
    return pred, mode_dict(tool)


def _points(params: Sequence[SweepParameter]) -> list[dict[str, float]]:
    return [dict(zip((p.name for p in params), combo, strict=True))
            for combo in itertools.product(*(p.values for p in params))]


def _point_label(point: dict[str, float]) -> str:
    """The point's folder name under ``points/`` (``Kp0.5_Ti0.01``)."""
    return "_".join(f"{k}{v:g}" for k, v in point.items())


def _point_overrides(point: dict[str, float], overrides: Sequence[str]) -> list[str]:
    """The ``--set`` items of one point: the sweep's own, then the point's values."""
    return [*overrides, *(f"{PARAM_ALIASES.get(k, k)}={v!r}" for k, v in point.items())]


def _param_blamed(message: str, point: dict[str, float], overrides: Sequence[str]) -> str:
    """``message`` of a point's load error, blaming ``--param NAME=v`` rather than the
    ``--set`` item the point's value became (:func:`cosim.scenario.load_scenario` names the
    item that brings an error)."""
    for name, value in point.items():
        item = f"{PARAM_ALIASES.get(name, name)}={value!r}"
        if item not in overrides and message.startswith(f"--set {item}: "):
            return f"--param {name}={value:g}: {message[len(item) + 8:]}"
    return message


#: The experiment whose tool-tip mode the sweep tabulates (``[experiments.shaker]``).
SWEEP_EXPERIMENT = "shaker"


def check_sweep(
    scenario: str,
    params: Sequence[SweepParameter],
    overrides: Sequence[str] = (),
    *,
    lft: bool = True,
    dask_address: str | None = None,
) -> None:
    """Refuse a sweep that could not run to its end, before anything is simulated.

    Parameters
    ----------
    scenario : str
        Shipped scenario name or TOML path.
    params : sequence of SweepParameter
        The swept parameters.
    overrides : sequence of str
        ``--set`` items of every point.
    lft : bool
        The low-gain identification runs too (its simulated time is checked).
    dask_address : str, optional
        A Dask scheduler, which must answer (:func:`check_dask`).

    Raises
    ------
    ScenarioError
        For a bad machine file or plant; a machine type without the shaker experiment (the
        message lists the experiments it has and the machine types that have it); a bad key
        or value of any point, or a point that would simulate more than
        ``limits.max_simulated_time_s`` (the message names the point); a scheduler that
        does not answer or a missing ``distributed``.
    """
    from cosim.machines import check_run_time, load_machine, machine_type, machine_types

    sc = load_machine(scenario, list(overrides))
    mt = machine_type(sc.machine.type)
    if SWEEP_EXPERIMENT not in mt.experiments:
        having = [name for name, t in machine_types().items() if SWEEP_EXPERIMENT in t.experiments]
        raise ScenarioError(
            f"cosim sweep tabulates the tool-tip mode of the shaker experiment "
            f"([experiments.{SWEEP_EXPERIMENT}]), which machine type {mt.name!r} of {scenario} "
            f"does not run: its experiments are {', '.join(mt.experiments) or 'none'}; "
            f"machine types with a shaker experiment: {', '.join(having) or 'none'}")
    for point in _points(params):
        try:
            check_run_time(load_machine(scenario, _point_overrides(point, overrides),
                                        check_fmu=False))
        except ScenarioError as err:
            raise ScenarioError(f"sweep point {_point_label(point)}: "
                                f"{_param_blamed(str(err), point, overrides)}") from None
    if lft:
        from cosim.commissioning.identification import planned_simulated_time_s
        from cosim.scenario_limits import check_simulated_time

        check_simulated_time(sc, planned_simulated_time_s(sc),
                             "the sweep's identification of P (the shaker and two torque "
                             "chirps, each experiments.shaker.duration_s × repeats)")
    if dask_address:
        check_dask(dask_address)


#: How long the Dask scheduler has to answer, s.
DASK_CONNECT_TIMEOUT_S = 3.0


def check_dask(address: str, timeout_s: float = DASK_CONNECT_TIMEOUT_S) -> None:
    """Refuse ``--dask address`` unless ``distributed`` is installed and the scheduler's
    port answers within ``timeout_s`` (a TCP connection; for a tcp, tls, ws or wss address).

    Raises
    ------
    ScenarioError
        Naming ``--dask`` and the address.
    """
    import socket

    try:
        from distributed.comm.addressing import parse_address, parse_host_port
    except ImportError:
        raise ScenarioError(
            f"--dask {address}: Dask's distributed package is not installed (pip install "
            "distributed); without --dask the points run on the local cores") from None
    try:
        scheme, location = parse_address(address)
        host, port = parse_host_port(location, 8786)
    except ValueError as err:
        raise ScenarioError(f"--dask {address}: not a scheduler address ({err}); give e.g. "
                            "tcp://127.0.0.1:8786") from None
    if scheme not in ("tcp", "tls", "ws", "wss"):
        return  # inproc, ucx...: the client's own time-out applies
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as err:
        why = "no answer" if isinstance(err, TimeoutError) else (err.strerror or str(err))
        raise ScenarioError(
            f"--dask {address}: no Dask scheduler answers at {host}:{port} within "
            f"{timeout_s:g} s ({why}); start one (dask scheduler --host 127.0.0.1) or run "
            "without --dask") from None


def _dask_client(address: str) -> Any:
    """A Dask client of the scheduler at ``address``, connected within a short time-out.

    Raises
    ------
    ScenarioError
        If it does not connect (naming ``--dask`` and the address).
    """
    from distributed import Client

    try:
        return Client(address, timeout=f"{2 * DASK_CONNECT_TIMEOUT_S:g}s")
    except (OSError, TimeoutError) as err:
        raise ScenarioError(f"--dask {address}: the scheduler does not accept the client "
                            f"({err})") from None


def run_sweep(
    scenario: str,
    params: Sequence[SweepParameter],
    out_dir: Path,
    *,
    overrides: Sequence[str] = (),
    jobs: int | None = None,
    dask_address: str | None = None,
    lft: bool = True,
    plant_uff: Path | None = None,
    chatter: ChatterSpec | None = None,
    record: str = "summary",
) -> SweepResult:
    """Run every point of the sweep and write ``table.csv``, ``table.md`` and the plot.

    Parameters
    ----------
    scenario : str
        Shipped scenario name or TOML path.
    params : sequence of SweepParameter
        Swept parameters; the points are their Cartesian product.
    out_dir : Path
        Output folder; each point's own results go to ``points/<label>/``.
    overrides : sequence of str
        ``KEY=VALUE`` applied to every point (``--set``).
    jobs : int, optional
        Local worker processes (default: the number of cores).
    dask_address : str, optional
        Scheduler address of a Dask distributed cluster; the points run there instead.
    lft : bool
        Also predict every point from the open-loop P with the lower LFT (``source`` =
        ``lft`` rows): P is identified once at the paper's low gains (one more task, written
        to ``P_identified.uff``) unless ``plant_uff`` gives one.
    plant_uff : Path, optional
        A UFF58 file with a measured P (inputs F_tool, T_m1, T_m2) used instead of the
        identification: FRFs of a real machine run through the same prediction.
    chatter : ChatterSpec, optional
        Also compute the chatter stability lobes of every row's tool-tip compliance (zeroth-
        order method of Altintas and Budak): column ``a_lim_min_m`` and ``chatter_lobes.png``.
    record : {"summary", "full"}
        What each point writes into ``points/<label>/``, and the identification into the
        sweep's folder: ``summary`` (the default) their ``summary.json`` and plots (and the
        identification's ``P_identified.uff``), no recording, trace or report; ``full`` what
        the machine file's ``[output]`` asks for, as ``cosim run`` writes it (a
        rack-and-pinion point: a recording.rrd of about 150 MB and a bus.log of about 60 MB).

    Returns
    -------
    SweepResult
    """
    from cosim.machines import load_machine

    # Fail early, before any worker starts: a bad machine file or plant (this also builds
    # a shipped plant once, before the workers need it), a machine without the experiment,
    # a bad key or value of any point, a point that would run too long, a dead scheduler.
    if record not in RECORD_CHOICES:
        raise ScenarioError(f"record = {record!r}: choose one of {', '.join(RECORD_CHOICES)}")
    check_sweep(scenario, params, overrides, lft=lft and plant_uff is None,
                dask_address=dask_address)
    out_dir.mkdir(parents=True, exist_ok=True)
    points = _points(params)
    summary_only = (["output.rerun=false", "output.bus_log=false", "output.report=false",
                     "output.dcf=false"] if record == "summary" else [])
    tasks = []
    for point in points:
        sets = [*_point_overrides(point, overrides), *summary_only]
        tasks.append((scenario, sets, str(out_dir / "points" / _point_label(point))))
    identify = lft and plant_uff is None
    ident_task = (scenario, [*overrides, *summary_only], str(out_dir))
    t0 = time.perf_counter()
    P = None
    if dask_address:
        with _dask_client(dask_address) as client:
            workers = len(client.scheduler_info()["workers"])
            futures = [client.submit(run_point, *t, pure=False) for t in tasks]
            p_future = (client.submit(run_identification_task, *ident_task, pure=False)
                        if identify else None)
            outputs = client.gather(futures)
            P = p_future.result() if p_future is not None else None
    else:
        workers = max(1, min(jobs or os.cpu_count() or 1, len(tasks) + int(identify)))
        if workers == 1:
            outputs = []
            for t in tasks:
                outputs.append(run_point(*t))
                step_done(out_dir, f"point {Path(t[2]).name}")
            if identify:
                P = run_identification_task(*ident_task)
                step_done(out_dir, "identification of P")
        else:
            outputs, P = _run_pool(tasks, ident_task if identify else None, workers, out_dir)
    if plant_uff is not None:
        from cosim.analysis.uff import read_uff58

        P = read_uff58(plant_uff)
    result = SweepResult(params=list(params), wall_time_s=time.perf_counter() - t0,
                         workers=workers, out_dir=out_dir, record=record)
    for point, out, task in zip(points, outputs, tasks, strict=True):
        mode = out["tool_tip_mode"]
        result.rows.append({**point, **{k: mode[k] for k in TABLE_COLUMNS[:-1]},
                            "source": "simulated"})
        result.frfs.append({"point": point, "f_Hz": out["f_Hz"], "compliance": out["compliance"],
                            "coherence": out.get("coherence"), "source": "simulated"})
        if P is not None:
            pred, lft_mode = lft_prediction(P, load_machine(scenario, task[1], check_fmu=False))
            result.rows.append({**point, **lft_mode, "source": "lft"})
            result.frfs.append({"point": point, "f_Hz": pred.f_Hz,
                                "compliance": np.asarray(pred.H).reshape(-1), "source": "lft"})
    result.plant = P
    if chatter is not None:
        _chatter(result, chatter, out_dir)
    write_table(result, out_dir)
    _plot(result, out_dir)
    return result


def _run_pool(tasks: list[tuple[str, list[str], str]],
              ident_task: tuple[str, list[str], str] | None, workers: int,
              out_dir: Path) -> tuple[list[dict[str, Any]], Any]:
    """Run the points (and the identification) on a local process pool; each completed task
    is noted in the sweep's summary as it ends.

    The workers are started by *spawn* (a fresh interpreter: no copy of the parent's
    threads and Rerun sink, as a fork would make) and die with the parent (:func:`_worker_init`).
    When the sweep stops early (an interruption, a failed point) the workers still running
    are terminated rather than waited for.
    """
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                               initargs=(os.getpid(),))
    outputs: list[dict[str, Any]] = [{} for _ in tasks]
    P = None
    try:
        p_future = (pool.submit(run_identification_task, *ident_task)
                    if ident_task is not None else None)
        futures = {pool.submit(run_point, *t): i for i, t in enumerate(tasks)}
        pending: set[Future[Any]] = set(futures)
        if p_future is not None:
            pending.add(p_future)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                if fut is p_future:
                    P = fut.result()
                    step_done(out_dir, "identification of P")
                else:
                    i = futures[fut]
                    outputs[i] = fut.result()
                    step_done(out_dir, f"point {Path(tasks[i][2]).name}")
    except BaseException:
        _stop_workers(pool)
        raise
    pool.shutdown()
    return outputs, P


def _worker_init(parent_pid: int) -> None:
    """Start of each sweep worker: die with the parent, leave Ctrl-C to it, and show the
    tool's warnings as the CLI does (:mod:`cosim.cli_warnings`).

    On Linux the kernel sends the worker SIGTERM when the parent dies (``prctl
    PR_SET_PDEATHSIG``, even by SIGKILL); a parent that died before that was armed is
    caught by comparing the parent pid. Elsewhere a thread polls the parent pid once a
    second. Ctrl-C reaches the whole process group: the workers ignore it, the parent
    stops them (:func:`_stop_workers`).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    warnings.showwarning = one_line(warnings.showwarning)
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent_pid:
        os._exit(1)  # the parent is gone already
    if not armed:
        threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True,
                         name="sweep-parent-watch").start()


_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _watch_parent(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(1.0)
    os._exit(1)


def _stop_workers(pool: ProcessPoolExecutor, timeout_s: float = 5.0) -> None:
    """Cancel what has not started and terminate the workers (SIGTERM, then SIGKILL after
    ``timeout_s``): a point of a stopped sweep is not worth waiting minutes for."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        if proc.is_alive():
            proc.terminate()
    deadline = time.monotonic() + timeout_s
    for proc in procs:
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.is_alive():
            proc.kill()
            proc.join(1.0)


def _chatter(result: SweepResult, spec: ChatterSpec, out_dir: Path) -> None:
    """Stability lobes of every row's compliance; ``a_lim_min_m`` per row and a plot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cosim.analysis.chatter import Cutter, stability_lobes
    from cosim.analysis.frf import Frf

    cutter = Cutter(spec.n_teeth, spec.directional_factor)
    fig, ax = plt.subplots(figsize=(9, 5))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    a_min = []
    for j, (row, d) in enumerate(zip(result.rows, result.frfs, strict=True)):
        frf = Frf(f_Hz=d["f_Hz"], H=d["compliance"], input_unit="N", output_units=("m",))
        lobes = stability_lobes(frf, spec.K_s_N_per_m2, cutter)
        row["a_lim_min_m"] = lobes.a_min_m
        a_min.append(lobes.a_min_m)
        color = colors[(j // 2 if result.plant is not None else j) % len(colors)]
        label = ", ".join(f"{k} {v:g}" for k, v in d["point"].items()) + f" ({d['source']})"
        style = "-" if d["source"] == "simulated" else "--"
        for i, lobe in enumerate(lobes.lobes):
            ax.plot(lobe.speed_rpm, 1e3 * lobe.a_lim_m, style, color=color,
                    label=label if i == 0 else None, lw=1)
    ax.set_xlabel("spindle speed [rpm]")
    ax.set_ylabel("limiting depth of cut [mm]")
    ax.set_title(f"Stability lobes: K_s {spec.K_s_N_per_m2:g} N/m², {spec.n_teeth} teeth")
    finite = [a for a in a_min if math.isfinite(a)]
    if finite:  # the lobes' tips, where the depth is a few times its minimum
        ax.set_ylim(0, 6e3 * min(finite))
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "chatter_lobes.png", dpi=110)
    plt.close(fig)


def write_table(result: SweepResult, out_dir: Path) -> None:
    """``table.csv`` (one column per swept parameter, then the mode, then the source) and
    ``table.md``."""
    names = [p.name for p in result.params]
    extra = ["a_lim_min_m"] if result.rows and "a_lim_min_m" in result.rows[0] else []
    header = [*names, *TABLE_COLUMNS, *extra]
    with open(out_dir / "table.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=header)
        writer.writeheader()
        for row in result.rows:
            writer.writerow({k: row[k] for k in header})
    titles = [*names, "f [Hz]", "ζ [%]", "k [N/µm]", "m [kg]", "source"]
    titles += ["a_lim,min [mm]"] if extra else []
    lines = ["| " + " | ".join(titles) + " |", "|" + "---|" * len(titles)]
    for row in result.rows:
        cells = [f"{row[n]:g}" for n in names] + [
            f"{row['f_Hz']:.2f}", f"{100 * row['zeta']:.2f}",
            f"{row['modal_stiffness_N_per_m'] * 1e-6:.2f}", f"{row['modal_mass_kg']:.0f}",
            row["source"]] + ([f"{1e3 * row['a_lim_min_m']:.3f}"] if extra else [])
        lines.append("| " + " | ".join(cells) + " |")
    n_points = sum(1 for r in result.rows if r["source"] == "simulated")
    lines += ["", f"{n_points} points on {result.workers} worker(s) in "
              f"{result.wall_time_s:.1f} s wall time"
              + (" (plus the low-gain identification of P for the lft rows)."
                 if result.plant is not None else ".")]
    (out_dir / "table.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


def _plot(result: SweepResult, out_dir: Path) -> None:
    from cosim.analysis.frf import Frf
    from cosim.plots import bode_plot, darker

    frfs = [Frf(f_Hz=d["f_Hz"], H=d["compliance"], coherence=d.get("coherence"),
                input_label="F", output_labels=("X",), input_unit="N", output_units=("m",))
            for d in result.frfs]
    labels = [", ".join(f"{k} {v:g}" for k, v in d["point"].items())
              + (" simulated (H1)" if d["source"] == "simulated" else " LFT prediction")
              for d in result.frfs]
    points = list(dict.fromkeys(_point_label(d["point"]) for d in result.frfs))
    colors = [f"C{points.index(_point_label(d['point'])) % 10}" for d in result.frfs]
    # simulated: solid; the LFT prediction of the same point dashed, darker, on top
    styles = [{"color": c, "ls": "-", "lw": 2.0} if d["source"] == "simulated"
              else {"color": darker(c), "ls": "--", "lw": 1.2, "zorder": 3}
              for c, d in zip(colors, result.frfs, strict=True)]
    bode_plot(out_dir / "frf_overlay.png", frfs,
              title="Tool-tip compliance X/F per sweep point: simulated (solid) and LFT "
                    "prediction (dashed)",
              labels=labels, quantities=["X/F"] * len(frfs), styles=styles)
