"""The DCF of each drive after bring-up, and ``cosim cnc --dcf`` bringing a drive up from one.

After every bring-up a run writes ``drives/<axis>.dcf`` (CiA 306: the drive's EDS with a
``ParameterValue`` on every object the bring-up wrote, and ``[DeviceComissioning]``) and
``drives/<axis>.cdcf`` (CiA 302-3: the bring-up's SDO downloads in order), through the same
writer as ``cosim tune``'s gains files (cosim.cnc.dcf). Checked here: canopen reads the DCF
back and every value is the virtual drive's after the bring-up; ``cosim cnc --dcf`` with those
files writes the same SDO downloads and gives the same trace as the planned bring-up; a DCF
of another node, with an object the EDS lacks, a value out of range, a changed read-only
object, another data type, bit rate or device is refused before anything is sent (exit 2).
"""

from __future__ import annotations

import configparser
import json
import shutil
import struct
from pathlib import Path

import can
import canopen
import cantools
import pytest

from cosim.cli import EXIT_OK, EXIT_USAGE, main
from cosim.cnc.bringup import final_values
from cosim.cnc.bringup_outputs import dcf_names
from cosim.cnc.dcf import read_concise_dcf
from cosim.cnc.drive_config import DriveConfig
from cosim.commissioning.session import CommissioningSession
from cosim.errors import DcfError
from cosim.scenario import load_scenario
from drivers.cia402 import OperationMode
from drivers.od import ObjectDictionary

QUIET = ["--set", "output.rerun=false"]


def _cnc(out: Path, machine: str = "ballscrew", *extra: str) -> int:
    return main(["cnc", machine, "--in-process", "--moves", "1", "--no-progress",
                 "--out", str(out), *QUIET, *extra])


def _values_of(dcf: Path) -> dict[tuple[int, int], object]:
    """Every ParameterValue of ``dcf`` as canopen reads it."""
    od = canopen.import_od(str(dcf))
    out: dict[tuple[int, int], object] = {}
    for index in od.indices:
        obj = od[index]
        variables = [obj] if isinstance(obj, canopen.objectdictionary.ODVariable) else \
            [obj[s] for s in obj.subindices]
        out.update({(index, v.subindex): v.value for v in variables if v.value is not None})
    return out


# ----------------------------------------------------------------------------- DCF out


def test_the_dcf_holds_the_drive_as_brought_up(tmp_path: Path) -> None:
    sc = load_scenario("ballscrew", ["output.rerun=false", "output.report=false"])
    session = CommissioningSession(sc, tmp_path, entity="/ballscrew/x", blueprint_images=[],
                                   total_sim_s=1.0, progress=False)
    with session:
        report = session.configure(OperationMode.CST, modes=(OperationMode.CSV,))
        drive = session.machine.drives[0]
        dcf = tmp_path / "drives" / "x.dcf"
        od = canopen.import_od(str(dcf))
        assert (od.node_id, od.bitrate) == (1, 1_000_000)  # [DeviceComissioning]
        values = _values_of(dcf)
        # every object the bring-up wrote, and nothing else, with the drive's value now
        assert set(values) == set(final_values(report.writes))
        for (index, sub), value in values.items():
            assert drive.od.get(index, sub) == value, (hex(index), sub)
        assert values[(0x6060, 0)] == int(OperationMode.CST)
        assert values[(0x1401, 1)] == 0x301 and values[(0x1402, 1)] == 0x401  # both enabled
        assert values[(0x1400, 1)] == 0x80000201  # the CSP RPDO disabled
        assert values[(0x1602, 2)] == 0x60710010 and values[(0x60C2, 2)] == -3
        assert values[(0x2000, 1)] == 700.0  # REAL32 gains as the drive holds them
        # the concise DCF: the bring-up's downloads in their order, little-endian
        od_types = ObjectDictionary.from_eds(session.drive_config(OperationMode.CST)
                                             .eds_path, 1)
        entries = read_concise_dcf((tmp_path / "drives" / "x.cdcf").read_bytes())
        assert [(i, s) for i, s, _ in entries] == [(w.index, w.subindex)
                                                   for w in report.writes]
        for (index, sub, data), w in zip(entries, report.writes, strict=True):
            assert od_types.entry(index, sub).decode(data) == pytest.approx(w.value, rel=1e-7)
        assert entries[0] == (0x1400, 1, struct.pack("<I", 0x80000201))
        # our own object dictionary reads the DCF as an EDS too (a virtual drive can wear it)
        assert ObjectDictionary.from_eds(dcf, 1).get(0x1401, 1) == 0x80000301  # its default
        # a switch to CSV writes no DCF again: the drive's configuration is the bring-up's
        stamp = dcf.stat().st_mtime_ns
        session.enable()
        session.configure(OperationMode.CSV)
        assert dcf.stat().st_mtime_ns == stamp
        assert drive.od.get(0x6060) == int(OperationMode.CSV)
        session.stop()


def test_every_drive_of_a_shipped_run_has_its_dcf(shipped_run) -> None:
    for machine, stems in (("ballscrew", ["x"]), ("xy_table", ["x", "y"]),
                           ("pressbrake", ["y1", "y2"])):
        run = shipped_run(machine)
        sc = load_scenario(machine)
        assert sorted(dcf_names(sc).values()) == stems
        for node, stem in dcf_names(sc).items():
            values = _values_of(run.out_dir / "drives" / f"{stem}.dcf")
            assert canopen.import_od(str(run.out_dir / "drives" / f"{stem}.dcf")).node_id == node
            assert values[(0x1800, 1)] == 0x180 + node
            assert (run.out_dir / "drives" / f"{stem}.cdcf").read_bytes()[4:7] == bytes(
                [0x00, 0x14, 0x01])  # the first download: RPDO1's COB-ID
    # a master and its slave share the axis name: the files say the node
    assert dcf_names(load_scenario("rackpinion")) == {1: "x_node1", 2: "x_node2"}


# ----------------------------------------------------------------------------- DCF in


def test_cnc_with_the_written_dcf_brings_the_drive_up_the_same(tmp_path: Path) -> None:
    planned, from_dcf = tmp_path / "planned", tmp_path / "dcf"
    assert _cnc(planned) == EXIT_OK
    assert _cnc(from_dcf, "ballscrew", "--dcf", str(planned / "drives" / "x.dcf")) == EXIT_OK
    # the same SDO downloads in the same order (the concise DCFs are those downloads), and
    # the same trace, byte for byte, bring-up and cyclic exchange alike
    assert (from_dcf / "drives" / "x.cdcf").read_bytes() == \
        (planned / "drives" / "x.cdcf").read_bytes()
    assert (from_dcf / "bus.log").read_bytes() == (planned / "bus.log").read_bytes()
    events = [e["text"] for e in json.loads((from_dcf / "summary.json").read_text())["events"]]
    assert any(e.startswith("bring-up node 1 from x.dcf: ") for e in events)


def test_cnc_with_the_dcfs_of_a_two_drive_machine(tmp_path: Path) -> None:
    planned, from_dcf = tmp_path / "planned", tmp_path / "dcf"
    assert _cnc(planned, "rackpinion") == EXIT_OK
    assert sorted(p.name for p in (planned / "drives").iterdir()) == [
        "x_node1.cdcf", "x_node1.dcf", "x_node2.cdcf", "x_node2.dcf"]
    assert _cnc(from_dcf, "rackpinion", "--dcf-dir", str(planned / "drives")) == EXIT_OK
    for name in ("x_node1.cdcf", "x_node2.cdcf"):
        assert (from_dcf / "drives" / name).read_bytes() == \
            (planned / "drives" / name).read_bytes()
    assert (from_dcf / "bus.log").read_bytes() == (planned / "bus.log").read_bytes()


def test_the_dcf_of_a_commissioning_takes_cnc_to_its_own_mode(shipped_run, tmp_path: Path
                                                              ) -> None:
    """The ballscrew run's DCF brings the drive up in CST with the CSV RPDO enabled: cosim
    cnc (CSV) writes the DCF, then 0x6060 = 9, and sends RPDO2; its trace decodes."""
    out = tmp_path / "cnc"
    dcf = shipped_run("ballscrew").out_dir / "drives" / "x.dcf"
    assert _cnc(out, "ballscrew", "--dcf", str(dcf)) == EXIT_OK
    entries = read_concise_dcf((out / "drives" / "x.cdcf").read_bytes())
    modes = [data for i, s, data in entries if (i, s) == (0x6060, 0)]
    assert modes == [bytes([10]), bytes([9])]  # the DCF's CST, then the CNC's CSV
    db = cantools.database.load_file(str(out / "bus.dbc"))
    frames = list(can.LogReader(str(out / "bus.log")))
    for frame in frames:
        db.get_message_by_frame_id(frame.arbitration_id).decode(bytes(frame.data),
                                                               allow_excess=False)
    assert sum(f.arbitration_id == 0x301 for f in frames) > 500


# ----------------------------------------------------------------------------- refusals


def _edited(src: Path, dest: Path, changes: dict[str, dict[str, str]]) -> Path:
    """A copy of the DCF ``src`` with ``changes`` (section -> key -> value; a new section is
    added)."""
    parser = configparser.RawConfigParser()
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    parser.read(src, encoding="utf-8")
    for section, keys in changes.items():
        if not parser.has_section(section):
            parser.add_section(section)
        for key, value in keys.items():
            parser.set(section, key, value)
    with dest.open("w", encoding="utf-8") as f:
        parser.write(f)
    return dest


@pytest.fixture(scope="module")
def written_dcf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("dcf-source") / "cnc"
    assert _cnc(out) == EXIT_OK
    return out / "drives" / "x.dcf"


@pytest.mark.parametrize(("changes", "message"), [
    ({"DeviceComissioning": {"NodeID": "2"}},
     "[DeviceComissioning] NodeID = 2, but ballscrew has drives of node 1"),
    ({"2FFF": {"ParameterName": "not ours", "ObjectType": "0x7", "DataType": "0x0007",
               "AccessType": "rw", "DefaultValue": "0", "ParameterValue": "0x5"}},
     "0x2FFF:00 = 5: servo_drive.eds has no such object"),
    ({"1601sub0": {"ParameterValue": "9"}},
     "0x1601:00 (Number of mapped application objects) = 9 is refused by servo_drive.eds"),
    ({"6060": {"ParameterValue": "0x63"}},
     ("0x6060 modes of operation = 99 in bad.dcf: not among the drive's modes in "
      "servo_drive.eds (0x6502 = 0x00000380: CSP, CSV, CST)")),
    ({"1000": {"ParameterValue": "0x12345678"}},
     "0x1000:00 (Device type) = 305419896, but it is ro in servo_drive.eds"),
    ({"6065": {"DataType": "0x0004"}},
     "0x6065:00 (Following error window) has DataType 0x0004 in the DCF, UNSIGNED32"),
    ({"DeviceComissioning": {"Baudrate": "500"}},
     "[DeviceComissioning] Baudrate = 500 kbit/s, the bus runs at 1000 kbit/s"),
    ({"DeviceInfo": {"ProductNumber": "0x99"}},
     "[DeviceInfo] ProductNumber = 0x99, the drive's EDS servo_drive.eds has 0x00000402"),
], ids=["node", "unknown-object", "out-of-range", "bad-mode", "read-only", "data-type",
        "bit-rate", "device"])
def test_a_dcf_that_does_not_fit_is_refused_before_anything_is_sent(
        written_dcf: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        changes: dict[str, dict[str, str]], message: str) -> None:
    bad = _edited(written_dcf, tmp_path / "bad.dcf", changes)
    out = tmp_path / "out"
    assert _cnc(out, "ballscrew", "--dcf", str(bad)) == EXIT_USAGE
    err = capsys.readouterr().err
    assert message in err and "bad.dcf" in err, err
    assert not out.exists()  # refused before the run folder holds anything


def test_dcf_refusals_of_the_configuration_and_the_command_line(written_dcf: Path,
                                                                tmp_path: Path, capsys) -> None:
    other = _edited(written_dcf, tmp_path / "node2.dcf", {"DeviceComissioning": {"NodeID": "2"}})
    with pytest.raises(DcfError, match=r"node2\.dcf: \[DeviceComissioning\] NodeID = 2, not "
                       r"the node of this drive \(1\)"):
        DriveConfig(node_id=1, dcf=other)
    with pytest.raises(DcfError, match="rpdo, tpdo and keep_mapping must be unset"):
        DriveConfig(node_id=1, dcf=written_dcf, keep_mapping=True)
    copy = shutil.copy(written_dcf, tmp_path / "again.dcf")
    assert _cnc(tmp_path / "o", "ballscrew", "--dcf", str(written_dcf), "--dcf", str(copy)
                ) == EXIT_USAGE
    assert "node 1 has a DCF already" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _cnc(tmp_path / "o", "ballscrew", "--dcf-dir", str(empty)) == EXIT_USAGE
    assert "no *.dcf file there" in capsys.readouterr().err
    assert _cnc(tmp_path / "o", "ballscrew", "--dcf", str(tmp_path / "none.dcf")) == EXIT_USAGE
    assert "none.dcf: no such file" in capsys.readouterr().err
    # the layout the DCF gives: RPDO2 (CSV) at its COB-ID, TPDO1 and TPDO2
    config = DriveConfig(node_id=1, dcf=written_dcf, feed_constant_m_per_rev=0.02,
                         rated_torque_Nm=5.0, scale_resolution_m=1e-7)
    assert (config.rpdo_numbers, config.rpdo_cob_ids, config.tpdo_numbers) == (
        (2,), (0x301,), (1, 2))
    assert config.run_modes == (OperationMode.CSV,)


def test_the_drives_folder_is_the_tools_own(tmp_path: Path) -> None:
    """A run folder's ``drives/`` holds DCFs only: anything else there is not cosim's, so an
    earlier run holding it is not replaced (cosim.run_folder)."""
    from cosim.run_folder import foreign_entries

    (tmp_path / "drives").mkdir()
    (tmp_path / "drives" / "x.dcf").write_text("")
    (tmp_path / "drives" / "x.cdcf").write_bytes(b"")
    (tmp_path / "bus.dbc").write_text("")
    assert foreign_entries(tmp_path, {}) == []
    (tmp_path / "drives" / "notes.txt").write_text("mine")
    assert foreign_entries(tmp_path, {}) == ["drives/notes.txt"]
