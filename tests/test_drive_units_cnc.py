"""The CNC takes its units from the drive (the factor group 0x608F, 0x6091, 0x6092, 0x6076
read at bring-up, :attr:`cosim.cnc.bringup.BringUpReport.units`), not from the machine file.

The variant of our shipped EDS used here has 0x6092 feed constant = 1000/1 (and no 0x6091:
gear 1): one motor revolution is 1000 position units, so positions are in 1/1000 rev and
velocities in 1/1000 rev/s (0.06 rpm per unit: an "rpm-like" unit, not encoder increments).
The virtual drive wears it and scales its own side with the same rules
(:meth:`drivers.unit_scaling.DriveUnits.from_values`); a CNC that scaled in encoder
increments would command 1048.576 times too slow and read positions 1048.576 times too short.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import can
import numpy as np
import pytest

from cosim.cli import main
from cosim.cnc.bringup_plan import plan_bringup
from cosim.cnc.cyclic import CyclicAxis
from cosim.cnc.dbc import build_database
from cosim.cnc.drive_config import DriveConfig
from cosim.signals import read_signals
from drivers.od import SERVO_DRIVE_EDS
from drivers.unit_scaling import DriveUnits

FAULHABER = (Path(__file__).resolve().parent / "data" / "eds"
             / "faulhaber_MCDC_605.3150.68-B-EK-2-60.eds")
#: Position units per motor revolution of the variant (0x6092.1, over 0x6092.2 = 1).
FEED_UNITS = 1000
#: One position unit of the variant on the ballscrew (20 mm per motor revolution), m.
PU_M = 20e-3 / FEED_UNITS

_FEED_CONSTANT = """
[6092]
ParameterName=Feed constant
ObjectType=0x9
SubNumber=3

[6092sub0]
ParameterName=Highest sub-index supported
ObjectType=0x7
DataType=0x0005
AccessType=ro
DefaultValue=2
PDOMapping=0

[6092sub1]
ParameterName=Feed
ObjectType=0x7
DataType=0x0007
AccessType=rw
LowLimit=1
DefaultValue={feed}
PDOMapping=0

[6092sub2]
ParameterName=Shaft revolutions
ObjectType=0x7
DataType=0x0007
AccessType=rw
LowLimit=1
DefaultValue=1
PDOMapping=0
"""


def feed_constant_eds(tmp_path: Path, feed: int = FEED_UNITS) -> Path:
    """Our shipped EDS with 0x6092 = ``feed``/1 added (text-edited)."""
    text = SERVO_DRIVE_EDS.read_text()
    head, rest = text.split("[OptionalObjects]\n", 1)
    count = int(re.match(r"SupportedObjects=(\d+)\n", rest).group(1))  # type: ignore[union-attr]
    rest = rest.replace(f"SupportedObjects={count}\n",
                        f"SupportedObjects={count + 1}\n{count + 1}=0x6092\n", 1)
    path = tmp_path / "servo_drive_feed_constant.eds"
    path.write_text(head + "[OptionalObjects]\n" + rest + _FEED_CONSTANT.format(feed=feed))
    return path


def test_codec_turns_1000_position_units_into_one_feed_constant(tmp_path: Path) -> None:
    config = DriveConfig(1, eds_path=feed_constant_eds(tmp_path), manufacturer_objects=False)
    units = plan_bringup(config).units
    assert units is not None and units.position_units_per_rev == FEED_UNITS
    axis = CyclicAxis(config, units=units)
    tpdo1 = config.tpdos[0]
    assert tpdo1[:2] == ((0x6041, 0, 16), (0x6064, 0, 32))
    data = bytearray(sum(e[2] for e in tpdo1) // 8)
    data[0:2] = (0x0237).to_bytes(2, "little")
    data[2:6] = FEED_UNITS.to_bytes(4, "little", signed=True)
    axis.on_frame(can.Message(arbitration_id=config.tpdo_cob_ids[0], data=bytes(data),
                              is_extended_id=False))
    assert axis.actual.position_inc == FEED_UNITS
    assert axis.actual.position_m == config.feed_constant_m_per_rev  # exactly one feed
    assert axis.target_units(config.feed_constant_m_per_rev) == FEED_UNITS
    # the DBC scales with the same units
    db = build_database([config], [units])
    signal = db.get_message_by_frame_id(config.tpdo_cob_ids[0]).get_signal_by_name(
        "Position_actual_value")
    assert signal.scale == units.m_per_position_unit


def test_without_the_factor_group_the_scaling_is_the_machine_files() -> None:
    config = DriveConfig(1)
    units = plan_bringup(config).units
    assert units == config.units
    assert units.m_per_position_unit == config.m_per_inc
    assert CyclicAxis(config).units == DriveUnits(
        config.encoder_counts_per_rev, config.feed_constant_m_per_rev,
        config.scale_resolution_m, config.rated_torque_Nm)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_cnc_moves_a_drive_whose_position_unit_is_a_thousandth_rev(tmp_path: Path) -> None:
    eds = feed_constant_eds(tmp_path)
    out = tmp_path / "out"
    channel = f"units-{time.monotonic_ns()}"
    rc = main(["cnc", "ballscrew", "--in-process", "--moves", "2", "--no-progress",
               "--out", str(out),
               "--set", f'bus.spec="virtual:{channel}"',
               "--set", f'axes.0.eds="{eds}"',
               "--set", "drive.manufacturer_objects=false",
               "--set", "output.rerun=false",
               "--set", "experiments.move.dwell_s=0.1"])
    summary = json.loads((out / "summary.json").read_text())
    assert rc == 0, summary["error"]
    assert summary["moves_done"] >= 2
    assert 0 < summary["max_following_error_m"] < 50e-6, summary["max_following_error_m"]
    assert abs(summary["final_position_error_m"]) < 5e-6
    # What the CNC records from 0x6064 is the plant's position: the linear scale (0x60E4,
    # 10 nm, no factor group in it) reads the plant's load travel; the motor position lags
    # it by up to one position unit (the encoder truncates) plus the screw's elastic
    # deflection while accelerating. A CNC scaling in encoder increments would record
    # 1048.576 times less travel.
    signals = read_signals(out).signals
    motor, scale = signals["position_motor"], signals["position"]
    seen = np.isfinite(motor) & np.isfinite(scale)
    assert seen.sum() > 100
    assert np.allclose(motor[seen] / PU_M, np.round(motor[seen] / PU_M), atol=1e-6)
    assert scale[seen].max() > 0.049  # the 50 mm move
    assert np.abs(motor[seen] - scale[seen]).max() < PU_M + 2e-6
    assert abs(motor[seen][-1] - scale[seen][-1]) < PU_M


def test_drive_check_prints_the_faulhaber_position_unit(
        capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["drive-check", "--eds", str(FAULHABER)])
    text = capsys.readouterr().out
    assert rc == 2, text  # no cyclic synchronous mode; the units are printed all the same
    assert "position unit: 1/2048 rev from 0x6092 = 2048/1" in text
