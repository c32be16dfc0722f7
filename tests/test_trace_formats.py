"""The bus trace in each of python-can's formats (``output.trace`` / ``cosim run --trace``).

Each run writes its trace through the session (the format picked by the extension) and, from
the same sniffer, a candump ``.log`` reference; both are read back with ``can.LogReader`` and
must hold the same frames, with timestamps in simulation seconds.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import can
import numpy as np
import pytest

from cosim.cli import EXIT_USAGE, _with_trace, main
from cosim.commissioning.session import CommissioningSession
from cosim.errors import ScenarioError
from cosim.scenario import load_scenario
from drivers.cia402 import OperationMode

QUIET = ["output.rerun=false", "output.report=false"]
CYCLES = 200
#: File signature of each format, to show the right python-can writer was used.
SIGNATURE = {
    ".log": b"(0.000000) ",  # candump -L: "(timestamp) channel id#data"
    ".asc": b"date ",  # Vector ASCII header
    ".blf": b"LOGG",  # Vector BLF file header
    ".csv": b"timestamp,arbitration_id",
    ".trc": b";$FILEVERSION",
}


@dataclasses.dataclass
class TraceRun:
    trace: Path
    reference: Path
    count: int  # frames the sniffer saw
    sim_s: float  # simulation time at the end


def _run(out: Path, suffix: str | None) -> TraceRun:
    overrides = QUIET + ([f'output.trace="bus{suffix}"'] if suffix else [])
    sc = load_scenario("ballscrew", overrides)
    session = CommissioningSession(sc, out, entity="/ballscrew/x", blueprint_images=[],
                                   total_sim_s=1.0, progress=False)
    reference = can.Logger(str(out / "reference.log"))
    session.bus_trace.listeners.append(reference)  # the same frames, as candump .log
    try:
        with session:
            session.configure(OperationMode.CSV)
            session.enable()
            session.run(CYCLES, lambda t_ns, a: 0.02)  # 20 mm/s
            sim_s = session.master.clock.time_ns * 1e-9
            count = session.bus_trace.count
    finally:
        reference.stop()
    return TraceRun(out / sc.output.trace, out / "reference.log", count, sim_s)


@pytest.mark.parametrize("suffix", [None, ".asc", ".blf", ".csv", ".trc"])
def test_trace_format_reads_back_equal_to_the_log(tmp_path: Path, suffix: str | None) -> None:
    run = _run(tmp_path, suffix)
    assert run.trace.name == f"bus{suffix or '.log'}"  # default: bus.log
    assert run.trace.read_bytes().startswith(SIGNATURE[suffix or ".log"])
    if suffix is None:  # the .log writer writes what python-can's does, byte for byte
        assert run.trace.read_bytes() == run.reference.read_bytes()
    frames = list(can.LogReader(str(run.trace)))
    ref = list(can.LogReader(str(run.reference)))
    assert len(frames) == len(ref) == run.count
    assert run.count > 3 * CYCLES  # SYNC, RPDO, 2 TPDOs per cycle, plus the bring-up
    for got, want in zip(frames, ref, strict=True):
        assert (got.arbitration_id, got.dlc, bytes(got.data), got.is_extended_id) == (
            want.arbitration_id, want.dlc, bytes(want.data), want.is_extended_id)
        # simulation time: .log keeps µs, every format at least that
        assert got.timestamp == pytest.approx(want.timestamp, abs=1.5e-6)
    # simulation seconds, not wall clock: the SYNCs are 1 ms apart up to the run's end
    sync_t = np.array([f.timestamp for f in frames if f.arbitration_id == 0x080])
    assert np.allclose(np.diff(sync_t), 1e-3, atol=2e-6)
    assert sync_t[-1] == pytest.approx(run.sim_s, abs=1.5e-3)
    # a few frames by content: the first is the bring-up's NMT "enter pre-operational"
    # (0x80) to node 1 at t = 0; the last TPDO2 carries the drive's velocity ≈ 20 mm/s
    assert (frames[0].arbitration_id, bytes(frames[0].data)) == (0x000, b"\x80\x01")
    assert frames[0].timestamp == 0.0
    last = next(f for f in reversed(frames) if f.arbitration_id == 0x281)
    v_inc_s = int.from_bytes(last.data[:4], "little", signed=True)
    assert v_inc_s * 0.020 / (1 << 20) == pytest.approx(0.02, rel=0.02)


def test_cli_run_with_trace_writes_that_format(tmp_path: Path) -> None:
    """``cosim run --trace run.blf``: the whole commissioning's traffic in BLF (≈ 6 s)."""
    import json

    out = tmp_path / "out"
    code = main(["run", "ballscrew", "--out", str(out), "--trace", "run.blf", "--no-progress",
                 "--set", "output.rerun=false", "--set", "output.report=false"])
    assert code in (0, 1)  # the trace is written whatever the checks say
    assert not (out / "bus.log").exists()
    assert (out / "run.blf").read_bytes()[:4] == b"LOGG"
    summary = json.loads((out / "summary.json").read_text())
    frames = list(can.LogReader(str(out / "run.blf")))
    assert len(frames) == summary["bus"]["frames"]
    syncs = [f.timestamp for f in frames if f.arbitration_id == 0x080]
    assert abs(len(syncs) - summary["simulated_time_s"] * 1000) <= 2  # one per 1 ms cycle


def test_unknown_trace_extension_is_refused_before_any_simulation(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o"
    assert main(["run", "ballscrew", "--out", str(out), "--trace", "bus.mf4"]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "'bus.mf4'" in err and ".blf" in err
    assert not out.exists()
    with pytest.raises(ScenarioError, match="output.trace = 'bus'"):
        load_scenario("ballscrew", ['output.trace="bus"'])


def test_cli_trace_option_sets_the_scenario(tmp_path: Path) -> None:
    sc = load_scenario("ballscrew", ["output.bus_log=false"])
    bare = _with_trace(sc, "can.asc")
    assert (bare.output.trace, bare.output.bus_log) == ("can.asc", True)  # in the out folder
    nested = _with_trace(sc, str(tmp_path / "traces" / "run.blf"))
    assert nested.output.trace == str(tmp_path / "traces" / "run.blf")
    assert Path(nested.output.trace).is_absolute()
    assert sc.output.trace == "bus.log"  # the loaded scenario is not changed
