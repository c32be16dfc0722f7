"""Golden bytes of every telegram the CNC and the drive exchange.

Byte strings are written out literally (like canopen's scripted (TX, bytes)/(RX, bytes)
tests) and compared with what the code puts on the bus; they are never recomputed by the code
under test. Notation: ``COB-ID data``, hex.
"""

from __future__ import annotations

import itertools
import math
import struct
import time

import can
import numpy as np
import pytest

from cosim.cnc.bringup import bring_up
from cosim.cnc.cyclic import CyclicAxis, sync_frame
from cosim.cnc.drive_config import DriveConfig
from drivers.bus import open_bus
from drivers.cia402 import OperationMode, State
from drivers.emcy import EmcyCode, emcy_frame, parse_emcy
from drivers.firmware_api import (
    TRACE_SIGNALS,
    Actuals,
    ExcitationPoint,
    FirmwareChannel,
    FirmwareGains,
    FirmwareMode,
)
from drivers.nmt import NmtCommand, NmtState, bootup_frame, heartbeat_frame, nmt_frame
from drivers.virtual_drive import VirtualServoDrive

NODE = 3


class SettableFirmware(FirmwareChannel):
    """A firmware whose actual values the test sets; it records commands and moves nothing."""

    ticks_per_cycle = 8

    def __init__(self) -> None:
        self.values = Actuals()
        self.gains = FirmwareGains()
        self.commands: list[tuple] = []

    def set_gains(self, gains: FirmwareGains) -> None:
        self.gains = gains

    def set_command(self, mode: FirmwareMode, *args: float, **kwargs: float) -> None:
        self.commands.append((mode, args, kwargs))

    def set_excitation(self, point: ExcitationPoint, samples: np.ndarray) -> None:
        pass

    @property
    def actual(self) -> Actuals:
        return self.values

    @property
    def trace(self) -> np.ndarray:
        return np.zeros((len(TRACE_SIGNALS), 8))


_channels = itertools.count()


def _channel() -> str:
    return f"tele-{next(_channels)}-{time.monotonic_ns()}"


def frame_text(msg: can.Message) -> str:
    return f"{msg.arbitration_id:03X} {bytes(msg.data).hex(' ').upper()}".strip()


def parse_golden(text: str) -> list[str]:
    return [line.strip() for line in text.splitlines() if line.strip() and not
            line.strip().startswith("#")]


# ------------------------------------------------------------------ NMT, heartbeat, SYNC


@pytest.mark.parametrize(
    ("msg", "golden"),
    [
        (nmt_frame(NmtCommand.START, NODE), "000 01 03"),
        (nmt_frame(NmtCommand.STOP, NODE), "000 02 03"),
        (nmt_frame(NmtCommand.ENTER_PRE_OPERATIONAL, NODE), "000 80 03"),
        (nmt_frame(NmtCommand.RESET_NODE, NODE), "000 81 03"),
        (nmt_frame(NmtCommand.RESET_COMMUNICATION, NODE), "000 82 03"),
        (nmt_frame(NmtCommand.START, 0), "000 01 00"),  # all nodes
        (bootup_frame(NODE), "703 00"),
        (heartbeat_frame(NODE, NmtState.PRE_OPERATIONAL), "703 7F"),
        (heartbeat_frame(NODE, NmtState.OPERATIONAL), "703 05"),
        (heartbeat_frame(NODE, NmtState.STOPPED), "703 04"),
        (heartbeat_frame(0x7F, NmtState.OPERATIONAL), "77F 05"),  # the CNC's own heartbeat
        (sync_frame(), "080"),
    ],
)
def test_nmt_heartbeat_and_sync_frames(msg: can.Message, golden: str) -> None:
    assert frame_text(msg) == golden
    assert not msg.is_extended_id


# ------------------------------------------------------------------ bring-up SDO traffic

#: Every frame of a bring-up of node 3 with the default DriveConfig (CSV, EDS mappings).
BRING_UP_CSV = """
    # boot-up of node 3 (sent when the drive is created)
    703 00
    # NMT enter pre-operational, node 3
    000 80 03
    # read 0x1000 device type = 0x00020192 (CiA 402, servo drive)
    603 40 00 10 00 00 00 00 00
    583 43 00 10 00 92 01 02 00
    # read 0x1018.1..4 identity: vendor 0, product 0x402, revision 0x00010000, serial 1
    603 40 18 10 01 00 00 00 00
    583 43 18 10 01 00 00 00 00
    603 40 18 10 02 00 00 00 00
    583 43 18 10 02 02 04 00 00
    603 40 18 10 03 00 00 00 00
    583 43 18 10 03 00 00 01 00
    603 40 18 10 04 00 00 00 00
    583 43 18 10 04 01 00 00 00
    # read 0x6502 supported modes = 0x380 (CSP, CSV, CST)
    603 40 02 65 00 00 00 00 00
    583 43 02 65 00 80 03 00 00
    # RPDO1 (the EDS's CSP RPDO, unused in CSV): disable, 0x1400:01 = 0x80000203
    603 23 00 14 01 03 02 00 80
    583 60 00 14 01 00 00 00 00
    # RPDO2, the EDS's CSV RPDO at its own COB-ID 0x303: disable (0x80000303), type 1,
    # clear 0x1601:00, 0x60400010, 0x60FF0020, count 2, enable (0x00000303)
    603 23 01 14 01 03 03 00 80
    583 60 01 14 01 00 00 00 00
    603 2F 01 14 02 01 00 00 00
    583 60 01 14 02 00 00 00 00
    603 2F 01 16 00 00 00 00 00
    583 60 01 16 00 00 00 00 00
    603 23 01 16 01 10 00 40 60
    583 60 01 16 01 00 00 00 00
    603 23 01 16 02 20 00 FF 60
    583 60 01 16 02 00 00 00 00
    603 2F 01 16 00 02 00 00 00
    583 60 01 16 00 00 00 00 00
    603 23 01 14 01 03 03 00 00
    583 60 01 14 01 00 00 00 00
    # RPDO3..4: disable
    603 23 02 14 01 03 04 00 80
    583 60 02 14 01 00 00 00 00
    603 23 03 14 01 03 05 00 80
    583 60 03 14 01 00 00 00 00
    # TPDO1: disable, type 1, clear, 0x60410010, 0x60640020, 0x60770010, count 3, enable
    603 23 00 18 01 83 01 00 80
    583 60 00 18 01 00 00 00 00
    603 2F 00 18 02 01 00 00 00
    583 60 00 18 02 00 00 00 00
    603 2F 00 1A 00 00 00 00 00
    583 60 00 1A 00 00 00 00 00
    603 23 00 1A 01 10 00 41 60
    583 60 00 1A 01 00 00 00 00
    603 23 00 1A 02 20 00 64 60
    583 60 00 1A 02 00 00 00 00
    603 23 00 1A 03 10 00 77 60
    583 60 00 1A 03 00 00 00 00
    603 2F 00 1A 00 03 00 00 00
    583 60 00 1A 00 00 00 00 00
    603 23 00 18 01 83 01 00 00
    583 60 00 18 01 00 00 00 00
    # TPDO2: disable, type 1, clear, 0x606C0020, 0x60E40120, count 2, enable
    603 23 01 18 01 83 02 00 80
    583 60 01 18 01 00 00 00 00
    603 2F 01 18 02 01 00 00 00
    583 60 01 18 02 00 00 00 00
    603 2F 01 1A 00 00 00 00 00
    583 60 01 1A 00 00 00 00 00
    603 23 01 1A 01 20 00 6C 60
    583 60 01 1A 01 00 00 00 00
    603 23 01 1A 02 20 01 E4 60
    583 60 01 1A 02 00 00 00 00
    603 2F 01 1A 00 02 00 00 00
    583 60 01 1A 00 00 00 00 00
    603 23 01 18 01 83 02 00 00
    583 60 01 18 01 00 00 00 00
    # TPDO3..4: disable
    603 23 02 18 01 83 03 00 80
    583 60 02 18 01 00 00 00 00
    603 23 03 18 01 83 04 00 80
    583 60 03 18 01 00 00 00 00
    # 0x60C2 = 1 x 10^-3 s (index 0xFD = -3), 0x1006 = 1000 us, 0x6060 = 9 (CSV)
    603 2F C2 60 01 01 00 00 00
    583 60 C2 60 01 00 00 00 00
    603 2F C2 60 02 FD 00 00 00
    583 60 C2 60 02 00 00 00 00
    603 23 06 10 00 E8 03 00 00
    583 60 06 10 00 00 00 00 00
    603 2F 60 60 00 09 00 00 00
    583 60 60 60 00 00 00 00 00
    # 0x608F.1 = 2^20 inc/rev, 0x2200.1 = 10 nm, 0x2200.2 = 20 000 000 nm, 0x6076 = 10000 mNm
    603 23 8F 60 01 00 00 10 00
    583 60 8F 60 01 00 00 00 00
    603 23 00 22 01 0A 00 00 00
    583 60 00 22 01 00 00 00 00
    603 23 00 22 02 00 2D 31 01
    583 60 00 22 02 00 00 00 00
    603 23 76 60 00 10 27 00 00
    583 60 76 60 00 00 00 00 00
    # 0x6065 = 65536 inc (1.25 mm), 0x6066 = 10 ms, 0x1017 = 100 ms
    603 23 65 60 00 00 00 01 00
    583 60 65 60 00 00 00 00 00
    603 2B 66 60 00 0A 00 00 00
    583 60 66 60 00 00 00 00 00
    603 2B 17 10 00 64 00 00 00
    583 60 17 10 00 00 00 00 00
    # read-back of every lasting write (expedited upload: 4F 1 byte, 4B 2 bytes, 43 4 bytes)
    603 40 00 14 01 00 00 00 00
    583 43 00 14 01 03 02 00 80
    603 40 01 14 02 00 00 00 00
    583 4F 01 14 02 01 00 00 00
    603 40 01 16 01 00 00 00 00
    583 43 01 16 01 10 00 40 60
    603 40 01 16 02 00 00 00 00
    583 43 01 16 02 20 00 FF 60
    603 40 01 16 00 00 00 00 00
    583 4F 01 16 00 02 00 00 00
    603 40 01 14 01 00 00 00 00
    583 43 01 14 01 03 03 00 00
    603 40 02 14 01 00 00 00 00
    583 43 02 14 01 03 04 00 80
    603 40 03 14 01 00 00 00 00
    583 43 03 14 01 03 05 00 80
    603 40 00 18 02 00 00 00 00
    583 4F 00 18 02 01 00 00 00
    603 40 00 1A 01 00 00 00 00
    583 43 00 1A 01 10 00 41 60
    603 40 00 1A 02 00 00 00 00
    583 43 00 1A 02 20 00 64 60
    603 40 00 1A 03 00 00 00 00
    583 43 00 1A 03 10 00 77 60
    603 40 00 1A 00 00 00 00 00
    583 4F 00 1A 00 03 00 00 00
    603 40 00 18 01 00 00 00 00
    583 43 00 18 01 83 01 00 00
    603 40 01 18 02 00 00 00 00
    583 4F 01 18 02 01 00 00 00
    603 40 01 1A 01 00 00 00 00
    583 43 01 1A 01 20 00 6C 60
    603 40 01 1A 02 00 00 00 00
    583 43 01 1A 02 20 01 E4 60
    603 40 01 1A 00 00 00 00 00
    583 4F 01 1A 00 02 00 00 00
    603 40 01 18 01 00 00 00 00
    583 43 01 18 01 83 02 00 00
    603 40 02 18 01 00 00 00 00
    583 43 02 18 01 83 03 00 80
    603 40 03 18 01 00 00 00 00
    583 43 03 18 01 83 04 00 80
    603 40 C2 60 01 00 00 00 00
    583 4F C2 60 01 01 00 00 00
    603 40 C2 60 02 00 00 00 00
    583 4F C2 60 02 FD 00 00 00
    603 40 06 10 00 00 00 00 00
    583 43 06 10 00 E8 03 00 00
    603 40 60 60 00 00 00 00 00
    583 4F 60 60 00 09 00 00 00
    603 40 8F 60 01 00 00 00 00
    583 43 8F 60 01 00 00 10 00
    603 40 00 22 01 00 00 00 00
    583 43 00 22 01 0A 00 00 00
    603 40 00 22 02 00 00 00 00
    583 43 00 22 02 00 2D 31 01
    603 40 76 60 00 00 00 00 00
    583 43 76 60 00 10 27 00 00
    603 40 65 60 00 00 00 00 00
    583 43 65 60 00 00 00 01 00
    603 40 66 60 00 00 00 00 00
    583 4B 66 60 00 0A 00 00 00
    603 40 17 10 00 00 00 00 00
    583 4B 17 10 00 64 00 00 00
    # read 0x608F:02 motor revolutions = 1 (the drive's units; 0x608F:01, 0x6076 read back)
    603 40 8F 60 02 00 00 00 00
    583 43 8F 60 02 01 00 00 00
    # read 0x6061 modes of operation display = 9
    603 40 61 60 00 00 00 00 00
    583 4F 61 60 00 09 00 00 00
    # NMT start, node 3
    000 01 03
"""


def test_bring_up_traffic_is_golden() -> None:
    channel = _channel()
    sniffer = open_bus(f"virtual:{channel}")
    cnc = open_bus(f"virtual:{channel}", preserve_timestamps=True)
    drive_bus = open_bus(f"virtual:{channel}", preserve_timestamps=True)
    try:
        drive = VirtualServoDrive(drive_bus, NODE, SettableFirmware())
        with drive.serving():
            bring_up(cnc, DriveConfig(node_id=NODE), timeout_s=1.0)
        seen = []
        while (msg := sniffer.recv(0.0)) is not None:
            seen.append(frame_text(msg))
        assert seen == parse_golden(BRING_UP_CSV)
    finally:
        for bus in (sniffer, cnc, drive_bus):
            bus.shutdown()


#: The RPDO part of a bring-up of node 3 in CST with CSV to come (the commissioning's
#: modes): RPDO2 (CSV) and RPDO3 (CST) both configured and enabled at their own COB-IDs.
BRING_UP_CST_AND_CSV_RPDOS = """
    # RPDO1 (CSP, not used by the run): disable, 0x1400:01 = 0x80000203
    603 23 00 14 01 03 02 00 80
    583 60 00 14 01 00 00 00 00
    # RPDO2 (CSV): disable 0x80000303, type 1, clear, 0x60400010, 0x60FF0020, count 2,
    # enable 0x00000303
    603 23 01 14 01 03 03 00 80
    583 60 01 14 01 00 00 00 00
    603 2F 01 14 02 01 00 00 00
    583 60 01 14 02 00 00 00 00
    603 2F 01 16 00 00 00 00 00
    583 60 01 16 00 00 00 00 00
    603 23 01 16 01 10 00 40 60
    583 60 01 16 01 00 00 00 00
    603 23 01 16 02 20 00 FF 60
    583 60 01 16 02 00 00 00 00
    603 2F 01 16 00 02 00 00 00
    583 60 01 16 00 00 00 00 00
    603 23 01 14 01 03 03 00 00
    583 60 01 14 01 00 00 00 00
    # RPDO3 (CST): disable 0x80000403, type 1, clear, 0x60400010, 0x60710010 (target torque,
    # INTEGER16), count 2, enable 0x00000403
    603 23 02 14 01 03 04 00 80
    583 60 02 14 01 00 00 00 00
    603 2F 02 14 02 01 00 00 00
    583 60 02 14 02 00 00 00 00
    603 2F 02 16 00 00 00 00 00
    583 60 02 16 00 00 00 00 00
    603 23 02 16 01 10 00 40 60
    583 60 02 16 01 00 00 00 00
    603 23 02 16 02 10 00 71 60
    583 60 02 16 02 00 00 00 00
    603 2F 02 16 00 02 00 00 00
    583 60 02 16 00 00 00 00 00
    603 23 02 14 01 03 04 00 00
    583 60 02 14 01 00 00 00 00
    # RPDO4: disable
    603 23 03 14 01 03 05 00 80
    583 60 03 14 01 00 00 00 00
"""
#: The switch of that drive to CSV: no NMT command, no PDO parameter.
SWITCH_TO_CSV = """
    # 0x6060 = 9 (CSV), read back, then 0x6061 modes of operation display = 9
    603 2F 60 60 00 09 00 00 00
    583 60 60 60 00 00 00 00 00
    603 40 60 60 00 00 00 00 00
    583 4F 60 60 00 09 00 00 00
    603 40 61 60 00 00 00 00 00
    583 4F 61 60 00 09 00 00 00
"""


def test_bring_up_for_two_modes_and_the_switch_are_golden() -> None:
    from cosim.cnc.bringup import switch_mode

    channel = _channel()
    sniffer = open_bus(f"virtual:{channel}")
    cnc = open_bus(f"virtual:{channel}", preserve_timestamps=True)
    drive_bus = open_bus(f"virtual:{channel}", preserve_timestamps=True)
    try:
        drive = VirtualServoDrive(drive_bus, NODE, SettableFirmware())
        config = DriveConfig(node_id=NODE, mode=OperationMode.CST, modes=(OperationMode.CSV,))
        with drive.serving():
            report = bring_up(cnc, config, timeout_s=1.0)
        seen = []
        while (msg := sniffer.recv(0.0)) is not None:
            seen.append(frame_text(msg))
        # boot-up, NMT, the identity reads as in BRING_UP_CSV (14 frames), then the RPDOs
        assert seen[:14] == parse_golden(BRING_UP_CSV)[:14]
        assert seen[14:46] == parse_golden(BRING_UP_CST_AND_CSV_RPDOS)
        assert "603 2F 60 60 00 0A 00 00 00" in seen  # brought up in CST (0x6060 = 10)
        with drive.serving():
            switched = switch_mode(cnc, report, config.for_mode(OperationMode.CSV))
        seen = []
        while (msg := sniffer.recv(0.0)) is not None:
            seen.append(frame_text(msg))
        assert seen == parse_golden(SWITCH_TO_CSV)
        assert switched.switched and switched.mode_display == 9 and switched.sdo_transfers == 3
        # the CNC then sends CSV's own RPDO2: 0.01 m/s = 524 288 inc/s
        axis = CyclicAxis(switched.plan.config if switched.plan else config)
        assert frame_text(axis.rpdo_frame(0x0F, 0.01)) == "303 0F 00 00 00 08 00"
    finally:
        for bus in (sniffer, cnc, drive_bus):
            bus.shutdown()


@pytest.fixture
def drive():
    bus = open_bus(f"virtual:{_channel()}")
    yield VirtualServoDrive(bus, NODE, SettableFirmware())
    bus.shutdown()


def _hex(text: str) -> bytes:
    return bytes.fromhex(text)


@pytest.mark.parametrize(
    ("request_", "response"),
    [
        # a mapping entry while RPDO1 is valid: abort 0x08000022 (device state)
        ("23 00 16 02 20 00 7A 60", "80 00 16 02 22 00 00 08"),
        # 0x1006 = 500 us is refused by a drive stepped at 1 ms: value range
        ("23 06 10 00 F4 01 00 00", "80 06 10 00 30 00 09 06"),
        ("2F 60 60 00 08 00 00 00", "60 60 60 00 00 00 00 00"),  # 0x6060 = 8 (CSP)
        ("2F 60 60 00 0A 00 00 00", "60 60 60 00 00 00 00 00"),  # 0x6060 = 10 (CST)
        ("2F 60 60 00 07 00 00 00", "80 60 60 00 30 00 09 06"),  # 0x6060 = 7: value range
        ("2B 41 60 00 05 00 00 00", "80 41 60 00 02 00 01 06"),  # 0x6041 is read-only
        ("40 99 60 00 00 00 00 00", "80 99 60 00 00 00 02 06"),  # no object 0x6099
        ("40 18 10 09 00 00 00 00", "80 18 10 09 11 00 09 06"),  # no sub-index 0x1018:09
        ("23 40 60 00 0F 00 00 00", "80 40 60 00 10 00 07 06"),  # 4 bytes into a U16
        ("2B 5A 60 00 07 00 00 00", "80 5A 60 00 31 00 09 06"),  # 0x605A = 7 > HighLimit 6
        ("E0 00 00 00 00 00 00 00", "80 00 00 00 01 00 04 05"),  # unknown command
        ("C6 00 10 00 00 00 00 00", "80 00 10 00 01 00 04 05"),  # block download: not offered
        ("40 02 65 00 00 00 00 00", "43 02 65 00 80 03 00 00"),  # read 0x6502
        ("40 41 60 00 00 00 00 00", "4B 41 60 00 50 02 00 00"),  # statusword 0x0250
    ],
)
def test_sdo_server_answers(drive: VirtualServoDrive, request_: str, response: str) -> None:
    assert drive.sdo.handle(_hex(request_)) == _hex(response)


def test_sdo_segmented_upload_of_device_name(drive: VirtualServoDrive) -> None:
    # 0x1008 = "FeedDrive virtual CiA 402 servo drive" (37 bytes): 5 full segments + 2 bytes
    exchange = [
        ("40 08 10 00 00 00 00 00", "41 08 10 00 25 00 00 00"),
        ("60 00 00 00 00 00 00 00", "00 46 65 65 64 44 72 69"),  # "FeedDri"
        ("70 00 00 00 00 00 00 00", "10 76 65 20 76 69 72 74"),  # "ve virt"
        ("60 00 00 00 00 00 00 00", "00 75 61 6C 20 43 69 41"),  # "ual CiA"
        ("70 00 00 00 00 00 00 00", "10 20 34 30 32 20 73 65"),  # " 402 se"
        ("60 00 00 00 00 00 00 00", "00 72 76 6F 20 64 72 69"),  # "rvo dri"
        ("70 00 00 00 00 00 00 00", "1B 76 65 00 00 00 00 00"),  # "ve", 5 empty, last
    ]
    for request_, response in exchange:
        assert drive.sdo.handle(_hex(request_)) == _hex(response)


def test_sdo_segmented_download_and_toggle_error(drive: VirtualServoDrive) -> None:
    # 0x6065 = 0x00020000 in one segment of 4 bytes (n = 3 unused, c = 1)
    assert drive.sdo.handle(_hex("21 65 60 00 04 00 00 00")) == _hex("60 65 60 00 00 00 00 00")
    assert drive.sdo.handle(_hex("07 00 00 02 00 00 00 00")) == _hex("20 00 00 00 00 00 00 00")
    assert drive.od.get(0x6065) == 0x20000
    # a second segment with the toggle bit not alternated
    assert drive.sdo.handle(_hex("21 00 22 02 04 00 00 00")) == _hex("60 00 22 02 00 00 00 00")
    assert drive.sdo.handle(_hex("00 00 2D 00 00 00 00 00")) == _hex("20 00 00 00 00 00 00 00")
    assert drive.sdo.handle(_hex("00 31 01 00 00 00 00 00")) == _hex("80 00 22 02 00 00 03 05")
    assert drive.od.get(0x2200, 2) == 20_000_000  # unchanged
    # a client abort gets no answer and ends the transfer
    assert drive.sdo.handle(_hex("21 65 60 00 04 00 00 00")) == _hex("60 65 60 00 00 00 00 00")
    assert drive.sdo.handle(_hex("80 65 60 00 00 00 04 05")) is None
    assert drive.sdo.handle(_hex("07 00 00 03 00 00 00 00")) == _hex("80 00 00 00 01 00 04 05")


# ------------------------------------------------------------------ PDOs


@pytest.mark.parametrize(
    ("mode", "controlword", "target", "golden"),
    [
        # each mode in its own RPDO of the EDS: CSP RPDO1 0x203, CSV RPDO2 0x303, CST RPDO3
        # 0x403 (node 3); CSV: 0.01 m/s = 0.5 rev/s = 524 288 inc/s = 0x00080000
        (OperationMode.CSV, 0x0F, 0.01, "303 0F 00 00 00 08 00"),
        (OperationMode.CSV, 0x0F, -0.01, "303 0F 00 00 00 F8 FF"),
        # CSP: 1 mm = 52 428.8 inc -> 52 429 = 0x0000CCCD; -1 mm -> 0xFFFF3333
        (OperationMode.CSP, 0x0F, 0.001, "203 0F 00 CD CC 00 00"),
        (OperationMode.CSP, 0x06, -0.001, "203 06 00 33 33 FF FF"),
        # CST: 1.5 N m = 150 ‰ of 10 N m; -2.5 N m = -250 ‰ = 0xFF06
        (OperationMode.CST, 0x0F, 1.5, "403 0F 00 96 00"),
        (OperationMode.CST, 0x07, -2.5, "403 07 00 06 FF"),
    ],
)
def test_rpdo_frames(mode: OperationMode, controlword: int, target: float, golden: str) -> None:
    axis = CyclicAxis(DriveConfig(node_id=NODE, mode=mode))
    assert frame_text(axis.rpdo_frame(controlword, target)) == golden


def _drive_in_operation_enabled(channel: str) -> tuple[VirtualServoDrive, SettableFirmware,
                                                        can.BusABC]:
    cnc = open_bus(f"virtual:{channel}", preserve_timestamps=True)
    fw = SettableFirmware()
    drive = VirtualServoDrive(open_bus(f"virtual:{channel}", preserve_timestamps=True), NODE, fw)
    drive.od.write(0x6060, 0, 9)
    cnc.send(nmt_frame(NmtCommand.START, NODE))
    for k, cw in enumerate((0x06, 0x07, 0x0F)):
        cnc.send(can.Message(arbitration_id=0x203, is_extended_id=False,
                             data=struct.pack("<Hi", cw, 0)))
        cnc.send(sync_frame())
        assert drive.poll(k * 1_000_000)
        drive.after_cycle((k + 1) * 1_000_000)
    assert drive.state is State.OPERATION_ENABLED
    while cnc.recv(0.0) is not None:
        pass
    return drive, fw, cnc


@pytest.mark.parametrize(
    ("theta_rev", "omega_rev_s", "torque_Nm", "scale_m", "tpdo1", "tpdo2"),
    [
        # 1.5 rev = 1 572 864 inc = 0x00180000, 10 rev/s = 0x00A00000 inc/s, 2.5 N m = 250 ‰,
        # 30.1 mm / 10 nm = 3 010 000 = 0x002DEDD0
        (1.5, 10.0, 2.5, 0.0301, "183 37 12 00 00 18 00 FA 00", "283 00 00 A0 00 D0 ED 2D 00"),
        # -0.25 rev = -262 144 = 0xFFFC0000, -10 rev/s = 0xFF600000, -1 N m = -100 ‰ = 0xFF9C,
        # -5.02 mm = -502 000 = 0xFFF85710
        (-0.25, -10.0, -1.0, -0.00502, "183 37 12 00 00 FC FF 9C FF",
         "283 00 00 60 FF 10 57 F8 FF"),
    ],
)
def test_tpdo_frames_and_their_decoding(theta_rev: float, omega_rev_s: float, torque_Nm: float,
                                        scale_m: float, tpdo1: str, tpdo2: str) -> None:
    channel = _channel()
    drive, fw, cnc = _drive_in_operation_enabled(channel)
    try:
        counts = 1 << 20
        # half an increment inside, so the encoder floor is unambiguous
        fw.values = Actuals(
            theta_m_rad=(theta_rev * counts + 0.5) * 2 * math.pi / counts,
            omega_m_rad_s=omega_rev_s * 2 * math.pi,
            torque_Nm=torque_Nm,
            x_scale_m=scale_m,
        )
        cnc.send(sync_frame(timestamp_s=0.004))
        assert drive.poll(4_000_000)
        drive.after_cycle(5_000_000)
        frames = [cnc.recv(0.0), cnc.recv(0.0)]
        assert [frame_text(m) for m in frames] == [tpdo1, tpdo2]
        axis = CyclicAxis(DriveConfig(node_id=NODE))
        for msg in frames:
            assert axis.on_frame(msg)
        a = axis.actual
        assert a.state is State.OPERATION_ENABLED and a.time_s == 0.004
        assert a.position_m == pytest.approx(theta_rev * 0.020, abs=1e-12)
        assert a.velocity_m_s == pytest.approx(omega_rev_s * 0.020, abs=1e-12)
        assert a.torque_Nm == pytest.approx(torque_Nm, abs=1e-12)
        assert a.scale_position_m == pytest.approx(scale_m, abs=1e-12)
    finally:
        cnc.shutdown()
        drive.bus.shutdown()


# ------------------------------------------------------------------ EMCY


@pytest.mark.parametrize(
    ("msg", "golden"),
    [
        # following error 100 000 inc (I32 LE in the manufacturer field)
        (emcy_frame(NODE, EmcyCode.FOLLOWING_ERROR, 0x21, struct.pack("<i", 100_000)),
         "083 11 86 21 A0 86 01 00 00"),
        (emcy_frame(NODE, EmcyCode.EXCESS_TORQUE, 0x03, struct.pack("<h", 2000)),
         "083 11 83 03 D0 07 00 00 00"),
        (emcy_frame(NODE, EmcyCode.PARAMETER_ERROR, 0x21, struct.pack("<HB", 0x607A, 0)),
         "083 20 63 21 7A 60 00 00 00"),
        (emcy_frame(NODE, EmcyCode.HEARTBEAT, 0x11, b"\x7f"), "083 30 81 11 7F 00 00 00 00"),
        (emcy_frame(NODE, EmcyCode.PDO_LENGTH, 0x11, b"\x01\x03"), "083 10 82 11 01 03 00 00 00"),
        (emcy_frame(NODE, EmcyCode.NO_ERROR, 0x00), "083 00 00 00 00 00 00 00 00"),
    ],
)
def test_emcy_frames(msg: can.Message, golden: str) -> None:
    assert frame_text(msg) == golden
    decoded = parse_emcy(msg)
    low, high = golden.split()[1:3]  # the code is little endian
    assert decoded.node_id == NODE and decoded.code == int(high + low, 16)
    assert decoded.register == int(golden.split()[3], 16)


def test_drive_emcy_on_out_of_range_target_is_golden() -> None:
    channel = _channel()
    drive, _, cnc = _drive_in_operation_enabled(channel)
    try:
        drive.od.set(0x6080, 0, 3000)
        # CSV target 60 000 000 inc/s (57 rev/s) > 3000 rpm; RPDO1 maps 0x607A here, so remap
        # is not needed: write the target velocity by SDO and let the SYNC check it.
        assert drive.sdo.handle(bytes.fromhex("23 FF 60 00 00 87 93 03")) == bytes.fromhex(
            "60 FF 60 00 00 00 00 00")
        cnc.send(sync_frame())
        assert drive.poll(3_000_000)
        drive.after_cycle(4_000_000)
        frames = [frame_text(m) for m in iter(lambda: cnc.recv(0.0), None)]
        assert "083 20 63 21 FF 60 00 00 00" in frames
    finally:
        cnc.shutdown()
        drive.bus.shutdown()
