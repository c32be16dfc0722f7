"""Two processes on a real SocketCAN vcan0: ``cosim machine`` serves, ``cosim cnc`` controls.

* lockstep: the CNC's recorded signals are bit-identical to the in-process run of the same
  scenario (the machine process is paced by the CNC's SYNC, the CNC waits for the TPDOs);
* heartbeat loss: a CNC that dies (SIGKILL) is caught by the real-time machine's heartbeat
  consumer (EMCY 0x8130, the axis stops); a machine that dies is caught by the CNC's.

No timing is asserted: the CI runs these under QEMU without KVM, about 1000× slower. There
(``FEEDDRIVE_VCAN_EMULATED=1``, set by ``.ci/vcan-vm``) the real-time CNC cannot keep a 1 ms
cycle at all, so its test is skipped; the dead-peer cases are covered in lockstep (the CNC's
TPDO time-out) and with the real-time machine's heartbeat consumer.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import numpy as np
import pytest

from cosim.machines import load_machine
from cosim.machines import run_cnc as run_cnc_job
from cosim.signals import read_signals

from .conftest import CosimProcess

#: A short job: one 10 mm move with a short dwell, no Rerun recording.
JOB = ["experiments.move.distance_m=0.01", "experiments.move.dwell_s=0.02",
       "output.rerun=false", "cnc.tpdo_timeout_ms=60000"]
#: Set inside the emulated CI VM.
EMULATED = os.environ.get("FEEDDRIVE_VCAN_EMULATED") == "1"


def _sets(items: list[str]) -> list[str]:
    return [arg for item in items for arg in ("--set", item)]


def _serving(machine: CosimProcess) -> None:
    machine.wait_for_line(lambda line: line.startswith("serving"), timeout_s=240.0)


def test_two_process_lockstep_is_bit_identical(
    quiet_vcan0: str, cosim_process: Callable[..., CosimProcess], tmp_path: Path
) -> None:
    bus = f"socketcan:{quiet_vcan0}"
    machine = cosim_process("machine", "ballscrew", "--bus", bus, "--out",
                            str(tmp_path / "machine"))
    _serving(machine)
    cnc = cosim_process("cnc", "ballscrew", "--bus", bus, "--moves", "1", "--no-progress",
                        "--out", str(tmp_path / "cnc"), *_sets(JOB))
    assert cnc.proc.wait(timeout=600) == 0, cnc.stderr_text()
    assert machine.stop() == 0, machine.stderr_text()

    # The same job with the machine in this process (the lockstep reference).
    sc = load_machine("ballscrew", JOB)
    ref = run_cnc_job(sc, tmp_path / "ref", in_process=True, moves=1)
    saved = read_signals(tmp_path / "cnc")
    remote = {"t_ns": saved.t_ns, **saved.signals}
    assert np.array_equal(remote["t_ns"], ref.t_ns)
    differing = [name for name, values in ref.signals.items()
                 if not np.array_equal(remote[name], values, equal_nan=True)]
    assert differing == []
    assert ref.summary["moves_done"] == 1 and ref.summary["max_following_error_m"] > 1e-7

    cnc_summary = json.loads((tmp_path / "cnc" / "summary.json").read_text())
    machine_summary = json.loads((tmp_path / "machine" / "summary.json").read_text())
    assert cnc_summary["stepping"] == "lockstep over the bus"
    assert machine_summary["cycles"] == cnc_summary["cycles"] == ref.summary["cycles"]
    assert machine_summary["drives"][0]["faults"] == []


def _start_pair(
    channel: str, start: Callable[..., CosimProcess], tmp_path: Path, listen: can.BusABC,
    *, cnc_realtime: bool, machine_realtime: bool = True, cnc_sets: tuple[str, ...] = (),
) -> tuple[CosimProcess, CosimProcess]:
    """A machine and a long CNC job on ``channel``, once the CNC is in its cyclic exchange
    (its heartbeat 0x77F shows)."""
    bus = f"socketcan:{channel}"
    machine = start("machine", "ballscrew", "--bus", bus,
                    *(["--realtime"] if machine_realtime else []), "--out",
                    str(tmp_path / "machine"))
    _serving(machine)
    cnc = start("cnc", "ballscrew", "--bus", bus, *(["--realtime"] if cnc_realtime else []),
                "--duration", "600", "--no-progress", "--out", str(tmp_path / "cnc"),
                *_sets([*JOB, *cnc_sets]))
    _wait_for_frame(listen, lambda m: m.arbitration_id == 0x77F, 240.0)
    return machine, cnc


def test_dead_cnc_faults_the_realtime_machine(
    quiet_vcan0: str, cosim_process: Callable[..., CosimProcess], tmp_path: Path
) -> None:
    """The CNC process dies (SIGKILL, no goodbye); the machine keeps its own clock and its
    drive's heartbeat consumer (0x1016, 150 ms) faults: EMCY 0x8130 naming node 127."""
    with _listener(quiet_vcan0) as listen:
        machine, cnc = _start_pair(quiet_vcan0, cosim_process, tmp_path, listen,
                                   cnc_realtime=False)
        cnc.proc.kill()
        cnc.proc.wait(timeout=30)
        emcy = _wait_for_frame(listen, lambda m: m.arbitration_id == 0x081
                               and bytes(m.data[:2]) == b"\x30\x81", 120.0)
        assert emcy.data[3] == 127  # the lost node, in the manufacturer bytes
    assert machine.stop() == 0, machine.stderr_text()
    summary = json.loads((tmp_path / "machine" / "summary.json").read_text())
    faults = summary["drives"][0]["faults"]
    assert any("heartbeat of node 127" in f for f in faults), faults
    assert summary["drives"][0]["state"] in ("FAULT", "FAULT_REACTION_ACTIVE")
    assert summary["local_cycles"] > 0


def test_dead_machine_stops_the_lockstep_cnc(
    quiet_vcan0: str, cosim_process: Callable[..., CosimProcess], tmp_path: Path
) -> None:
    """The machine process dies; the lockstep CNC's wait for the TPDOs of its SYNC times out
    and the job ends with exit 4 (stopped by an error) naming the silent node, its recording
    kept."""
    with _listener(quiet_vcan0) as listen:
        machine, cnc = _start_pair(quiet_vcan0, cosim_process, tmp_path, listen,
                                   cnc_realtime=False, machine_realtime=False,
                                   cnc_sets=("cnc.tpdo_timeout_ms=3000",))
        for _ in range(20):  # some cycles of the cyclic exchange first
            _wait_for_frame(listen, lambda m: m.arbitration_id == 0x181, 120.0)
    machine.proc.kill()
    machine.proc.wait(timeout=30)
    assert cnc.proc.wait(timeout=120) == 4, cnc.stderr_text()
    summary = json.loads((tmp_path / "cnc" / "summary.json").read_text())
    assert "node(s) 1" in summary["error"] and "TPDO" in summary["error"]
    # 20 TPDO1 frames were seen before the kill: at least 19 whole cycles (the last one may
    # have lost its TPDO2 with the machine)
    assert summary["error_kind"] == "DriveSilentError" and summary["cycles"] >= 19
    assert read_signals(tmp_path / "cnc").t_ns.size == summary["cycles"]


@pytest.mark.skipif(EMULATED, reason="real-time pacing at 1 kHz is meaningless under QEMU "
                    "without KVM (about 1000x slower); tests/test_cnc_job.py covers it "
                    "across threads")
def test_dead_machine_stops_the_realtime_cnc(
    quiet_vcan0: str, cosim_process: Callable[..., CosimProcess], tmp_path: Path
) -> None:
    """Real time: the machine dies; the CNC's heartbeat consumer (300 ms) quick-stops the
    axis and the job ends with exit 1 naming the node; the lost TPDOs are counted."""
    with _listener(quiet_vcan0) as listen:
        machine, cnc = _start_pair(quiet_vcan0, cosim_process, tmp_path, listen,
                                   cnc_realtime=True)
    machine.proc.kill()
    machine.proc.wait(timeout=30)
    assert cnc.proc.wait(timeout=300) == 1, cnc.stderr_text()
    summary = json.loads((tmp_path / "cnc" / "summary.json").read_text())
    assert "heartbeat of drive node 1 lost" in summary["error"]
    assert summary["heartbeats_lost"] == [1]
    assert summary["late_cycles"] > 0


@contextlib.contextmanager
def _listener(channel: str) -> Iterator[can.BusABC]:
    bus = can.Bus(interface="socketcan", channel=channel, ignore_config=True)
    try:
        yield bus
    finally:
        bus.shutdown()


def _wait_for_frame(bus: can.BusABC, accept: Callable[[can.Message], bool],
                    timeout_s: float) -> can.Message:
    """The first frame ``accept`` takes, within ``timeout_s`` (bounded, however busy)."""
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(min(left, 1.0))
        if msg is not None and accept(msg):
            return msg
    raise AssertionError(f"no such frame within {timeout_s} s")
