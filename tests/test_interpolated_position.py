"""Interpolated position (CiA 402 mode 7) and the drive's mode and limit checks, frame by frame.

The virtual drive wears the Technosoft iPOS EDS (profile position, profile velocity, homing
and interpolated position; no cyclic synchronous mode) over the rigid-axis firmware of
``tests/test_virtual_drive.py``. A raw controller maps RPDO1 = controlword + 0x60C1.1 (the
interpolation data record) and TPDO3 = statusword + position by SDO, starts the node and
enables the drive in mode 7. Then:

* with controlword bit 4 (enable ip mode) clear the axis holds and statusword bit 12 (ip mode
  active) is clear; with it set the axis follows the records and bit 12 is set;
* with the twin's velocity feed-forward the axis follows a ramp of records at 25 mm/s within
  a few increments; without it, it lags by v / Kv_pos, as a drive without feed-forward does;
* 0x60C0 other than 0 (linear interpolation) is refused with abort 0x06090030;
* 0x607D with its minimum above its maximum is refused with 0x06040043.

SDO answers are golden bytes (``COB-ID data``), written out literally.
"""

from __future__ import annotations

import struct
from dataclasses import replace

import pytest
from test_vendor_twin import NODE, TECHNOSOFT, TWIN, UNITS, Rig
from test_virtual_drive import RigidAxisFirmware

from drivers.cia402 import State, controlword_towards, decode_statusword
from drivers.sdo import download_request

pytestmark = pytest.mark.filterwarnings("ignore::drivers.errors.EdsWarning")

M_PER_INC = UNITS.feed_m_per_rev / UNITS.counts_per_rev  # the twin's 2^16 inc per 20 mm
V_INC_PER_CYCLE = round(0.025 / M_PER_INC * 1e-3)  # 25 mm/s at 1 ms: 82 increments a cycle
KV_POS = 30.0  # the twin's firmware gain 0x2000.7 stand-in (GAINS.Kv_pos), 1/s


def _write(rig: Rig, index: int, sub: int, fmt: str, value: int) -> str:
    return rig.sdo(download_request(index, sub, struct.pack(fmt, value)))


def _ok(index: int, sub: int) -> str:
    """The golden SDO download response of ``index``:``sub``."""
    return f"{0x580 + NODE:03X} 60 {index & 0xFF:02X} {index >> 8:02X} {sub:02X} 00 00 00 00"


class IpRig:
    """The Technosoft twin with RPDO1 = 0x6040 + 0x60C1.1, TPDO3 = 0x6041 + 0x6064."""

    def __init__(self, feedforward: float = 1.0) -> None:
        self.fw = RigidAxisFirmware()
        self.rig = Rig(TECHNOSOFT, self.fw, replace(TWIN, position_feedforward=feedforward))
        rig, w = self.rig, lambda *a: _write(self.rig, *a)
        assert w(0x1400, 1, "<I", 0x80000200 + NODE) == _ok(0x1400, 1)  # RPDO1 off
        assert w(0x1600, 0, "<B", 0) == _ok(0x1600, 0)
        assert w(0x1600, 1, "<I", 0x60400010) == _ok(0x1600, 1)
        assert w(0x1600, 2, "<I", 0x60C10120) == _ok(0x1600, 2)
        assert w(0x1600, 0, "<B", 2) == _ok(0x1600, 0)
        assert w(0x1400, 1, "<I", 0x200 + NODE) == _ok(0x1400, 1)
        assert w(0x1802, 1, "<I", 0x380 + NODE) == _ok(0x1802, 1)  # TPDO3 on
        assert w(0x1802, 2, "<B", 1) == _ok(0x1802, 2)
        assert w(0x6060, 0, "<b", 7) == _ok(0x6060, 0)
        assert w(0x6065, 0, "<I", 0xFFFFFFFF) == _ok(0x6065, 0)  # following error not watched
        rig.start()
        self.cw = 0
        self.status, self.position = 0, 0

    def close(self) -> None:
        self.rig.close()

    def cycle(self, controlword: int, record: int) -> None:
        self.cw = controlword
        frames = self.rig.cycle((0x200 + NODE, struct.pack("<Hi", controlword, record)),
                                step=self.fw.step_cycle)
        (tpdo,) = [m for m in frames if m.arbitration_id == 0x380 + NODE]
        self.status, self.position = struct.unpack("<Hi", tpdo.data)

    def enable(self) -> None:
        self.cycle(0, 0)
        for _ in range(10):
            state = decode_statusword(self.status)
            if state is State.OPERATION_ENABLED:
                return
            self.cycle(controlword_towards(state, last_controlword=self.cw), self.position)
        raise AssertionError(f"not enabled: {self.rig.drive.state}")


@pytest.fixture
def ip() -> IpRig:
    r = IpRig()
    yield r
    r.close()


def test_bit_4_gates_the_data_records_and_statusword_bit_12_says_so(ip: IpRig) -> None:
    ip.enable()
    start = ip.position
    for _ in range(20):  # records far away, but ip mode not enabled: the axis holds
        ip.cycle(0x000F, start + 10_000)
    assert ip.status & (1 << 12) == 0
    assert abs(ip.position - start) <= 1
    record = start
    for _ in range(200):  # bit 4 set: a ramp of records at 25 mm/s
        record += V_INC_PER_CYCLE
        ip.cycle(0x001F, record)
    assert ip.status & (1 << 12)
    assert ip.rig.drive.state is State.OPERATION_ENABLED
    # The record sent at a SYNC is reached one interpolation period later; the TPDO's
    # position is latched at the next SYNC, so it lags the last record by one period.
    lag = record - V_INC_PER_CYCLE - ip.position
    assert abs(lag) <= 3, lag
    for _ in range(300):  # bit 4 cleared: the axis stops at the last record and holds it
        ip.cycle(0x000F, record + 50_000)
    assert ip.status & (1 << 12) == 0
    assert abs(ip.position - record) <= 3


def test_without_feed_forward_the_axis_lags_by_v_over_kv() -> None:
    ip = IpRig(feedforward=0.0)
    try:
        ip.enable()
        record = ip.position
        for _ in range(400):  # 0.4 s ≫ 1/Kv_pos: the lag has settled
            record += V_INC_PER_CYCLE
            ip.cycle(0x001F, record)
        lag_m = (record - V_INC_PER_CYCLE - ip.position) * M_PER_INC
        v_m_s = V_INC_PER_CYCLE * M_PER_INC / 1e-3
        assert lag_m == pytest.approx(v_m_s / KV_POS, rel=0.02), (lag_m, v_m_s / KV_POS)
    finally:
        ip.close()


def test_an_interpolation_sub_mode_other_than_linear_is_refused(ip: IpRig) -> None:
    # SDO abort, 0x60C0:00, 0x06090030 (value range exceeded)
    assert _write(ip.rig, 0x60C0, 0, "<h", -1) == "585 80 C0 60 00 30 00 09 06"
    assert _write(ip.rig, 0x60C0, 0, "<h", 0) == _ok(0x60C0, 0)


def test_position_limits_with_the_minimum_above_the_maximum_are_refused(ip: IpRig) -> None:
    assert _write(ip.rig, 0x607D, 2, "<i", 1000) == _ok(0x607D, 2)
    # SDO abort, 0x607D:01, 0x06040043 (general parameter incompatibility)
    assert _write(ip.rig, 0x607D, 1, "<i", 2000) == "585 80 7D 60 01 43 00 04 06"
    assert _write(ip.rig, 0x607D, 1, "<i", -1000) == _ok(0x607D, 1)
    assert _write(ip.rig, 0x607D, 2, "<i", -2000) == "585 80 7D 60 02 43 00 04 06"
