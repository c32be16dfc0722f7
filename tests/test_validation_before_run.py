"""Everything is validated before anything is simulated, and a run stays on this machine and
in its output folder.

Each bad input a user met is refused with exit code 2 and one line naming the machine-file
key (or the command-line option) and the value, before a bus, a trace or the output folder
is opened: no traceback, no output folder, no internal names. The command-line cases run
``cosim`` in a subprocess, as a user does; the others load the machine file in-process.
No test opens a network bus (the network cases are refused while the file is loaded).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.errors import ScenarioError
from cosim.machines import check_cnc_time, check_run_time, load_machine
from cosim.scenario import load_scenario
from drivers.bus import BusSpec, network_exposure
from drivers.od import EdsError, ObjectDictionary

SECRET = "hunter2-do-not-echo"


def cosim(cwd: Path, *args: str, code: str | None = None) -> subprocess.CompletedProcess[str]:
    """``cosim *args`` (or the Python ``code``) in a subprocess in ``cwd``, without the user's
    CAN configuration."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    cmd = [sys.executable, "-c", code] if code else [sys.executable, "-m", "cosim.cli", *args]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300,
                          check=False)


def refused(tmp_path: Path, *args: str, named: tuple[str, ...], out: Path | None = None,
            code: str | None = None) -> str:
    """Run ``cosim *args --out <tmp>/out`` and check the refusal: exit 2, every ``named``
    text in stderr, on one line, no traceback, no output folder (or an empty one); stderr."""
    out = tmp_path / "out" if out is None else out
    cmd = (*args, "--out", str(out)) if code is None else args
    proc = cosim(tmp_path, *cmd, code=code)
    err = proc.stderr
    assert proc.returncode == 2, (proc.returncode, err[-3000:])
    assert "Traceback" not in err, err
    for text in named:
        assert text in err, (text, err)
    lines = [line for line in err.splitlines() if line.startswith("cosim: error")]
    assert lines and all(text in lines[-1] for text in named), err
    if out.is_dir():
        assert not any(out.iterdir()), sorted(out.iterdir())
    return err


# ----------------------------------------------------------------- values the drive holds


@pytest.mark.parametrize(("machine", "override", "named"), [
    ("ballscrew", "drive.gains.Kp=1e300", ("drive.gains.Kp = 1e+300", "REAL32")),
    ("ballscrew", "experiments.mechanics.amplitude=1e300",
     ("experiments.mechanics.amplitude = 1e+300", "REAL32")),
    ("ballscrew", "experiments.active_damping.omega0_rad_s=1e-40",
     ("experiments.active_damping.omega0_rad_s = 1e-40", "1/ω0 = 1e+40", "REAL32")),
    ("rackpinion", "rackpinion.Kp_Nms_rad=1e38",
     ("drive.gains.Kp = 5e+40", "rackpinion.Kp_Nms_rad", "REAL32")),
    ("ballscrew", "drive.gains.torque_limit_Nm=1e6",
     ("drive.gains.torque_limit_Nm = 1e+06", "1..65535 ‰")),
    ("ballscrew", "drive.rated_torque_Nm=0.7205",
     ("drive.rated_torque_Nm = 0.7205", "whole number of mN m")),
], ids=["Kp", "amplitude", "omega0", "rackpinion-Kp", "torque-limit", "rated-torque"])
def test_a_value_the_drive_cannot_hold_is_refused(tmp_path: Path, machine: str, override: str,
                                                   named: tuple[str, ...]) -> None:
    err = refused(tmp_path, "run", machine, "--no-progress", "--set", override, named=named)
    assert "encoder_counts_per_rev" not in err and "rpdo1" not in err


@pytest.mark.parametrize(("machine", "override", "named"), [
    ("ballscrew", "drive.scale_resolution_m=1.5e-10",
     "drive.scale_resolution_m = 1.5e-10 m is 0.15 nm"),
    ("ballscrew", "axes.0.feed_constant_m=5.0", "axes[0].feed_constant_m = 5 m is 5e+09 nm"),
    ("ballscrew", "drive.following_error_window_m=1e10",
     "drive.following_error_window_m = 1e+10 m"),
    ("ballscrew", "drive.encoder_counts=4294967296",
     "drive.encoder_counts = 4294967296 must be > 0 and <= 2147483647"),
    ("ballscrew", "axes.0.encoder_counts=2147483648", "axes[0].encoder_counts = 2147483648"),
    ("ballscrew", "timing.bus_cycle_us=1125", "timing.bus_cycle_us = 1125"),
    ("ballscrew", "experiments.move.distance_m=1000",
     "experiments.move.distance_m = 1000 m is 5.24288e+10 encoder increments"),
    ("ballscrew", ("experiments.move.j_max_m_s3=1e9,experiments.move.a_max_m_s2=1e6,"
                   "experiments.move.v_max_m_s=1000"), "beyond the drive's INTEGER32 velocity"),
    ("pressbrake", "drive.quick_stop_decel_m_s2=1e30", "drive.quick_stop_decel_m_s2 = 1e+30"),
    ("pressbrake", "pressbrake.force_limit_N=1e10",
     "drive.rated_torque_Nm = 1.25e+10 N m (1.25 × pressbrake.force_limit_N)"),
    ("ballscrew", "drive.encoder_counts=" + "9" * 400, "drive.encoder_counts = 9.999e+399"),
])
def test_integer_objects_are_range_checked_at_load(machine: str, override: str,
                                                   named: str) -> None:
    with pytest.raises(ScenarioError) as err:
        load_machine(machine, override.split(","))
    assert named in str(err.value)
    assert len(str(err.value)) < 400  # no 300-digit integers


@pytest.mark.parametrize(("override", "named"), [
    ("plant.stiffness_model=0.5", "plant.stiffness_model = 0.5"),
    ("plant.stiffness_model=true", "plant.stiffness_model = True"),
])
def test_a_float_or_boolean_for_an_fmu_integer_is_refused(tmp_path: Path, override: str,
                                                          named: str) -> None:
    refused(tmp_path, "run", "ballscrew", "--no-progress", "--set", override,
            named=(named, "Integer parameter"))


@pytest.mark.parametrize(("override", "named"), [
    ("plant.stiffness_model=1.0", "not a float"),
    ("plant.stiffness_model=2", "must be <= 1 (the FMU's declared max)"),
    ("plant.stiffness_model=4294967296", "FMI Integers hold"),
    ("plant.fw_encoder_counts=5", "set by cosim"),
])
def test_fmu_integer_parameters_are_checked(override: str, named: str) -> None:
    with pytest.raises(ScenarioError, match=r"plant\.\w+ = "):
        load_machine("ballscrew", [override])
    with pytest.raises(ScenarioError) as err:
        load_machine("ballscrew", [override])
    assert named in str(err.value)


@pytest.mark.parametrize(("override", "named"), [
    ("timing.bus_cycle_us=1000.0", "timing.bus_cycle_us = 1000.0 must be an integer"),
    ("cnc.node_id=true", "cnc.node_id = True must be an integer (not a boolean)"),
    ("axes.0.node_id=1.0", "axes[0].node_id = 1.0 must be an integer"),
    ("bus.faults.rules=[{kind='delay', delay_cycles=true}]", "delay_cycles = True"),
    ("drive.gains.Kp=true", "drive.gains.Kp = True must be a number"),
])
def test_integer_keys_refuse_floats_and_booleans(override: str, named: str) -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario("ballscrew", [override])
    assert named in str(err.value)


@pytest.mark.parametrize(("override", "named"), [
    ("experiments.mechanics.band_Hz=[120.0, nan]", "experiments.mechanics.band_Hz[1] = nan"),
    ("experiments.shaker.band_Hz=[-inf, 10.0]", "experiments.shaker.band_Hz[0] = -inf"),
    ("plant.J_m=inf", "plant.J_m = inf"),
    ("plant.J_m=[1.0, nan]", "plant.J_m = a list"),
    ("plant.J_m={a=nan}", "plant.J_m = a table"),
    ("bus.faults.rules=[{kind='drop', probability=nan}]",
     "bus.faults.rules[0].probability = nan"),
    ("drive.gains={Kp=inf}", "drive.gains.Kp = inf"),
])
def test_nan_and_inf_are_refused_in_lists_and_nested_sections(override: str, named: str) -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario("ballscrew", [override])
    assert named in str(err.value)


# ----------------------------------------------------------------- files


def test_an_eds_that_is_no_eds_is_named_and_not_echoed(tmp_path: Path) -> None:
    notes = tmp_path / "notes.txt"
    notes.write_text(f"password = {SECRET}\nmore text\n")
    for key in ("drive.eds", "axes.0.eds"):
        err = refused(tmp_path, "run", "ballscrew", "--no-progress", "--set",
                      f'{key}="{notes}"', named=("notes.txt", "not an EDS file", "line 1"))
        assert SECRET not in err and "more text" not in err
    ini = tmp_path / "settings.ini"
    ini.write_text(f"[{SECRET}]\nx = 1\n[{SECRET}]\ny = 2\n")
    err = refused(tmp_path, "run", "ballscrew", "--no-progress", "--set",
                  f'drive.eds="{ini}"', named=("settings.ini", "not an EDS file", "line 3"))
    assert SECRET not in err


@pytest.mark.parametrize(("text", "named"), [
    (f"{SECRET}\n", "line 1 comes before any [section] header"),
    (f"[FileInfo]\nFileName=x.eds\n{SECRET}\n", "line 3 is neither a [section] header"),
    (f"[a]\n{SECRET}=1\n{SECRET}=2\n", "a key appears twice in one section (line 3)"),
    (f"[{SECRET}]\nx=1\n", "no object sections"),
])
def test_the_eds_reader_never_echoes_a_file_that_is_no_eds(tmp_path: Path, text: str,
                                                          named: str) -> None:
    path = tmp_path / "wrong.eds"
    path.write_text(text)
    with pytest.raises(EdsError) as err:
        ObjectDictionary.from_eds(path)
    assert named in str(err.value) and "wrong.eds" in str(err.value)
    assert SECRET not in str(err.value)
    # no chained parser error either (a traceback would print the line)
    assert err.value.__cause__ is None
    assert err.value.__context__ is None or err.value.__suppress_context__


@pytest.mark.parametrize("command", ["run", "cnc", "machine", "sweep"])
def test_out_naming_a_file_is_refused(tmp_path: Path, command: str) -> None:
    (tmp_path / "afile").write_text("mine\n")
    machine = "rackpinion" if command == "sweep" else "ballscrew"
    extra = ("--param", "Kp=0.5") if command == "sweep" else ()
    refused(tmp_path, command, machine, *extra, out=tmp_path / "afile",
            named=("--out", "afile", "is not a folder"))
    assert (tmp_path / "afile").read_text() == "mine\n"


def test_out_in_a_folder_that_cannot_be_written_is_refused(tmp_path: Path) -> None:
    if os.geteuid() == 0:  # root writes into any folder: a read-only file system instead
        target = Path("/proc/cosim-validation-test")
        if not Path("/proc").is_dir():
            pytest.skip("no /proc")
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        target = ro / "out"
    try:
        refused(tmp_path, "run", "ballscrew", "--no-progress", out=target,
                named=("cannot write into", str(target)))
    finally:
        if os.geteuid() != 0:
            (tmp_path / "ro").chmod(0o755)


def test_a_machine_name_with_a_path_is_refused(tmp_path: Path) -> None:
    work = tmp_path / "a" / "b" / "c"
    work.mkdir(parents=True)
    proc = cosim(work, "run", "ballscrew", "--no-progress", "--set",
                 'machine.name="../../../x"')
    assert proc.returncode == 2, proc.stderr
    assert "machine.name = '../../../x'" in proc.stderr and "Traceback" not in proc.stderr
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a", "b", "c"]


@pytest.mark.parametrize("name", [".", "..", "a/b", "x.y", "a" * 65, ""])
def test_machine_name_is_a_plain_name(name: str) -> None:
    with pytest.raises(ScenarioError, match=r"machine\.name = "):
        load_scenario("ballscrew", [f'machine.name="{name}"'])


@pytest.mark.parametrize("trace", ["../../x.log", "/tmp/cosim-validation-x.log", "sub/x.log"])
def test_a_trace_from_the_machine_file_stays_in_the_output_folder(tmp_path: Path,
                                                                   trace: str) -> None:
    refused(tmp_path, "run", "ballscrew", "--no-progress", "--set", f'output.trace="{trace}"',
            named=(f"output.trace = '{trace}'", "bare file name"))
    assert not Path("/tmp/cosim-validation-x.log").exists()
    assert not (tmp_path.parent / "x.log").exists()


def test_a_trace_path_from_the_command_line_is_still_taken(tmp_path: Path) -> None:
    from cosim.cli import _with_trace

    sc = _with_trace(load_machine("ballscrew"), str(tmp_path / "elsewhere" / "t.blf"))
    assert sc.output.trace == str((tmp_path / "elsewhere" / "t.blf").resolve())
    assert _with_trace(load_machine("ballscrew"), "t.asc").output.trace == "t.asc"


# ----------------------------------------------------------------- sweeps


def test_a_dask_scheduler_that_does_not_answer_is_refused(tmp_path: Path) -> None:
    refused(tmp_path, "sweep", "rackpinion", "--param", "Kp=0.5", "--dask", "tcp://127.0.0.1:1",
            named=("--dask tcp://127.0.0.1:1", "no Dask scheduler answers"))


def test_dask_not_installed_is_said(tmp_path: Path) -> None:
    out = tmp_path / "out"
    code = ("import sys; sys.modules['distributed'] = None; "
            "from cosim.cli import main; sys.exit(main(['sweep', 'rackpinion', '--param', "
            f"'Kp=0.5', '--dask', 'tcp://127.0.0.1:8786', '--out', {str(out)!r}]))")
    refused(tmp_path, out=out, code=code,
            named=("--dask tcp://127.0.0.1:8786", "distributed package is not installed"))


def test_a_sweep_needs_its_experiment(tmp_path: Path) -> None:
    refused(tmp_path, "sweep", "ballscrew", "--param", "Kp=0.5",
            named=("machine type 'ballscrew'", "shaker", "mechanics, velocity_loop",
                   "rackpinion"))


def test_every_sweep_point_is_checked_before_the_first_runs(tmp_path: Path) -> None:
    refused(tmp_path, "sweep", "rackpinion", "--param", "Kp=0.5,-1",
            named=("sweep point Kp-1", "rackpinion.Kp_Nms_rad = -1.0"))


# ----------------------------------------------------------------- experiments


@pytest.mark.parametrize(("override", "named"), [
    ("experiments.mechanics.band_Hz=[5000.0,6000.0]",
     ("experiments.mechanics.band_Hz = [5000.0, 6000.0]", "20..1000 Hz")),
    ("experiments.velocity_loop.band_Hz=[10.0,400.0]",
     ("experiments.velocity_loop.band_Hz = [10.0, 400.0]",)),
    ("experiments.move.distance_m=0", ("experiments.move.distance_m = 0.0",)),
    ("plant.fw_enable=false", ("plant.fw_enable = False", "set by cosim")),
    ("experiments.mechanics.duration_s=1e9",
     ("experiments.mechanics.duration_s = 1000000000.0", "at most 600 s")),
], ids=["band", "band-below-sweep", "distance", "fw_enable", "duration"])
def test_an_experiment_that_would_fail_late_is_refused_first(tmp_path: Path, override: str,
                                                              named: tuple[str, ...]) -> None:
    refused(tmp_path, "run", "ballscrew", "--no-progress", "--set", override, named=named)


def test_the_shaker_sweep_is_checked_too() -> None:
    with pytest.raises(ScenarioError, match=r"experiments\.shaker\.band_Hz = \[20\.0, 100\.0\]"):
        load_scenario("rackpinion", ["experiments.shaker.band_Hz=[20.0, 100.0]"])
    with pytest.raises(ScenarioError, match=r"experiments\.shaker\.duration_s = 700\.0 s"):
        load_scenario("rackpinion", ["experiments.shaker.duration_s=700"])


# ----------------------------------------------------------------- node IDs


@pytest.mark.parametrize(("machine", "override", "named"), [
    ("rackpinion", "axes.1.node_id=127", "axes[1] (x).node_id = 127 is cnc.node_id"),
    ("rackpinion", "axes.1.node_id=1", "axes[1] (x).node_id = 1 is also the node ID of axes[0]"),
    ("pressbrake", "axes.1.node_id=128", "axes[1].node_id = 128 must be >= 1 and <= 127"),
    ("ballscrew", "axes.0.node_id=0", "axes[0].node_id = 0 must be >= 1 and <= 127"),
    ("ballscrew", "cnc.node_id=1", "axes[0] (x).node_id = 1 is cnc.node_id"),
])
def test_node_ids_are_checked(tmp_path: Path, machine: str, override: str, named: str) -> None:
    refused(tmp_path, "run", machine, "--no-progress", "--set", override, named=(named,))


# ----------------------------------------------------------------- simulated time


@pytest.mark.parametrize("args", [
    ("run", "ballscrew", "--no-progress", "--set", "experiments.move.dwell_s=1e9"),
    ("run", "rackpinion", "--no-progress", "--set", "experiments.shaker.repeats=100",
     "--set", "experiments.shaker.duration_s=600"),
    ("cnc", "ballscrew", "--no-progress", "--moves", "100000000"),
    ("cnc", "ballscrew", "--no-progress", "--duration", "1e6"),
    ("sweep", "rackpinion", "--param", "Kp=0.5", "--set", "experiments.shaker.repeats=90"),
], ids=["run-dwell", "run-shaker", "cnc-moves", "cnc-duration", "sweep-identification"])
def test_a_run_longer_than_the_limit_is_refused(tmp_path: Path, args: tuple[str, ...]) -> None:
    refused(tmp_path, *args, named=("limits.max_simulated_time_s = 3600 s",
                                    "--set limits.max_simulated_time_s="))


def test_the_limit_can_be_raised() -> None:
    long = ["experiments.move.dwell_s=1e5"]
    with pytest.raises(ScenarioError, match="would simulate 100"):
        check_run_time(load_machine("ballscrew", long))
    check_run_time(load_machine("ballscrew", [*long, "limits.max_simulated_time_s=2e5"]))
    sc = load_machine("ballscrew", check_fmu=False)
    check_cnc_time(sc, 2, None)
    with pytest.raises(ScenarioError, match=r"cosim cnc --duration 4000"):
        check_cnc_time(sc, 2, 4000.0)


# ----------------------------------------------------------------- the network


@pytest.mark.parametrize(("spec", "leaves"), [
    ("virtual", False),
    ("virtual:x", False),
    ("socketcan:vcan0", False),
    ("pcan:PCAN_USBBUS1", False),
    ("slcan:/dev/ttyACM0", False),
    ("slcan:loop://", False),
    ("serial:socket://127.0.0.1:3000", False),
    ("serial:socket://localhost:3000", False),
    ("udp_multicast:239.74.163.2", True),
    ("socketcand:can0", True),
    ("serial:socket://10.0.0.5:3000", True),
    ("slcan:rfc2217://192.168.1.9:2217", True),
    ("pcan:PCAN_LANBUS1", True),
])
def test_which_buses_leave_the_machine(spec: str, leaves: bool) -> None:
    assert (network_exposure(BusSpec.parse(spec)) is not None) is leaves  # parsed, never opened


def test_a_network_bus_is_refused_unless_allowed() -> None:
    with pytest.raises(ScenarioError, match=r"bus\.spec = 'udp_multicast:239\.74\.163\.2'.*"
                                            r"bus\.allow_network = true"):
        load_scenario("ballscrew", ['bus.spec="udp_multicast:239.74.163.2"'])
    sc = load_scenario("ballscrew", ['bus.spec="udp_multicast:239.74.163.2"',
                                     "bus.allow_network=true"])  # loaded, not opened
    assert sc.bus.allow_network


@pytest.mark.parametrize("args", [
    ("drive-check", "--eds", "EDS", "--bus", "udp_multicast:239.74.163.2"),
    ("replay", "--to", "cnc", "trace.log", "--bus", "udp_multicast:239.74.163.2"),
], ids=["drive-check", "replay"])
def test_commands_that_open_a_bus_refuse_a_network_one(tmp_path: Path,
                                                        args: tuple[str, ...]) -> None:
    """``cosim drive-check --bus`` and ``cosim replay --bus`` take the bus from the command
    line: a bus that leaves the machine needs --allow-network-bus (nothing is opened)."""
    from drivers.od import SERVO_DRIVE_EDS

    args = tuple(str(SERVO_DRIVE_EDS) if a == "EDS" else a for a in args)
    proc = cosim(tmp_path, *args)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "--bus = 'udp_multicast:239.74.163.2'" in proc.stderr
    assert "--allow-network-bus" in proc.stderr
    assert proc.stdout == ""  # refused before the plan or anything else is printed


def test_a_network_bus_from_the_command_line_is_refused(tmp_path: Path) -> None:
    refused(tmp_path, "cnc", "ballscrew", "--no-progress", "--bus", "socketcand:can0",
            named=("bus.spec = 'socketcand:can0'", "bus.allow_network = true"))
