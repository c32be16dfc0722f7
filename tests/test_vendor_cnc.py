"""Our CNC commissions virtual twins of real vendor drives (``tests/data/eds``): the virtual
drive wears the vendor's EDS (its object dictionary, modes, PDOs, access rights and limits),
and ``cosim cnc`` brings it up as it would the real one (``manufacturer_objects = false``:
only what the EDS has), then moves the ballscrew axis in CSV.

The following error must stay within the ballscrew's bounds (docs/physics.md §1: below
50 µm during the default 50 mm move at 0.25 m/s, the end within 5 µm). A drive whose EDS has
no cyclic synchronous mode is refused before the bus is touched, naming the modes it has.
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
    # Only what the vendor's EDS has was written: no 0x6076 (a real drive's torque base) and
    # none of our virtual drive's manufacturer objects.
    import can

    with can.LogReader(str(out / "bus.log")) as reader:
        downloads = {int.from_bytes(bytes(m.data[1:3]), "little") for m in reader
                     if m.arbitration_id == 0x601 and m.data[0] & 0xE0 == 0x20}  # initiate
    assert 0x6060 in downloads
    assert not downloads & {0x6076, 0x2000, 0x2200, 0x2300}


@pytest.mark.parametrize("eds", [TECHNOSOFT, FAULHABER], ids=["technosoft", "faulhaber"])
@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_drive_without_a_cyclic_synchronous_mode_is_refused(
        eds: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    rc = main(["cnc", "ballscrew", "--in-process", "--no-progress", "--out", str(out),
               *_sets(eds)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert eds.name in err and "CSV" in err and "PROFILE_POSITION" in err
