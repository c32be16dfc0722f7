"""Every frame of a run's bus trace decodes with the DBC the run writes beside it.

``cosim run`` and ``cosim cnc`` write ``bus.dbc`` beside ``bus.log`` (cosim.cnc.bringup_outputs):
the DBC of the drives as brought up. Since every cyclic mode of the run has an RPDO of its
own (the ballscrew's mechanics FRF in CST on RPDO3, the rest in CSV on RPDO2), a mode switch
changes no frame layout, and one DBC decodes the whole trace. Checked here with cantools' own
decoder on the shipped runs (ballscrew, the two-drive X-Y table and press brake, shared with
the other tests of the session), once through ``python -m cantools decode`` on the file, on a
``cosim cnc`` run, on BLF and ASC traces, on EMCY and segmented SDO frames, and on a drive
with too few RPDOs for its run's modes (a trace and a DBC per mapping phase).

"Decodes" is strict: the frame's length is the message's (cantools'
``Database.decode_message`` ignores extra bytes, so ``Message.decode`` is called with
``allow_excess=False``). The decoded TPDO values are what the CNC received: the run's
recorded statusword, motor position, scale position, velocity and torque of every axis
(``recording.rrd``, sampled one bus cycle after the TPDOs' SYNC).
"""

from __future__ import annotations

import collections
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import can
import cantools
import pytest

from cosim.cli import EXIT_OK, main
from cosim.commissioning.session import CommissioningSession
from cosim.errors import CommissioningError
from cosim.rerun_read import read_recording
from cosim.scenario import load_scenario
from cosim.signals import read_signals
from drivers.cia402 import OperationMode

pytestmark = pytest.mark.slow

CYCLE_NS = 1_000_000
#: The machines whose shipped ``cosim run`` is decoded: (machine, axis entity by node ID).
SHIPPED = {
    "ballscrew": {1: "/ballscrew/x"},
    "xy_table": {1: "/xy_table/x", 2: "/xy_table/y"},
    "pressbrake": {1: "/pressbrake/y1", 2: "/pressbrake/y2"},
}
#: The recorded signal of each TPDO signal the CNC reads (entity suffix), and whether the
#: DBC's scaling is the CNC's to the bit (the torque is ‰ × rated/1000 in the DBC and
#: ‰ / (1000/rated) in the CNC: one ulp apart).
RECORDED = {
    "Statusword": ("statusword", True),
    "Position_actual_value": ("position_motor", True),
    "Additional_position_actual_value_1": ("position", True),
    "Velocity_actual_value": ("velocity", True),
    "Torque_actual_value": ("torque", False),
}
QUIET = ["output.rerun=false", "output.report=false"]
#: The ballscrew commissioning shortened (one 1 s chirp per FRF), still CST then CSV.
SHORT_BALLSCREW = ["experiments.mechanics.duration_s=1", "experiments.mechanics.repeats=1",
                   "experiments.velocity_loop.duration_s=1",
                   "experiments.velocity_loop.repeats=1"]


def strict_decode(db: cantools.database.can.Database, frame: can.Message) -> dict[str, Any]:
    """The frame decoded by its message in ``db`` (scaled, choices as numbers), refused when
    its length is not the message's."""
    message = db.get_message_by_frame_id(frame.arbitration_id)
    return message.decode(bytes(frame.data), decode_choices=False, allow_excess=False)


def decode_all(dbc: Path, trace: Path) -> tuple[int, list[str], collections.Counter[str]]:
    """(frames, failures, frames per message name) of ``trace`` decoded with ``dbc``."""
    db = cantools.database.load_file(str(dbc))
    failures: list[str] = []
    names: collections.Counter[str] = collections.Counter()
    n = 0
    for frame in can.LogReader(str(trace)):
        n += 1
        try:
            strict_decode(db, frame)
        except (KeyError, cantools.database.DecodeError) as err:
            failures.append(f"{frame.arbitration_id:03X}#{bytes(frame.data).hex()}: {err}")
        else:
            names[db.get_message_by_frame_id(frame.arbitration_id).name] += 1
    return n, failures, names


def tpdo_values(dbc: Path, trace: Path) -> dict[int, dict[int, dict[str, float]]]:
    """node -> SYNC time in µs -> TPDO signal -> scaled value, from the trace."""
    db = cantools.database.load_file(str(dbc))
    tpdo = {m.frame_id: int(m.name.rsplit("node", 1)[1]) for m in db.messages
            if m.name.startswith("TPDO")}
    out: dict[int, dict[int, dict[str, float]]] = collections.defaultdict(dict)
    for frame in can.LogReader(str(trace)):
        node = tpdo.get(frame.arbitration_id)
        if node is not None:
            out[node].setdefault(round(frame.timestamp * 1e6), {}).update(
                strict_decode(db, frame))
    return out


def check_against_recording(out: Path, entities: dict[int, str]) -> int:
    """Every recorded sample of every axis equals the values the trace's TPDOs decode to
    with the run's DBC, one cycle before it. Returns the samples compared."""
    decoded = tpdo_values(out / "bus.dbc", out / "bus.log")
    compared = 0
    for node, entity in entities.items():
        series = read_recording(out / "recording.rrd", f"{entity}/**")
        for signal, (suffix, exact) in RECORDED.items():
            if f"{entity}/{suffix}" not in series or not any(
                    signal in frame for frame in decoded[node].values()):
                continue  # not recorded, or no TPDO of this drive maps it
            t_ns, values = series[f"{entity}/{suffix}"]
            seen = 0
            for t, recorded in zip(t_ns, values, strict=True):
                frame = decoded[node].get((int(t) - CYCLE_NS) // 1000)
                if frame is None:  # no TPDO that cycle (the first, or while configuring)
                    continue
                if exact:
                    assert frame[signal] == recorded, (entity, signal, t)
                else:
                    assert frame[signal] == pytest.approx(recorded, rel=1e-12, abs=1e-15)
                seen += 1
            if signal in ("Statusword", "Position_actual_value"):  # every drive sends them
                assert seen > 0.99 * len(t_ns), (entity, signal, seen, len(t_ns))
            compared += seen
    return compared


# ----------------------------------------------------------------------------- shipped runs


@pytest.mark.parametrize("machine", list(SHIPPED))
def test_every_frame_of_a_shipped_run_decodes_with_its_dbc(shipped_run, machine: str) -> None:
    run = shipped_run(machine)
    out = run.out_dir
    assert (out / "bus.dbc").is_file()
    n, failures, names = decode_all(out / "bus.dbc", out / "bus.log")
    assert failures == [] and n == run.summary["bus"]["frames"] == sum(names.values())
    for node in SHIPPED[machine]:
        assert names[f"TPDO1_node{node}"] > 1000 and names[f"Heartbeat_node{node}"] > 10
        assert names[f"SDO_request_node{node}"] == names[f"SDO_response_node{node}"] > 50
    if machine in ("ballscrew", "xy_table"):  # CST (RPDO3) then CSV (RPDO2), one DBC
        for node in SHIPPED[machine]:
            assert names[f"RPDO3_node{node}"] > 1000 and names[f"RPDO2_node{node}"] > 1000
            assert names[f"RPDO1_node{node}"] == 0
    else:  # the bending cycle in CSP: RPDO1
        assert names["RPDO1_node1"] == names["RPDO1_node2"] > 1000


@pytest.mark.parametrize("machine", list(SHIPPED))
def test_decoded_tpdos_are_what_the_cnc_recorded(shipped_run, machine: str) -> None:
    run = shipped_run(machine)
    assert check_against_recording(run.out_dir, SHIPPED[machine]) > 10_000


def test_cosim_dbc_of_the_machine_is_the_runs_dbc(shipped_run, tmp_path: Path, capsys
                                                  ) -> None:
    """``cosim dbc ballscrew`` (the modes of its run, offline) decodes the run's trace: the
    same messages as the run's ``bus.dbc``; ``--mode CSV`` has only the CSV RPDO."""
    run = shipped_run("ballscrew")
    out = tmp_path / "b.dbc"
    assert main(["dbc", "ballscrew", "--out", str(out)]) == EXIT_OK
    assert "(CSV, CST)" in capsys.readouterr().out
    ours = cantools.database.load_file(str(out))
    runs = cantools.database.load_file(str(run.out_dir / "bus.dbc"))
    assert ours.as_dbc_string() == runs.as_dbc_string()
    assert decode_all(out, run.out_dir / "bus.log")[1] == []
    assert main(["dbc", "ballscrew", "--out", str(out), "--mode", "CSV"]) == EXIT_OK
    rpdos = [m.name for m in cantools.database.load_file(str(out)).messages
             if m.name.startswith("RPDO")]
    assert rpdos == ["RPDO2_node1"]


def test_cantools_command_line_decodes_every_line(shipped_run) -> None:
    """``python -m cantools decode --single-line bus.dbc < bus.log``: one decoded message
    per line, no unknown frame, no wrong size."""
    out = shipped_run("ballscrew").out_dir
    with (out / "bus.log").open("rb") as trace:
        done = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line",
                               str(out / "bus.dbc")], stdin=trace, capture_output=True,
                              check=True, timeout=300)
    lines = done.stdout.decode().splitlines()
    assert len(lines) == sum(1 for _ in can.LogReader(str(out / "bus.log")))
    names = {m.name for m in cantools.database.load_file(str(out / "bus.dbc")).messages}
    pattern = re.compile(r" :: (\w+)\(")
    bad = [line for line in lines if not ((m := pattern.search(line)) and m.group(1) in names)]
    assert bad == []
    assert sum("RPDO3_node1(" in line for line in lines) > 1000  # the CST frames of 4 bytes


# ----------------------------------------------------------------------------- cosim cnc


def test_cnc_run_writes_the_dbc_of_its_trace(tmp_path: Path) -> None:
    out = tmp_path / "cnc"
    assert main(["cnc", "ballscrew", "--in-process", "--moves", "2", "--no-progress",
                 "--out", str(out), "--set", "output.rerun=false"]) == EXIT_OK
    n, failures, names = decode_all(out / "bus.dbc", out / "bus.log")
    assert failures == [] and names["RPDO2_node1"] > 1000 and n == sum(names.values())
    # the TPDO values are the CNC's signals (signals.arrow: one cycle after their SYNC)
    data = read_signals(out)
    decoded = tpdo_values(out / "bus.dbc", out / "bus.log")[1]
    compared = 0
    for t, sw, x in zip(data.t_ns, data.signals["statusword"], data.signals["position_motor"],
                        strict=True):
        frame = decoded.get((int(t) - CYCLE_NS) // 1000)
        if frame is not None:
            assert (frame["Statusword"], frame["Position_actual_value"]) == (sw, x)
            compared += 1
    assert compared > 0.99 * len(data.t_ns)


# ----------------------------------------------------------------------------- formats


@pytest.mark.parametrize("suffix", [".blf", ".asc"])
def test_blf_and_asc_traces_decode_with_their_dbc(tmp_path: Path, suffix: str) -> None:
    """A shortened ballscrew run (CST, then CSV) traced by python-can's BLF / ASC writer:
    read back by python-can, every frame decodes with the DBC written beside it."""
    out = tmp_path / "run"
    code = main(["run", "ballscrew", "--out", str(out), "--no-progress",
                 "--trace", f"trace{suffix}", *(f"--set={s}" for s in SHORT_BALLSCREW + QUIET)])
    assert code in (0, 1)  # shortened chirps may miss the model criteria; the trace is whole
    assert not (out / "bus.log").exists() and (out / "trace.dbc").is_file()
    n, failures, names = decode_all(out / "trace.dbc", out / f"trace{suffix}")
    assert failures == [] and n > 4000
    assert names["RPDO3_node1"] > 900 and names["RPDO2_node1"] > 900


# ----------------------------------------------------------------------------- EMCY, SDO


def test_emcy_and_segmented_sdo_frames_decode(tmp_path: Path) -> None:
    """A segmented SDO upload (0x1008, the device name: more than 4 bytes) and a drive fault
    (a CSV target beyond 0x6080, 3000 rpm: EMCY 0x6320) in a session's trace, decoded with
    its DBC."""
    from cosim.cnc.bringup import read_sdo

    sc = load_scenario("ballscrew", QUIET)
    session = CommissioningSession(sc, tmp_path, entity="/ballscrew/x", blueprint_images=[],
                                   total_sim_s=1.0, progress=False)
    with session:
        session.configure(OperationMode.CSV)
        session.enable()
        session.run(10, lambda t_ns, a: 0.0)
        with session.machine.drives[0].serving():
            name = read_sdo(session.cnc_bus, 1, 0x1008, 0)
        assert isinstance(name, str) and len(name) > 4
        with pytest.raises(CommissioningError, match="0x6320"):
            session.run(50, lambda t_ns, a: 1.5)  # 4500 rpm, over 0x6080: 3000 rpm
        session.stop()
    db = cantools.database.load_file(str(tmp_path / "bus.dbc"))
    frames = list(can.LogReader(str(tmp_path / "bus.log")))
    decoded = [(db.get_message_by_frame_id(f.arbitration_id).name, strict_decode(db, f))
               for f in frames]  # every frame
    emcy = [d for n, d in decoded if n == "EMCY_node1"]
    assert emcy and emcy[0]["Error_code"] == 0x6320 and emcy[0]["Error_register"] & 1
    # the upload: initiate (ccs 2) -> segmented response (scs 2, e = 0, size), segments
    sdo = [(n, d) for n, d in decoded if n.startswith("SDO_") and
           (d.get("Index") == 0x1008 or "Segment_data" in d)]
    assert sdo[0][1]["Command_specifier"] == 2 and sdo[0][1]["Index"] == 0x1008
    assert sdo[1][1]["Expedited"] == 0 and sdo[1][1]["Data"] == len(name)
    segments = [d for n, d in sdo if n == "SDO_response_node1" and "Segment_data" in d]
    assert [d["Toggle"] for d in segments] == [k % 2 for k in range(len(segments))]
    assert segments[-1]["Last_segment"] == 1
    text = b"".join(d["Segment_data"].to_bytes(7, "little")[:7 - d["Segment_unused_bytes"]]
                    for d in segments)
    assert text.decode("latin-1") == name


# ----------------------------------------------------------------------------- phases


def test_a_drive_with_too_few_rpdos_writes_a_trace_and_dbc_per_mapping_phase(
        tmp_path: Path) -> None:
    """A drive with one RPDO cannot have CST's and CSV's at once: the switch to CSV re-maps
    RPDO1 (a full bring-up), and the trace goes on in ``bus.phase2.log`` with its own DBC.
    Each file decodes with its own DBC only: the same COB-ID carries 4 bytes in one and 6
    in the other."""
    from test_bringup_plan import EdsText

    eds = EdsText().drop("1401", "1402", "1403", "1601", "1602", "1603")
    path = eds.set("DeviceInfo", NrOfRXPDO="1").write(tmp_path / "one_rpdo.eds")
    sc = load_scenario("ballscrew", [*QUIET, f'drive.eds="{path}"',
                                     'machine.firmware_path="python"'])
    out = tmp_path / "run"
    session = CommissioningSession(sc, out, entity="/ballscrew/x", blueprint_images=[],
                                   total_sim_s=1.0, progress=False)
    with session:
        session.configure(OperationMode.CST, modes=(OperationMode.CSV,))
        session.enable()
        session.run(30, lambda t_ns, a: 0.05)
        session.configure(OperationMode.CSV)
        session.enable()
        session.run(30, lambda t_ns, a: 0.001)
        session.stop()
        events = list(session.events.text)
    assert any("switching to it re-maps" in e for e in events)
    assert any("bus.phase2.log" in e for e in events)
    phases = [("bus.log", "bus.dbc", 4), ("bus.phase2.log", "bus.phase2.dbc", 6)]
    for trace, dbc, size in phases:
        _, failures, names = decode_all(out / dbc, out / trace)
        assert failures == [] and names["RPDO1_node1"] >= 30, (trace, names)
        assert cantools.database.load_file(str(out / dbc)).get_message_by_frame_id(
            0x201).length == size
    assert decode_all(out / "bus.dbc", out / "bus.phase2.log")[1]  # not the other's DBC
    # together the phases are the whole traffic: one SYNC per cycle run
    syncs = sum(sum(1 for f in can.LogReader(str(out / t)) if f.arbitration_id == 0x080)
                for t, _, _ in phases)
    assert syncs >= 60


def test_the_rpdo_messages_say_which_modes_they_carry(shipped_run) -> None:
    db = cantools.database.load_file(str(shipped_run("ballscrew").out_dir / "bus.dbc"))
    comments = {m.name: m.comment for m in db.messages if m.name.startswith("RPDO")}
    assert comments == {"RPDO2_node1": "CSV setpoints (sent in CSV)",
                        "RPDO3_node1": "CST setpoints (sent in CST)"}
    torque = db.get_message_by_name("RPDO3_node1").get_signal_by_name("Target_torque")
    assert (torque.scale, torque.unit) == (pytest.approx(5.0 / 1000), "N m")  # 5 N m rated
