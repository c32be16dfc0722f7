"""`cosim cnc`: our CNC against drives it does not own, lockstep identity, heartbeats.

The machine is served by :class:`~cosim.machine_server.MachineServer` in a thread on a private
virtual channel: the same frames and the same serving loop as a ``cosim machine`` process on
vcan0 (tests/vcan/ repeats the identity check across two processes on a real SocketCAN).
"""

from __future__ import annotations

import itertools
import json
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.cnc.job import CncJobResult
from cosim.errors import ScenarioError
from cosim.machine import VirtualMachine
from cosim.machine_server import MachineServer
from cosim.machines import load_machine
from cosim.machines import run_cnc as run_cnc_job
from cosim.scenario import Scenario, load_scenario
from cosim.signals import read_signals

_channel = itertools.count()
_QUIET = ["output.rerun=false"]


def _scenario(name: str = "ballscrew", extra: tuple[str, ...] = ()) -> Scenario:
    channel = f"cnc-job-{next(_channel)}-{time.monotonic_ns()}"
    return load_machine(name, [f'bus.spec="virtual:{channel}"', *_QUIET, *extra])


def _same(a: CncJobResult, b: CncJobResult) -> list[str]:
    """Names of the signals that differ (bit for bit, NaN equal to NaN)."""
    assert np.array_equal(a.t_ns, b.t_ns)
    return [k for k in a.signals
            if not np.array_equal(a.signals[k], b.signals[k], equal_nan=True)]


@pytest.mark.parametrize(("machine", "moves", "fe_max_m", "end_m"), [
    ("ballscrew", 2, 5e-4, 2e-5),
    ("rackpinion", 2, 5e-4, 2e-5),
    ("pressbrake", 1, 2e-3, 5.1e-6),  # hydraulic CSP, 5 µm encoder counts
])
def test_cnc_over_the_bus_is_bit_identical_to_in_process(
    machine: str, moves: int, fe_max_m: float, end_m: float, tmp_path: Path
) -> None:
    sc = _scenario(machine, ("experiments.move.dwell_s=0.05",))
    ref = run_cnc_job(sc, tmp_path / "ref", in_process=True, moves=moves)
    with VirtualMachine(sc) as vm, MachineServer(vm):
        remote = run_cnc_job(sc, tmp_path / "remote", moves=moves)
    assert ref.ok and remote.ok, (ref.summary["error"], remote.summary["error"])
    assert remote.summary["cycles"] == ref.summary["cycles"] > 500
    assert _same(ref, remote) == []
    # The moves really happened and were followed: a non-trivial, equal, following error.
    assert ref.summary["moves_done"] == moves
    assert 1e-7 < ref.summary["max_following_error_m"] < fe_max_m
    assert abs(ref.summary["final_position_error_m"]) <= end_m
    saved = read_signals(tmp_path / "remote").signals
    assert np.array_equal(saved["position"], remote.signals["position"])
    summary = json.loads((tmp_path / "remote" / "summary.json").read_text())
    assert summary["stepping"] == "lockstep over the bus" and summary["error"] is None


def test_a_changed_plant_is_not_identical(tmp_path: Path) -> None:
    """The identity check can fail: a 10 % heavier motor changes the recorded signals."""
    sc = _scenario(extra=("experiments.move.dwell_s=0.05",))
    ref = run_cnc_job(sc, tmp_path / "ref", in_process=True, moves=1)
    heavier = load_machine("ballscrew", [f'bus.spec="{sc.bus.spec}"', *_QUIET,
                                          "experiments.move.dwell_s=0.05", "plant.J_m=5.6e-4"])
    with VirtualMachine(heavier) as vm, MachineServer(vm):
        remote = run_cnc_job(sc, tmp_path / "remote", moves=1)
    assert "position" in _same(ref, remote)


def test_no_machine_on_the_bus_is_named(tmp_path: Path) -> None:
    sc = _scenario(extra=("cnc.tpdo_timeout_ms=200",))
    result = run_cnc_job(sc, tmp_path / "none")
    # canopen's SDO client times out at bring-up: the error names the node and the object
    assert not result.ok and result.stopped_by_error
    assert "node 1" in result.summary["error"] and "0x" in result.summary["error"]
    assert result.summary["error_stage"] == "bring-up" and result.summary["cycles"] == 0
    assert (tmp_path / "none" / "summary.json").exists()


def test_a_machine_that_stops_answering_stops_the_lockstep_cnc(tmp_path: Path) -> None:
    """Lockstep: the machine stops serving mid-run; the CNC reports the silent node by its
    TPDO time-out instead of hanging, and keeps what it recorded."""
    sc = _scenario(extra=("cnc.tpdo_timeout_ms=300",))
    vm = VirtualMachine(sc)
    server = MachineServer(vm).start()

    import threading

    served: list[int] = []

    def stop_later() -> None:
        while server.cycles < 300:
            time.sleep(0.002)
        server.stop()
        served.append(server.cycles)  # the machine's last cycle: 300 and a few more

    stopper = threading.Thread(target=stop_later)
    stopper.start()
    try:
        result = run_cnc_job(sc, tmp_path / "lost", moves=2)
    finally:
        stopper.join(5)
        vm.close()
    assert not result.ok and result.stopped_by_error
    assert result.summary["error_kind"] == "DriveSilentError"
    assert "TPDO" in result.summary["error"] and "node(s) 1" in result.summary["error"]
    # everything up to the loss is recorded, and nothing after it
    assert served and served[0] - 5 <= result.t_ns.size <= served[0] + 1, (result.t_ns.size, served)
    assert (tmp_path / "lost" / "summary.json").exists()


def test_realtime_machine_faults_when_the_cnc_falls_silent(tmp_path: Path) -> None:
    """Real time: the CNC stops sending; the machine runs on its own clock, the drive's
    heartbeat consumer (0x1016, 150 ms) trips: EMCY 0x8130, fault reaction, axis at rest."""
    from drivers.cia402 import State
    from drivers.emcy import EmcyCode

    sc = _scenario()
    vm = VirtualMachine(sc)
    with MachineServer(vm, realtime=True) as server:
        result = run_cnc_job(sc, tmp_path / "rt", realtime=True, moves=1)
        assert result.ok, result.summary["error"]
        deadline = time.monotonic() + 5.0
        drive = vm.drives[0]
        while time.monotonic() < deadline and not drive.fault_log:
            time.sleep(0.01)
        with server.lock:
            faults = list(drive.fault_log)
        assert faults, "no heartbeat fault within 5 s"
        assert faults[0].code == EmcyCode.HEARTBEAT
        # Tripped within the consumer time of the last SYNC-paced cycle (the CNC's last
        # heartbeat came at most 50 ms before it), plus a cycle of detection, on the drive's
        # own clock: the machine kept running its cycles without the SYNC.
        delay_ms = (faults[0].time_ns - server.last_sync_ns) * 1e-6
        assert 0 < delay_ms <= 152, delay_ms
        while time.monotonic() < deadline and drive.state is not State.FAULT:
            time.sleep(0.01)
        assert drive.state is State.FAULT
        assert server.local_cycles > 150
    vm.close()


def test_realtime_cnc_stops_the_axis_when_a_drive_falls_silent(tmp_path: Path) -> None:
    """Real time: the machine stops; the CNC's heartbeat consumer (300 ms) quick-stops the
    axis, and the run ends with an error that names the node; TPDO losses are counted."""
    import threading

    sc = _scenario(extra=("experiments.move.dwell_s=2.0",))
    vm = VirtualMachine(sc)
    server = MachineServer(vm, realtime=True).start()

    def stop_later() -> None:
        # 400 SYNC-paced cycles (the real-time machine also counts its own cycles)
        while vm.drives[0].counters.syncs < 400:
            time.sleep(0.002)
        server.stop()

    stopper = threading.Thread(target=stop_later)
    stopper.start()
    try:
        result = run_cnc_job(sc, tmp_path / "rt-lost", realtime=True, moves=1)
    finally:
        stopper.join(5)
        vm.close()
    s = result.summary
    assert not result.ok and not result.stopped_by_error  # the axis was stopped on purpose
    assert "heartbeat of drive node 1 lost" in s["error"]
    assert s["heartbeats_lost"] == [1]
    # Late from the stop until the consumer's 300 ms run out after the drive's last
    # heartbeat (every 100 ms), which came 0..100 ms before the stop: 200..300 cycles. Where
    # in that window depends on how late the stopping thread saw the 400th SYNC.
    assert s["late_cycles"] >= 190 and s["missing_tpdos"] >= 2 * 190
    assert s["realtime"]["cycles"] == s["cycles"]


def test_realtime_in_process_reports_jitter(tmp_path: Path) -> None:
    sc = _scenario()
    result = run_cnc_job(sc, tmp_path / "rt-in", in_process=True, realtime=True, moves=1)
    rt = result.summary["realtime"]
    assert result.ok
    assert rt["cycles"] == result.summary["cycles"]
    assert 0 <= rt["jitter_median_us"] <= rt["jitter_p99_us"] <= rt["jitter_max_us"]
    # Paced: the run took at least its simulated time on the wall clock.
    assert result.summary["wall_time_s"] >= 0.99 * result.summary["simulated_time_s"]


def test_cli_cnc_in_process_and_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                          ) -> None:
    rc = main(["cnc", "ballscrew", "--in-process", "--moves", "1", "--no-progress",
               "--out", str(tmp_path / "cli"), "--set", "output.rerun=false",
               "--set", "experiments.move.dwell_s=0.05"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "lockstep, machine in this process" in out
    assert (tmp_path / "cli" / "bus.log").stat().st_size > 0
    assert main(["cnc", "pressbrake", "--in-process", "--out", str(tmp_path / "pb"),
                 "--set", "pressbrake.depth_Y1_m=9"]) == 2
    assert "depth_Y1_m = 9" in capsys.readouterr().err
    assert main(["cnc", "ballscrew", "--moves", "0", "--out", str(tmp_path / "m0")]) == 2
    assert "moves = 0" in capsys.readouterr().err


@pytest.mark.parametrize(("override", "named"), [
    ("cnc.node_id=1", "cnc.node_id"),
    ("drive.heartbeat_consumer_ms=40", "drive.heartbeat_consumer_ms"),
    ("cnc.drive_heartbeat_timeout_ms=50", "cnc.drive_heartbeat_timeout_ms"),
    ('drive.tpdo=[["0x6041:16"]]', "drive.tpdo[0][0]"),
    ('drive.tpdo=[["0x6041.0:32", "0x6064.0:32", "0x606C.0:32"]]', "64 bits"),
    ('drive.eds="no-such.eds"', "drive.eds"),
])
def test_bad_cnc_keys_are_named(override: str, named: str) -> None:
    with pytest.raises(ScenarioError, match=named.replace("[", r"\[").replace("]", r"\]")):
        load_scenario("ballscrew", [override])


def test_scenario_mapping_reaches_the_bring_up(tmp_path: Path) -> None:
    """A TPDO mapping from the scenario is what the drive is configured with and sends."""
    sc = _scenario(extra=(
        'drive.tpdo=[["0x6041.0:16", "0x6064.0:32"], ["0x60E4.1:32", "0x606C.0:32"]]',
        "experiments.move.dwell_s=0.05",
    ))
    result = run_cnc_job(sc, tmp_path / "map", in_process=True, moves=1)
    assert result.ok, result.summary["error"]
    # No torque is mapped any more: the CNC never receives one.
    assert np.all(np.isnan(result.signals["torque"]))
    assert np.isfinite(result.signals["velocity"][-1])


def test_scenario_file_with_its_own_eds(tmp_path: Path) -> None:
    """A real drive's description file next to the scenario: relative path, DCF extension."""
    import shutil

    from drivers.od import SERVO_DRIVE_EDS

    shutil.copy(SERVO_DRIVE_EDS, tmp_path / "axis3.dcf")
    channel = f"cnc-job-eds-{time.monotonic_ns()}"
    (tmp_path / "axis.toml").write_text(
        '[machine]\nname = "ballscrew"\ntype = "ballscrew"\nfmu = "ballscrew"\n'
        'disturbances = ["F_load"]\n'
        f'[bus]\nspec = "virtual:{channel}"\n'
        '[[axes]]\nname = "x"\nnode_id = 1\nfirmware_prefix = "fw_"\n'
        'feed_constant_m = 0.020\neds = "axis3.dcf"\n'
        '[axes.ports]\ntorque_output = "torque"\ntheta_m = "theta_m"\nomega_m = "omega_m"\n'
        'x_load = "x_table"\nv_load = "v_table"\na_load = "a_table"\nx_scale = "x_scale"\n'
        '[experiments.move]\ndwell_s = 0.05\n[output]\nrerun = false\n'
    )
    sc = load_machine(str(tmp_path / "axis.toml"))
    assert Path(sc.axes[0].eds) == (tmp_path / "axis3.dcf").resolve()
    result = run_cnc_job(sc, tmp_path / "out", in_process=True, moves=1)
    assert result.ok, result.summary["error"]
    assert result.summary["max_following_error_m"] < 5e-4


def test_cnc_heartbeat_on_the_wire(tmp_path: Path) -> None:
    """The CNC's heartbeat as the drives see it: 0x77F, one byte 0x05 (operational), every
    cnc.heartbeat_ms of simulation time from the first cyclic SYNC; counted in the budget."""
    import can

    sc = _scenario(extra=("experiments.move.dwell_s=0.05", "cnc.heartbeat_ms=40"))
    result = run_cnc_job(sc, tmp_path / "hb", in_process=True, moves=1)
    assert result.ok
    with can.LogReader(str(tmp_path / "hb" / "bus.log")) as reader:
        beats = [(round(m.timestamp * 1e3), bytes(m.data)) for m in reader
                 if m.arbitration_id == 0x77F]
    times = [t for t, _ in beats]
    assert {data for _, data in beats} == {b"\x05"}
    assert np.all(np.diff(times) == 40) and len(times) >= result.summary["cycles"] // 40


def test_real_drive_mode_writes_no_manufacturer_object(tmp_path: Path) -> None:
    """drive.manufacturer_objects = false (a real drive): the bring-up sends CiA 301/402
    objects only — no SDO download to 0x2000 (gains), 0x2200 (scaling) or 0x2300 — and the
    job still brings the drive up, enables it and moves."""
    import can

    from cosim.cnc.bringup import bringup_writes
    from cosim.cnc.drive_config import DriveConfig
    from drivers.cia402 import OperationMode
    from drivers.firmware_api import FirmwareGains

    gains = FirmwareGains(Kp=700.0, Ki=500.0, Ka=0.887, Kt=0.72, torque_limit_Nm=20.0)
    for manufacturer in (True, False):
        config = DriveConfig(node_id=1, mode=OperationMode.CSV, gains=gains,
                             manufacturer_objects=manufacturer)
        indices = {w.index for w in bringup_writes(config)}
        assert (0x2000 in indices and 0x2200 in indices) is manufacturer
        assert 0x6072 in indices and 0x608F in indices and (0x6076 in indices) is manufacturer
    sc = _scenario(extra=("drive.manufacturer_objects=false", "experiments.move.dwell_s=0.05"))
    result = run_cnc_job(sc, tmp_path / "real", in_process=True, moves=1)
    assert result.ok, result.summary["error"]
    with can.LogReader(str(tmp_path / "real" / "bus.log")) as reader:
        sdo_objects = {int.from_bytes(bytes(m.data[1:3]), "little") for m in reader
                       if m.arbitration_id == 0x601}
    assert 0x6060 in sdo_objects and not sdo_objects & {0x2000, 0x2200, 0x2300}
