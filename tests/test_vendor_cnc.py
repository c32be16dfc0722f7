"""Our CNC commissions virtual twins of real vendor drives (``tests/data/eds``): the virtual
drive wears the vendor's EDS (its object dictionary, modes, PDOs, access rights and limits),
and ``cosim cnc`` brings it up as it would the real one (``manufacturer_objects = false``:
only what the EDS has), then moves the ballscrew axis in CSV, CSP or interpolated position.

The following error must stay within the ballscrew's bounds (docs/physics.md §1: below
50 µm during the default 50 mm move at 0.25 m/s, the end within 5 µm). A drive whose EDS has
no cyclic synchronous mode is moved in interpolated position; one with neither is refused
before the bus is touched, naming the modes it has.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from cosim.cli import main

EDS = Path(__file__).resolve().parent / "data" / "eds"
YIYOU = EDS / "yiyou_EuServo_V1.4.dcfgen.eds"
TECHNOSOFT = EDS / "technosoft_iPOS.eds"
FAULHABER = EDS / "faulhaber_MCDC_605.3150.68-B-EK-2-60.eds"


def _sets(eds: Path) -> list[str]:
    channel = f"vendor-{time.monotonic_ns()}"
    return [
        "--set", f'bus.spec="virtual:{channel}"',
        "--set", f'axes.0.eds="{eds}"',
        "--set", "drive.manufacturer_objects=false",
        "--set", "output.rerun=false",
        "--set", "experiments.move.dwell_s=0.1",
        # the vendor drives map no linear scale (0x60E4): the loop closes on the motor
        "--set", 'experiments.move.position_feedback="motor"',
    ]


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_cnc_commissions_a_twin_of_the_yiyou_drive(tmp_path: Path) -> None:
    out = tmp_path / "yiyou"
    rc = main(["cnc", "ballscrew", "--in-process", "--moves", "2", "--no-progress",
               "--out", str(out), *_sets(YIYOU)])
    summary = json.loads((out / "summary.json").read_text())
    assert rc == 0, summary["error"]
    assert summary["moves_done"] >= 2
    assert 0 < summary["max_following_error_m"] < 50e-6, summary["max_following_error_m"]
    assert abs(summary["final_position_error_m"]) < 5e-6
    # The identity as read; this EDS has no serial number 0x1018:04 (reported, not fatal)
    assert set(summary["identity"]["1"]) == {"vendor_id", "product_code", "revision",
                                             "serial_number"}
    assert summary["identity"]["1"]["serial_number"] is None
    # Only what the vendor's EDS has was written: no 0x6076 (a real drive's torque base) and
    # none of our virtual drive's manufacturer objects.
    import can

    with can.LogReader(str(out / "bus.log")) as reader:
        downloads = {int.from_bytes(bytes(m.data[1:3]), "little") for m in reader
                     if m.arbitration_id == 0x601 and m.data[0] & 0xE0 == 0x20}  # initiate
    assert 0x6060 in downloads
    assert not downloads & {0x6076, 0x2000, 0x2200, 0x2300}


@pytest.mark.parametrize(("eds", "mode", "shown"), [
    (YIYOU, "CSP", "CSP moves"),
    (YIYOU, "IP", "IP moves"),
    # profile position, profile velocity, homing and interpolated position only: "auto"
    # takes interpolated position
    (TECHNOSOFT, "auto", "IP moves"),
], ids=["yiyou-csp", "yiyou-ip", "technosoft-auto"])
@pytest.mark.filterwarnings("ignore::UserWarning")
def test_cnc_moves_a_twin_in_a_position_mode(eds: Path, mode: str, shown: str,
                                             tmp_path: Path) -> None:
    """The drive closes the position loop (its Kv_pos 30 1/s) with its own velocity
    feed-forward; the CNC sends the interpolated demand one cycle ahead."""
    out = tmp_path / "out"
    rc = main(["cnc", "ballscrew", "--in-process", "--moves", "2", "--no-progress",
               "--out", str(out), *_sets(eds), "--set", f'cnc.mode="{mode}"',
               "--set", "drive.position_feedforward=1.0"])
    summary = json.loads((out / "summary.json").read_text())
    assert rc == 0, summary["error"]
    assert any(shown in e["text"] for e in summary["events"]), summary["events"]
    assert summary["moves_done"] >= 2
    assert 0 < summary["max_following_error_m"] < 50e-6, summary["max_following_error_m"]
    assert abs(summary["final_position_error_m"]) < 5e-6


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_twin_without_feed_forward_faults_on_its_following_error(tmp_path: Path) -> None:
    """Without its velocity feed-forward the drive lags v / Kv_pos = 8.3 mm at 0.25 m/s:
    its following-error watch (0x6065, written from drive.following_error_window_m) faults
    the axis, and the job reports it."""
    out = tmp_path / "out"
    rc = main(["cnc", "ballscrew", "--in-process", "--moves", "1", "--no-progress",
               "--out", str(out), *_sets(TECHNOSOFT)])
    summary = json.loads((out / "summary.json").read_text())
    assert rc == 1
    assert "0x8611" in summary["error"]


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_drive_without_a_mode_the_cnc_runs_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    rc = main(["cnc", "ballscrew", "--in-process", "--no-progress", "--out", str(out),
               *_sets(FAULHABER)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert FAULHABER.name in err and "PROFILE_POSITION" in err
    assert "CSV, CSP, IP" in err
    assert not (out / "summary.json").exists()


@pytest.mark.parametrize(("mode", "said"), [
    ("CST", "CST needs the velocity loop in the CNC"),
    ("IP", "servo_drive.eds) offers CSP, CSV, CST"),
    ("PP", "must be 'auto' or one of"),
])
def test_a_mode_the_job_cannot_run_is_refused_before_the_bus(
        mode: str, said: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    rc = main(["cnc", "ballscrew", "--in-process", "--no-progress", "--out", str(out),
               "--set", f'cnc.mode="{mode}"'])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert f"cnc.mode = '{mode}'" in err and said in err, err
