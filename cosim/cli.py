"""The ``cosim`` command line: one entry point with subcommands.

Exit codes (also in ``cosim --help``; defined in :mod:`cosim.exit_codes`):

====  ==========================================================================
0     success
1     the run finished but a check failed (a drive faulted, a fit did not converge)
2     bad usage or a bad scenario / parameter (nothing was simulated)
3     the FMU build failed (e.g. no C compiler)
4     the simulation stopped: an error (FMU, bus), an interruption (SIGINT, SIGTERM) or
      a full disk; partial results are kept, summary.json says interrupted or failed
====  ==========================================================================

``run``, ``cnc``, ``machine`` and ``sweep`` own their ``--out`` folder
(:mod:`cosim.run_folder`): an earlier run there is moved to ``<out>.previous``, a folder of
other files is refused (exit 2), ``summary.json`` carries the run's ``status``.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import sys
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Self

from cosim.exit_codes import (
    EXIT_BUILD,
    EXIT_CHECK_FAILED,
    EXIT_OK,
    EXIT_RUNTIME,
    EXIT_USAGE,
)
from cosim.exit_codes import EXIT_CODES_HELP as _EPILOG

if TYPE_CHECKING:
    from cosim.run_folder import RunFolder
    from cosim.scenario import Scenario
    from drivers.cycle_budget import BusLoadRow


def _cmd_run(args: argparse.Namespace) -> int:
    from cosim.machines import check_run_time, load_machine, run_commissioning

    scenario = load_machine(args.scenario, args.set)
    check_run_time(scenario)  # before the run folder is claimed
    _check_view(args, scenario)
    if args.trace is not None:
        scenario = _with_trace(scenario, args.trace)
    out = Path(args.out) if args.out else Path("results") / scenario.machine.name
    with _run_folder(args, out, "run", scenario) as folder, _live_view(args):
        result = run_commissioning(scenario, out, progress=not args.no_progress)
    print(result.text_summary())
    return _finished(folder, EXIT_OK if result.ok else EXIT_CHECK_FAILED)


def _run_folder(args: argparse.Namespace, out: Path, command: str,
                scenario: Scenario | None = None, machine: str | None = None) -> RunFolder:
    """The run folder ``out`` of ``command`` (:mod:`cosim.run_folder`), claimed by ``with``."""
    from cosim.run_folder import RunFolder

    trace = None
    if scenario is not None:
        machine = scenario.machine.name
        trace = scenario.output.trace if scenario.output.bus_log else None
    return RunFolder(out, command, machine=machine, trace=trace,
                     argv=getattr(args, "argv", None))


def _check_view(args: argparse.Namespace, scenario: Scenario) -> None:
    """Refuse ``--view`` (before anything is simulated) when the run writes no recording or
    its port on 127.0.0.1 is taken (rerun would fail to listen, and the run with it)."""
    from cosim.errors import ScenarioError
    from cosim.rerun_conventions import LOOPBACK_BIND_IP

    if not args.view:
        return
    if not scenario.output.rerun:
        raise ScenarioError("--view: output.rerun = false, so the run writes no recording "
                            "to view")
    import socket

    with socket.socket() as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as rerun's server
        try:
            probe.bind((LOOPBACK_BIND_IP, args.view_port))
        except OSError as err:
            raise ScenarioError(
                f"--view-port {args.view_port}: {LOOPBACK_BIND_IP}:{args.view_port} cannot be "
                f"served ({err.strerror or err}; an open Rerun viewer listens on 9876 by "
                "default): choose a free port with --view-port") from None


@contextlib.contextmanager
def _live_view(args: argparse.Namespace) -> Iterator[None]:
    """With ``--view``: the run's recording is also served over gRPC on 127.0.0.1 while the
    run goes (:func:`cosim.rerun_recorder.live_view`); once it serves, a Rerun viewer
    connected to it is started when there is a display, else the command to connect is
    printed."""
    if not args.view:
        yield
        return
    from cosim.rerun_log import LiveView, live_view

    with live_view(LiveView(args.view_port, on_serve=_on_serve)):
        yield


def _on_serve(uri: str) -> None:
    """Start a Rerun viewer connected to ``uri`` (with a display) or say how to connect."""
    print(f"live view: {uri} (127.0.0.1 only) serves the recording while the run goes",
          flush=True)
    why = "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    if _has_display():
        exe = _rerun_executable()
        why = "no rerun executable beside this Python or on PATH"
        if exe is not None:
            import subprocess

            try:
                # Its own session: Ctrl-C of the run leaves the viewer open; its own server
                # (--connect starts one on a free port) on the loopback too.
                viewer = subprocess.Popen(
                    [exe, "--bind", "127.0.0.1", "--connect", uri],
                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL, start_new_session=True)
            except OSError as err:
                why = f"the viewer could not be started ({err.strerror or err})"
            else:
                print(f"live view: started the Rerun viewer (pid {viewer.pid}) on it",
                      flush=True)
                return
    from urllib.parse import urlsplit

    port = urlsplit(uri).port
    print(f"live view: {why}; follow the run with\n"
          f"  rerun --connect {uri}\n"
          f"  (from another computer: ssh -L {port}:127.0.0.1:{port} to this one first; a "
          "viewer keeps what it received when the run ends)", flush=True)


def _has_display() -> bool:
    """A native viewer window can open: macOS and Windows, or X11/Wayland elsewhere."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _rerun_executable() -> str | None:
    """rerun-sdk's ``rerun`` beside this interpreter (a venv's bin/), else on PATH."""
    import shutil

    beside = Path(sys.executable).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    return str(beside) if beside.is_file() else shutil.which("rerun")


def _view_port(text: str) -> int:
    """``--view-port``: a TCP port 1..65535."""
    try:
        port = int(text)
    except ValueError:
        port = 0
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r} is not a TCP port (1..65535)")
    return port


def _add_view_options(parser: argparse.ArgumentParser) -> None:
    """``--view`` and ``--view-port`` of a command that writes a Rerun recording."""
    parser.add_argument(
        "--view", action="store_true",
        help="follow the run live in Rerun: the recording is also served over gRPC on "
        "127.0.0.1 while the run goes; with a display a Rerun viewer connected to it is "
        "started, else the 'rerun --connect URL' command is printed (recording.rrd is "
        "written all the same)")
    parser.add_argument("--view-port", type=_view_port, default=9876, metavar="PORT",
                        help="port of the live view's gRPC server on 127.0.0.1 (default 9876)")


def _finished(folder: RunFolder, code: int) -> int:
    """The closing line of a run that ended without an exception, and its exit code: a run
    whose folder closed as failed (its recording was cut by a full disk) exits with 4."""
    if folder.status == "failed" and folder.outputs_failed and code in (EXIT_OK,
                                                                       EXIT_CHECK_FAILED):
        print(f"cosim: error: {folder.final_error}{_kept(folder)}", file=sys.stderr)
        return EXIT_RUNTIME
    print(f"results written to {folder.describe()}")
    if folder.summary_error is not None:
        print(f"cosim: warning: summary.json could not be updated: "
              f"{folder.summary_error.strerror or folder.summary_error}", file=sys.stderr)
    return code


def _with_trace(scenario: Scenario, trace: str) -> Scenario:
    """``scenario`` writing its bus trace to ``trace``: a bare file name lands in the output
    folder, a path with a folder is taken relative to the working directory."""
    import dataclasses

    from cosim.scenario import OutputSection

    path = Path(trace)
    name = trace if path.name == trace else str(path.resolve())
    output = OutputSection(**{**dataclasses.asdict(scenario.output), "trace": name,
                              "bus_log": True})  # validates the extension
    return dataclasses.replace(scenario, output=output)


def _cmd_dbc(args: argparse.Namespace) -> int:
    from cosim.cnc.dbc import scenario_drive_configs, write_dbc
    from cosim.machines import load_machine, machine_type
    from drivers.cia402 import MODE_NAMES, OperationMode

    scenario = load_machine(args.scenario, args.set, check_fmu=False)
    out = Path(args.out) if args.out else Path(f"{scenario.machine.name}.dbc")
    modes: tuple[OperationMode, ...]
    if args.mode is not None:
        modes = (MODE_NAMES[args.mode],)
    else:  # the modes of the machine's cosim run, as its bring-up enables their RPDOs
        modes = machine_type(scenario.machine.type).run_modes
    configs = scenario_drive_configs(scenario, modes[0], modes[1:])
    write_dbc(out, configs)
    nodes = ", ".join(str(c.node_id) for c in configs)
    names = ", ".join(m.name for m in configs[0].run_modes) or modes[0].name
    print(f"DBC of node(s) {nodes} ({names}) written to {out}")
    return EXIT_OK


def _cmd_export_ssp(args: argparse.Namespace) -> int:
    """Write the machine's plant system as an SSP 1.0 archive (:mod:`cosim.ssp_export`)."""
    from cosim.errors import SspExportError
    from cosim.machines import load_machine
    from cosim.ssp_export import check_ssp_out, export_ssp

    try:
        if args.out:
            check_ssp_out(Path(args.out))  # before a shipped plant is built
        scenario = load_machine(args.scenario, args.set)
        out = Path(args.out) if args.out else Path(f"{scenario.machine.name}.ssp")
        plan = export_ssp(scenario, out, system_connectors=not args.no_system_connectors)
    except SspExportError as err:
        print(f"cosim: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    print(f"SSP of machine {plan.machine} written to {out}: {plan.fmu_resource} "
          f"({len(plan.inputs)} inputs, {len(plan.outputs)} outputs), {plan.ssv_resource} "
          f"({len(plan.parameters)} parameters), fixed step {plan.step_s * 1e3:g} ms")
    print(plan.scope_text())
    return EXIT_OK


def _cmd_sweep(args: argparse.Namespace) -> int:
    from cosim.machines import load_machine
    from cosim.sweep import ChatterSpec, parse_param, run_sweep

    params = [parse_param(p) for p in args.param]
    chatter = ChatterSpec.parse(args.chatter) if args.chatter is not None else None
    machine = load_machine(args.scenario, args.set, check_fmu=False).machine.name
    out = Path(args.out) if args.out else Path("results") / f"{machine}-sweep"
    if args.ballbar:
        return _ballbar_sweep(args, params, out, machine)
    with _run_folder(args, out, "sweep", machine=machine) as folder:
        result = run_sweep(args.scenario, params, out, overrides=args.set, jobs=args.jobs,
                           dask_address=args.dask, lft=not args.no_lft,
                           plant_uff=Path(args.plant_uff) if args.plant_uff else None,
                           chatter=chatter, record=args.record)
        folder.write_summary(result.summary(), "complete")
    print((out / "table.md").read_text(encoding="utf-8"))
    return _finished(folder, EXIT_OK if result.rows else EXIT_CHECK_FAILED)


def _ballbar_sweep(args: argparse.Namespace, params: list, out: Path, machine: str) -> int:
    """``cosim sweep --ballbar``: the circular test at every point."""
    from cosim.ballbar_sweep import run_ballbar_sweep

    with _run_folder(args, out, "sweep", machine=machine) as folder:
        result = run_ballbar_sweep(args.scenario, params, out, overrides=args.set,
                                   jobs=args.jobs)
        folder.write_summary(result.summary(), "complete")
    print((out / "table.md").read_text(encoding="utf-8"))
    return _finished(folder, EXIT_OK if result.rows else EXIT_CHECK_FAILED)


def _cmd_machine(args: argparse.Namespace) -> int:
    from cosim.machines import load_machine

    overrides = list(args.set)
    if args.bus:
        overrides.append(f'bus.spec="{args.bus}"')
    scenario = load_machine(args.scenario, overrides)
    if args.trace is not None:
        scenario = _with_trace(scenario, args.trace)
    out = Path(args.out) if args.out else Path("results") / f"{scenario.machine.name}-machine"
    with _run_folder(args, out, "machine", scenario) as folder, _handlers_restored():
        cycles = _serve_machine(args, scenario, out)
    print(f"stopped after {cycles} cycles")
    return _finished(folder, EXIT_OK)


@contextlib.contextmanager
def _handlers_restored() -> Iterator[None]:
    """The SIGINT and SIGTERM handlers as they were before the block (``cosim machine``
    sets its own while it serves)."""
    import signal

    old = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)


def _serve_machine(args: argparse.Namespace, scenario: Scenario, out: Path) -> int:
    """Serve the machine until Ctrl-C/SIGTERM; write its trace, signals and summary into
    ``out`` (the claimed run folder); the cycles served."""
    import signal
    import threading

    from cosim.machine import VirtualMachine, bus_spec_of
    from cosim.machine_server import MachineServer, machine_signals
    from cosim.observers import BusTrace
    from cosim.run_folder import write_summary
    from drivers.bus import open_bus

    spec = bus_spec_of(scenario)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    # The trace listens before the drives boot, so it records their boot-up frames (to disk
    # when output.bus_log; it counts the frames either way).
    trace_file = out / scenario.output.trace if scenario.output.bus_log else None
    trace = BusTrace(open_bus(spec, preserve_timestamps=True), trace_file, keep_frames=False)
    trace.on_start(None)
    try:
        machine = VirtualMachine(scenario, spec)
    except BaseException:
        trace.close()
        raise
    try:
        # Streamed to signals.arrow block by block: flat memory however long it serves.
        signals, signal_file = machine_signals(
            machine, out, decimation=scenario.output.signal_decimation,
            ring_buffer_s=scenario.output.ring_buffer_s)
    except BaseException:
        machine.close()
        trace.close()
        raise
    # The serving thread reads the trace after every poll: a kernel socket left unread for
    # long drops frames once its buffer is full.
    server = MachineServer(machine, realtime=args.realtime, on_poll=trace.drain,
                           on_cycle=signals.record)
    try:
        server.start()
        nodes = ", ".join(str(d.node_id) for d in machine.drives)
        print(f"serving {scenario.machine.name} (CiA 402 nodes {nodes}) on {spec}; "
              "stop with Ctrl-C or SIGTERM", flush=True)
        while not stop.wait(0.2) and server.running:
            pass
    finally:
        try:
            server.stop()
        finally:
            try:
                signals.flush()  # the last, partial block
            finally:
                signal_file.close()
            trace.drain()  # what came after the thread's last poll
            trace.close()
            summary = {
                "machine": scenario.machine.name, "bus": str(spec), "cycles": server.cycles,
                "simulated_time_s": server.time_ns * 1e-9, "frames": trace.count,
                "realtime": args.realtime, "local_cycles": server.local_cycles,
                "plant": {name: machine.plant.output(name) for name in _plant_outputs(machine)},
                "drives": [{"node_id": d.node_id, "state": d.state.name,
                            "faults": [f.message for f in d.fault_log]} for d in machine.drives],
            }
            # "complete": serving until stopped is the normal end; the run folder makes it
            # "failed" when this block runs because of an error.
            write_summary(out, summary, "complete")
            machine.close()
    return int(server.cycles)


def _cmd_cnc(args: argparse.Namespace) -> int:
    from cosim.machines import check_cnc_time, cnc_plan_for, load_machine, run_cnc

    overrides = list(args.set)
    if args.bus:
        overrides.append(f'bus.spec="{args.bus}"')
    scenario = load_machine(args.scenario, overrides, check_fmu=args.in_process)
    if args.dcf or args.dcf_dir:  # each drive its DCF, by the node ID the DCF names
        overrides += _dcf_overrides(scenario, args.dcf, args.dcf_dir)
        scenario = load_machine(args.scenario, overrides, check_fmu=args.in_process)
    # before the run folder is claimed: the program read and checked, the run's time
    plan = cnc_plan_for(scenario, Path(args.program) if args.program else None)
    if args.program is None:
        check_cnc_time(scenario, args.moves, args.duration)
    _check_view(args, scenario)
    if args.trace is not None:
        scenario = _with_trace(scenario, args.trace)
    out = Path(args.out) if args.out else Path("results") / f"{scenario.machine.name}-cnc"
    with _run_folder(args, out, "cnc", scenario) as folder, _live_view(args):
        result = run_cnc(scenario, out, plan=plan, in_process=args.in_process,
                         realtime=args.realtime, moves=args.moves, duration_s=args.duration,
                         progress=not args.no_progress)
    print(result.text_summary())
    if result.ok:
        return _finished(folder, EXIT_OK)
    return _finished(folder, EXIT_RUNTIME if result.stopped_by_error else EXIT_CHECK_FAILED)


def _dcf_overrides(scenario: Scenario, files: Sequence[str], folder: str | None
                   ) -> list[str]:
    """``axes.<i>.dcf`` items for the DCFs ``files`` and every ``*.dcf`` of ``folder``, each
    given to the drive of the node ID in its ``[DeviceComissioning]``.

    Raises
    ------
    cosim.errors.DcfError
        For a DCF that cannot be read, names no node ID or a node the machine has no drive
        for, a node given two DCFs, or a ``--dcf-dir`` without DCFs.
    """
    import json

    from cosim.cnc.dcf import read_dcf
    from cosim.errors import DcfError

    paths = [Path(f) for f in files]
    if folder is not None:
        found = sorted(Path(folder).glob("*.dcf"))
        if not found:
            raise DcfError(f"--dcf-dir {folder}: no *.dcf file there")
        paths += found
    nodes = {ax.node_id: i for i, ax in enumerate(scenario.axes)}
    given: dict[int, Path] = {}
    items = []
    for path in paths:
        node = read_dcf(path).node_id
        if node is None:
            raise DcfError(f"DCF {path}: no [DeviceComissioning] NodeID; a DCF names the node "
                           "it configures")
        if node not in nodes:
            raise DcfError(f"DCF {path}: [DeviceComissioning] NodeID = {node}, but "
                           f"{scenario.machine.name} has drives of node "
                           f"{', '.join(str(n) for n in nodes)}")
        if node in given:
            raise DcfError(f"DCF {path}: node {node} has a DCF already ({given[node]})")
        given[node] = path
        items.append(f"axes.{nodes[node]}.dcf={json.dumps(str(path.resolve()))}")
    return items


def _cmd_tune(args: argparse.Namespace) -> int:
    from cosim.analysis.loop_tuning import MarginBounds, TuningError
    from cosim.commissioning.tuning import TuneOptions
    from cosim.errors import ScenarioError
    from cosim.machines import load_machine, run_tuning

    scenario = load_machine(args.scenario, args.set)
    try:  # the bounds are checked before anything runs (exit code 2)
        options = TuneOptions(
            loop=args.loop,
            bounds=MarginBounds(pm_deg=args.pm, gm_dB=args.gm, ms=args.ms),
            max_load_peak=10.0 ** (args.peak / 20.0),
            max_position_peak=10.0 ** (args.position_peak / 20.0),
            integral_ratio=args.integral_ratio,
        )
    except TuningError as err:
        raise ScenarioError(str(err)) from None
    out = Path(args.out) if args.out else Path("results") / f"{scenario.machine.name}-tune"
    with _run_folder(args, out, "tune", scenario) as folder:
        result = run_tuning(scenario, out, options, progress=not args.no_progress)
    from cosim.commissioning.tuning_report import tuning_text

    print(tuning_text(result))
    return _finished(folder, EXIT_OK if result.ok else EXIT_CHECK_FAILED)


def _plant_outputs(machine: object) -> list[str]:
    """The load and motor outputs of every drive of ``machine`` (for summary.json): the ports
    its machine file names."""
    names: list[str] = []
    for ax in machine.scenario.axes:  # type: ignore[attr-defined]
        p = ax.ports
        for name in (p.x_load, p.v_load, p.theta_m, p.omega_m):
            if name and name not in names:
                names.append(name)
    return names


def _cmd_build(args: argparse.Namespace) -> int:
    """Build the plant FMUs and print the path of each.

    With ``--out DIR`` every FMU is built into DIR (replacing what is there). Without it (an
    ``args.out`` of None) each goes where the runs load it from (:func:`fmus.build.ensure_fmu`:
    ``$COSIM_FMU_DIR``, else the per-user cache), built only when missing there.
    ``--fmi-version 3`` (``args.fmi_version``) builds the FMI 3.0 co-simulation FMUs
    ``<plant>-fmi3.fmu`` from the same sources instead of the FMI 2.0 ones.
    """
    from fmus.build import available_plants, build_fmu, ensure_fmu

    plants = args.plant or available_plants()
    version = args.fmi_version
    for plant in plants:
        if args.out is None:
            path = ensure_fmu(plant, fmi_version=version)
        else:
            path = build_fmu(plant, Path(args.out), fmi_version=version)
        print(path)
    return EXIT_OK


def _cmd_build_compiled(args: argparse.Namespace) -> int:
    """Compile the hot-path modules with mypyc (drivers.compiled) and say what runs."""
    from drivers.compiled import MODULES
    from drivers.compiled_build import CompiledBuildError, build

    try:
        folder = build(force=args.force, verbose=args.verbose)
    except CompiledBuildError as err:
        print(f"cosim: compiled build failed: {err}", file=sys.stderr)
        return EXIT_BUILD
    print(f"{len(MODULES)} modules compiled in {folder}; runs load them while the sources "
          "stay as they are (FEEDDRIVE_COMPILED=0 runs the Python source)")
    return EXIT_OK


def _cmd_list(args: argparse.Namespace) -> int:
    """Print the registered machine types and the shipped machine files."""
    from cosim.machines import machine_types
    from cosim.scenario import load_scenario, shipped_scenarios

    print("machine types (machine.type):")
    for name, mt in machine_types().items():
        print(f"  {name:<12} {mt.description}")
    print("shipped machine files (cosim run NAME):")
    for name in shipped_scenarios():
        sc = load_scenario(name)
        axes = ", ".join(f"{a.name}@{a.node_id}" for a in sc.axes)
        print(f"  {name:<12} type {sc.machine.type}, plant {sc.machine.fmu}, drives {axes}")
    return EXIT_OK


def _cmd_validate(args: argparse.Namespace) -> int:
    from fmpy.validation import validate_fmu

    from cosim.machines import load_machine
    from cosim.scenario import shipped_scenarios
    from fmus.build import available_plants, ensure_fmu

    problems = 0
    for plant in available_plants():
        path = ensure_fmu(plant)
        found = validate_fmu(str(path))
        problems += len(found)
        status = "ok" if not found else f"{len(found)} problem(s)"
        print(f"FMU {plant}: {status} ({path})")
        for p in found:
            print(f"  {p}")
    for name in args.scenario or shipped_scenarios():
        try:
            row = _bus_fit_row(load_machine(name))
        except Exception as err:  # noqa: BLE001 - report every scenario, then fail
            problems += 1
            print(f"machine file {name}: {err}")
            continue
        fit = (f"bus {row.configuration}: {row.load_percent:.2f} % load "
               f"(limit {row.load_limit_percent:.0f} %), worst-case cycle "
               f"{row.worst_case_us:.0f} µs of {row.cycle_us:.0f} µs")
        if row.fits:
            print(f"machine file {name}: ok ({fit})")
        else:
            problems += 1
            print(f"machine file {name}: its cyclic traffic does not fit its bus ({fit}; "
                  f"{row.verdict}); `cosim busload {name}` shows the configurations that fit")
    return EXIT_OK if problems == 0 else EXIT_CHECK_FAILED


def _bus_fit_row(scenario: Scenario) -> BusLoadRow:
    """The load-table row of the machine's own bus, its drives brought up in the mode the
    CNC runs them in."""
    from cosim.busload_report import configured_row, scenario_load_table
    from cosim.machines.registry import machine_type

    mode = machine_type(scenario.machine.type).cnc_plan.mode_for(scenario)
    return configured_row(scenario_load_table(scenario, mode, warn=False)[1])


def _out_help(default: str) -> str:
    return (f"output folder (default {default}), owned by the run: an earlier cosim run in it "
            "is moved to <out>.previous (replacing an older one), a folder holding other "
            "files is refused; summary.json says running/complete/interrupted/failed")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for tests and documentation)."""
    parser = argparse.ArgumentParser(
        prog="cosim",
        description="Virtual commissioning of machine-tool feed drives: plant FMUs, "
        "CiA 402 drives over CAN, Rerun recordings.",
        epilog=_EPILOG,
    )
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser(
        "run", help="run the commissioning of a machine", epilog=_EPILOG,
        description="Bring the drive up over the bus, measure FRFs, run a move, "
        "write summary.json, report.md, recording.rrd, bus.log with the DBC that decodes it "
        "(bus.dbc) and each drive's DCF (drives/<axis>.dcf, .cdcf).",
    )
    run.add_argument("scenario", help="shipped machine (ballscrew, rackpinion, pressbrake, "
                     "xy_table) or the path of a machine file (TOML)")
    run.add_argument("--out", help=_out_help("results/<machine>"))
    run.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help="override a scenario or plant value by dotted name, e.g. drive.gains.Kp=600 "
        "or plant.J_m=6e-4 (repeatable)",
    )
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_view_options(run)
    run.add_argument(
        "--trace", metavar="FILE",
        help="bus trace file (default bus.log); the extension picks python-can's logger: "
        ".log candump, .asc, .blf, .csv, .trc. A bare name goes in the output folder",
    )
    run.set_defaults(func=_cmd_run)

    dbc = sub.add_parser(
        "dbc", help="write a DBC of the scenario's bus from the effective PDO mapping",
        epilog=_EPILOG,
        description="Write a DBC (cantools) with the scenario's RPDOs and TPDOs as brought up "
        "for the modes of its cosim run (the RPDO of each at its own COB-ID; the bus.dbc a "
        "run writes beside its trace) or for MODE alone, scaled to SI units, plus NMT, SYNC, "
        "EMCY, heartbeat and SDO frames.",
    )
    dbc.add_argument("scenario", help="shipped scenario name (ballscrew) or a TOML file")
    dbc.add_argument("--out", help="DBC file (default <machine>.dbc)")
    dbc.add_argument("--mode", choices=["CSP", "CSV", "CST", "IP"], default=None,
                     help="the one mode whose RPDO is written, as cosim cnc brings the drives "
                     "up in it: CSV, CSP, CST or IP (interpolated position) (default: the "
                     "modes of the machine's cosim run)")
    dbc.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario value by dotted name (repeatable)")
    dbc.set_defaults(func=_cmd_dbc)

    ssp = sub.add_parser(
        "export-ssp", help="write the machine's plant system as an SSP 1.0 archive",
        epilog=_EPILOG,
        description="Write SystemStructure.ssd, the plant FMU (resources/<plant>.fmu) and the "
        "machine file's plant parameters (resources/<machine>.ssv, bound to the FMU) into one "
        "SSP 1.0 archive for other co-simulation masters; the plant's inputs and outputs are "
        "the system's connectors. The CAN bus, the CiA 402 drives and the CNC stay in this "
        "tool (SSP has no element for them; the SSD says so); the drive firmware in the FMU "
        "is switched off, so the plant's own inputs (torques, valve commands, forces) act.",
    )
    ssp.add_argument("scenario", help="shipped machine (ballscrew, rackpinion, pressbrake, "
                     "xy_table) or the path of a machine file (TOML)")
    ssp.add_argument("--out", help="the .ssp file (default <machine>.ssp; replaced when it "
                     "exists)")
    ssp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a machine-file or plant value by dotted name, e.g. "
                     "plant.J_m=6e-4 (repeatable); the archive carries the result")
    ssp.add_argument("--no-system-connectors", action="store_true",
                     help="leave out the system's connectors and their connections (the "
                     "plant component keeps all its own): libcosim (libcosimpy 0.0.6) refuses "
                     "a connection without startElement/endElement, SSP 1.0's way of naming "
                     "the system's own connectors")
    ssp.set_defaults(func=_cmd_export_ssp)

    sweep = sub.add_parser(
        "sweep", help="sweep controller parameters (the paper's Tables 1 and 2)", epilog=_EPILOG,
        description="Run the commissioning of every point of a parameter sweep (in parallel) "
        "and tabulate the tool-tip mode: table.csv, table.md, frf_overlay.png.",
    )
    sweep.add_argument("scenario", help="shipped scenario name (rackpinion) or a TOML file")
    sweep.add_argument(
        "--param", action="append", required=True, metavar="NAME=v1,v2,...",
        help="swept parameter: Kp (N m s/rad), Ti (s), Kv ((m/min)/mm), preload (%%) or a "
        "dotted scenario key; several --param sweep their Cartesian product",
    )
    sweep.add_argument("--out", help=_out_help("results/<machine>-sweep"))
    sweep.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override applied to every point (repeatable)")
    sweep.add_argument("--jobs", type=int, help="local worker processes (default: cores)")
    sweep.add_argument("--dask", metavar="SCHEDULER_ADDRESS",
                       help="run the points on this Dask distributed scheduler instead")
    sweep.add_argument("--no-lft", action="store_true",
                       help="skip the identification and the LFT-predicted rows")
    sweep.add_argument("--plant-uff", metavar="FILE",
                       help="UFF58 file with a measured open-loop P to predict from")
    sweep.add_argument("--ballbar", action="store_true",
                       help="run the circular test (cosim ballbar, counter-clockwise) at "
                       "every point instead of the commissioning: --param radius (mm), feed "
                       "(mm/min, default 2000), kv_x, kv_y (1/s), feedforward or a dotted "
                       "machine-file key; table of G and F")
    sweep.add_argument("--chatter", metavar="Ks=2e9,teeth=4[,mu=1]", nargs="?", const="",
                       help="also compute chatter stability lobes of each row's tool-tip FRF "
                       "for this cutting coefficient (N/m^2) and cutter")
    from cosim.sweep import RECORD_CHOICES

    sweep.add_argument("--record", choices=RECORD_CHOICES, default=RECORD_CHOICES[0],
                       help="what each point writes to points/<label>/: its summary.json "
                       "(default), or its whole run as the machine file's [output] asks "
                       "(Rerun recording, bus.log, report: about 200 MB a rack-and-pinion "
                       "point)")
    sweep.set_defaults(func=_cmd_sweep)

    mach = sub.add_parser(
        "machine", help="serve a virtual machine (plant + CiA 402 drives) on a CAN bus",
        epilog=_EPILOG,
        description="Run the plant FMU and its virtual drives as CAN nodes for a controller "
        "that is not ours (paced by its SYNC) until Ctrl-C/SIGTERM; writes the bus trace and "
        "the plant's signals (signals.arrow, streamed as it serves; [output] "
        "signal_decimation and ring_buffer_s bound them) and summary.json on stop.",
    )
    mach.add_argument("scenario", help="shipped scenario name or a TOML file")
    mach.add_argument("--bus", help="python-can interface[:channel], e.g. socketcan:vcan0")
    mach.add_argument("--out", help=_out_help("results/<machine>-machine"))
    mach.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                      help="override a scenario or plant value (repeatable)")
    mach.add_argument("--trace", metavar="FILE",
                      help="bus trace file (default bus.log): .log, .asc, .blf, .csv, .trc")
    mach.add_argument("--realtime", action="store_true",
                      help="keep the machine's own clock: when the SYNC stays away, run the "
                      "cycle without it, so a silent controller trips the heartbeat consumer")
    mach.set_defaults(func=_cmd_machine)

    cnc = sub.add_parser(
        "cnc", help="run our CNC against the drives on a CAN bus (virtual or real)",
        epilog=_EPILOG,
        description="Bring the scenario's drives up by SDO, enable them (CiA 402) and run "
        "point-to-point moves under the CNC position loop, in lockstep with the drives' "
        "TPDOs or paced to the wall clock (--realtime). Writes summary.json, signals.arrow, "
        "the bus trace with the DBC that decodes it (bus.dbc), each drive's DCF (drives/) "
        "and recording.rrd.",
    )
    cnc.add_argument("scenario", help="shipped scenario name (ballscrew, rackpinion) or a TOML "
                     "file")
    cnc.add_argument("--bus", help="python-can interface[:channel] where the drives are, e.g. "
                     "socketcan:vcan0, pcan:PCAN_USBBUS1, kvaser:0")
    cnc.add_argument("--in-process", action="store_true",
                     help="serve the scenario's virtual machine in this process (reference)")
    cnc.add_argument("--realtime", action="store_true",
                     help="pace the cycles to the wall clock; report jitter and overruns")
    cnc.add_argument("--moves", type=int, default=2,
                     help="moves forward and back (default 2)")
    cnc.add_argument("--duration", type=float, metavar="SECONDS",
                     help="run moves for this much simulated time instead")
    cnc.add_argument("--program", metavar="PART.nc",
                     help="run this part program (G0/G1/G2/G3, F, G4, G17, G20/G21, G90/G91) "
                     "on the X and Y axes instead of the moves; checked before anything moves")
    cnc.add_argument("--out", help=_out_help("results/<machine>-cnc"))
    cnc.add_argument("--trace", metavar="FILE", help="bus trace file (.log, .asc, .blf, ...)")
    cnc.add_argument("--dcf", action="append", default=[], metavar="FILE",
                     help="bring the drive of the node this DCF names up with exactly its "
                     "ParameterValues (checked against the drive's EDS) instead of the "
                     "planned writes (repeatable, one per node; e.g. a run's drives/x.dcf)")
    cnc.add_argument("--dcf-dir", metavar="DIR",
                     help="the same for every *.dcf in DIR (e.g. results/ballscrew/drives)")
    cnc.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario value (repeatable)")
    cnc.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_view_options(cnc)
    cnc.set_defaults(func=_cmd_cnc)

    from cosim.busload_report import register as register_busload
    from cosim.machines import load_machine

    register_busload(sub, load_machine)

    from cosim.ballbar import register as register_ballbar

    register_ballbar(sub, load_machine)

    from cosim.replay import register as register_replay

    register_replay(sub, load_machine)

    from cosim.plant_inspect import register as register_inspect

    register_inspect(sub)

    from cosim.drive_check import register as register_drive_check

    register_drive_check(sub)

    tune = sub.add_parser(
        "tune", help="tune the velocity and position loops from measured FRFs",
        epilog=_EPILOG,
        description="Measure the velocity loop's plant over the bus (a torque chirp by the "
        "drive's measuring function), propose the velocity PI, acceleration feedback and the "
        "CNC's position gain Kv of the highest crossover within the margins, confirm them in "
        "a second run with the gains written by SDO, and write report.md, summary.json and, "
        "when confirmed, gains.toml and a DCF and concise DCF per drive.",
    )
    tune.add_argument("scenario", help="shipped machine (ballscrew, xy_table, rackpinion) or "
                      "the path of a machine file (TOML) of servo axes")
    tune.add_argument("--loop", choices=("velocity", "position", "both"), default="both",
                      help="what to tune (position: keep the machine file's velocity gains; "
                      "default both)")
    tune.add_argument("--pm", type=float, default=45.0, metavar="DEG",
                      help="least phase margin, degrees (default 45)")
    tune.add_argument("--gm", type=float, default=6.0, metavar="DB",
                      help="least gain margin, dB (default 6)")
    tune.add_argument("--ms", type=float, default=2.0, metavar="MAX",
                      help="largest maximum sensitivity max|1/(1+L)| (default 2, 6 dB)")
    tune.add_argument("--peak", type=float, default=1.0, metavar="DB",
                      help="largest resonance peak of the load velocity over the velocity "
                      "set-point in closed loop, dB (default 1)")
    tune.add_argument("--position-peak", type=float, default=0.4, metavar="DB",
                      help="largest peak of the closed position loop, dB (default 0.4)")
    tune.add_argument("--integral-ratio", type=float, default=None, metavar="R",
                      help="set the velocity PI's integral corner Ki/Kp to crossover / R "
                      "(default: keep the machine file's Ki/Kp)")
    tune.add_argument("--out", help=_out_help("results/<machine>-tune"))
    tune.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                      help="override a scenario or plant value by dotted name (repeatable)")
    tune.add_argument("--no-progress", action="store_true", help="no progress bar")
    tune.set_defaults(func=_cmd_tune)

    build = sub.add_parser("build-fmus", help="build the plant FMUs", epilog=_EPILOG)
    build.add_argument("--out", default=None,
                       help="folder for the .fmu files (default: where the runs load them: "
                       "$COSIM_FMU_DIR, else the per-user cache)")
    build.add_argument("--fmi-version", type=int, choices=(2, 3), default=2,
                       help="2: FMI 2.0 co-simulation FMUs <plant>.fmu, the ones the runs load "
                       "(default); 3: FMI 3.0 co-simulation FMUs <plant>-fmi3.fmu from the same "
                       "sources")
    build.add_argument("plant", nargs="*", help="plants to build (default: all)")
    build.set_defaults(func=_cmd_build)

    comp = sub.add_parser(
        "build-compiled", epilog=_EPILOG,
        help="compile the lockstep cycle's hot path with mypyc (optional, about 2x faster)",
        description="Compile the modules that run every bus cycle (the drive, the PDOs, the "
        "CNC's cyclic exchange, the master, the bus) with mypyc from the same sources into "
        "the per-user cache; runs load them while the sources match the build. Needs mypy "
        "(pip install 'feeddrive-cosim[compiled]'), Python.h (python3-dev) and gcc.",
    )
    comp.add_argument("--force", action="store_true", help="rebuild even when a build exists")
    comp.add_argument("--verbose", action="store_true", help="print mypyc's output")
    comp.set_defaults(func=_cmd_build_compiled)

    lst = sub.add_parser("list", help="list the machine types and the shipped machine files",
                         epilog=_EPILOG)
    lst.set_defaults(func=_cmd_list)

    val = sub.add_parser(
        "validate", help="validate the FMUs (fmpy validate) and the scenarios", epilog=_EPILOG
    )
    val.add_argument("scenario", nargs="*", help="scenarios to check (default: all shipped)")
    val.set_defaults(func=_cmd_validate)
    return parser


class _Warnings:
    """How a command shows warnings, for the time of the ``with`` block (one hook of
    :func:`warnings.showwarning`):

    * the tool's own warnings as one line ``cosim: warning: <message>`` on stderr
      (:mod:`cosim.cli_warnings`), not in Python's ``file:line: Category`` format, which
      names a line of python-can or of the module that called ``warn``;
    * the EDS reader's one-per-object "no DefaultValue" warnings collapsed into one note
      per file at the end of the command (a vendor EDS often leaves a hundred objects
      without a default; ``cosim drive-check`` shows what the CNC does with the ones it
      uses);
    * foreign warnings (numpy, python-can's own, ...) as Python shows them.

    The filters are Python's: a warning filtered out (``-W ignore``, ``PYTHONWARNINGS``)
    is not shown, and a repeated one is shown once per place it comes from.
    """

    def __enter__(self) -> Self:
        from cosim.cli_warnings import one_line
        from drivers.od import EdsUnsetWarning

        self.counts: dict[str, int] = {}
        self._show = warnings.showwarning
        counts = self.counts
        show = one_line(self._show)

        def display(message: Warning | str, category: type[Warning], filename: str,
                    lineno: int, file: Any = None, line: str | None = None) -> None:
            if issubclass(category, EdsUnsetWarning):
                name = str(message).split(" [", 1)[0]
                counts[name] = counts.get(name, 0) + 1
                return
            show(message, category, filename, lineno, file, line)

        warnings.showwarning = display
        return self

    def __exit__(self, *exc: object) -> None:
        warnings.showwarning = self._show
        for name, n in self.counts.items():
            print(f"cosim: note: {name}: {n} object(s) have no DefaultValue; each holds the "
                  "type's zero or its limit nearest zero (the real drive has its own value)",
                  file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (see the module docstring)."""
    from cosim.run_folder import take_last_closed

    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    # rerun's file writer logs a full disk itself, in three lines, before the recorder can
    # say it once (OutputWriteError); read when rerun is first imported (here or in a sweep
    # worker); RUST_LOG set by the user wins.
    rust_log = "RUST_LOG" not in os.environ
    if rust_log:
        os.environ["RUST_LOG"] = _RUST_LOG
    take_last_closed()  # a folder of an earlier call in this process is not this run's
    try:
        return _main(args)
    finally:
        if rust_log:
            os.environ.pop("RUST_LOG", None)


def _main(args: argparse.Namespace) -> int:
    """Run the command of ``args`` and map its errors to exit codes (see :func:`main`)."""
    from cosim.errors import (
        CommissioningError,
        CosimError,
        FmuCallError,
        OutputFolderError,
        OutputWriteError,
        ScenarioError,
    )
    from cosim.run_folder import (
        describe_error,
        interruption_name,
        signals_as_interrupt,
        take_last_closed,
    )
    from drivers.errors import DriversError

    try:
        from fmus.errors import FmuBuildError
    except ImportError:  # pragma: no cover - fmus is part of this distribution
        FmuBuildError = ()  # type: ignore[assignment,misc]

    try:
        # SIGTERM (and SIGHUP) stop a run as Ctrl-C does: the recording and the trace are
        # closed, summary.json says "interrupted".
        with signals_as_interrupt(), _Warnings():
            return int(args.func(args))
    except (ScenarioError, OutputFolderError) as err:
        print(f"cosim: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except FmuBuildError as err:  # type: ignore[misc]
        print(f"cosim: FMU build failed: {err}", file=sys.stderr)
        return EXIT_BUILD
    except (FmuCallError, CommissioningError) as err:
        print(f"cosim: simulation stopped: {err}{_kept(take_last_closed())}", file=sys.stderr)
        return EXIT_RUNTIME
    except OSError as err:
        folder = take_last_closed()
        if not isinstance(err, OutputWriteError) and (
                folder is None or err.errno not in _OUTPUT_ERRNOS):
            raise  # not an output file of a run: a bug, with its traceback
        where = f" in {folder.path}" if folder is not None else ""
        print(f"cosim: error{where}: {describe_error(err)}{_kept(folder)}", file=sys.stderr)
        return EXIT_RUNTIME
    except (CosimError, DriversError) as err:
        print(f"cosim: error: {err}{_kept(take_last_closed())}", file=sys.stderr)
        return EXIT_RUNTIME
    except KeyboardInterrupt as err:
        print(f"cosim: interrupted ({interruption_name(err)}){_kept(take_last_closed())}",
              file=sys.stderr)
        return EXIT_RUNTIME


#: rerun's log filter for a run (see :func:`main`).
_RUST_LOG = "warn,re_log_encoding::rrd=off,re_sdk::recording_stream=off"

#: errno values of a result file that cannot be written for want of room.
_OUTPUT_ERRNOS = frozenset(
    getattr(errno, name) for name in ("ENOSPC", "EDQUOT", "EFBIG") if hasattr(errno, name))


def _kept(folder: RunFolder | None) -> str:
    """``; partial results kept in D/ (status S): files`` for a stopped run's message."""
    from cosim.run_folder import describe_error

    if folder is None or folder.status in (None, "rolled back"):
        return "; no results were written"
    text = (f"; partial results kept in {folder.path}/ (status {folder.status}): "
            f"{', '.join(folder.files()) or 'nothing'}")
    if folder.summary_error is not None:
        text += (f"; summary.json could not be updated "
                 f"({describe_error(folder.summary_error)})")
    return text


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
