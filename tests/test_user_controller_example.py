"""An example of a user's own controller tested against the virtual machine.

This file is written exactly as a user would write it: the controller below uses only
python-can and canopen (no code of this project), and the ``feeddrive_machine`` fixture of the
installed pytest plugin serves the virtual ballscrew axis (plant FMU + CiA 402 drive) on the
bus. The controller configures the drive by SDO, starts it by NMT, enables it through the CiA
402 state machine and runs a velocity profile in CSV, pacing the run with its own SYNC.
"""

from __future__ import annotations

import struct
import time

import can
import canopen
import pytest

NODE = 1
EDS = "drivers/eds/servo_drive.eds"  # the drive's EDS, as shipped with the drive
INC_PER_M = (1 << 20) / 0.020  # 2^20 increments per revolution, 20 mm pitch


class MyController:
    """A minimal CiA 402 master: canopen for the set-up, raw python-can for the cycle."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
        self.statusword = 0
        self.position_inc = 0

    def configure(self) -> None:
        """SDO set-up on a bus of its own (canopen's notifier thread reads it), then NMT start."""
        cfg_bus = can.Bus(interface="virtual", channel=self._channel(), ignore_config=True)
        network = canopen.Network(cfg_bus)
        network.notifier = can.Notifier(cfg_bus, network.listeners, timeout=0.01)
        try:
            node = network.add_node(NODE, EDS)
            node.sdo.RESPONSE_TIMEOUT = 2.0
            node.sdo[0x6060].raw = 9  # cyclic synchronous velocity
            assert node.sdo[0x6061].raw == 9
            # RPDO2 carries controlword + target velocity in the drive's EDS: enable it
            # (CiA 301: COB-ID 0x301, bit 31 clear) while the node is pre-operational.
            node.sdo[0x1401][1].raw = 0x300 + NODE
            node.nmt.state = "OPERATIONAL"
        finally:
            network.notifier.stop()
            cfg_bus.shutdown()

    def _channel(self) -> str:
        return self.bus.channel_id  # type: ignore[attr-defined]

    def cycle(self, controlword: int, velocity_m_s: float) -> None:
        """One bus cycle: RPDO2 (0x6040, 0x60FF), SYNC, then wait for TPDO1."""
        target = round(velocity_m_s * INC_PER_M)
        self.bus.send(can.Message(arbitration_id=0x300 + NODE, is_extended_id=False,
                                  data=struct.pack("<Hi", controlword, target)))
        self.bus.send(can.Message(arbitration_id=0x080, is_extended_id=False, data=b""))
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            msg = self.bus.recv(0.5)
            if msg is not None and msg.arbitration_id == 0x180 + NODE:
                self.statusword, self.position_inc, _ = struct.unpack("<Hih", msg.data[:8])
                return
        raise TimeoutError("no TPDO1 after SYNC")

    def close(self) -> None:
        self.bus.shutdown()


def test_my_controller_moves_the_axis(feeddrive_machine) -> None:
    ctl = MyController(feeddrive_machine.channel)
    try:
        ctl.configure()
        for cw in (0x06, 0x07, 0x0F, 0x0F, 0x0F):  # shutdown, switch on, enable operation
            ctl.cycle(cw, 0.0)
        assert ctl.statusword & 0x6F == 0x27  # CiA 402: Operation enabled
        x0 = feeddrive_machine.position_m()
        for _ in range(200):  # 200 ms at 50 mm/s
            ctl.cycle(0x0F, 0.05)
        for _ in range(100):  # and stop
            ctl.cycle(0x0F, 0.0)
    finally:
        ctl.close()
    moved = feeddrive_machine.position_m() - x0
    assert moved == pytest.approx(0.05 * 0.200, rel=0.05)
    assert abs(feeddrive_machine.velocity_m_s()) < 1e-3
    assert feeddrive_machine.faults == []
    assert feeddrive_machine.server.cycles == 305
    assert abs(ctl.position_inc / INC_PER_M - feeddrive_machine.position_m()) < 2e-4


def test_an_out_of_range_setpoint_faults_the_drive_and_stops_the_axis(feeddrive_machine) -> None:
    ctl = MyController(feeddrive_machine.channel)
    try:
        ctl.configure()
        for cw in (0x06, 0x07, 0x0F, 0x0F, 0x0F):
            ctl.cycle(cw, 0.0)
        for _ in range(50):
            ctl.cycle(0x0F, 0.02)
        for _ in range(300):  # a bug in the user's code: 20 m/s, far beyond 0x6080
            ctl.cycle(0x0F, 20.0)
    finally:
        ctl.close()
    assert ctl.statusword & 0x4F == 0x08  # CiA 402: Fault
    assert 0x6320 in feeddrive_machine.emcy_codes
    assert "0x6080" in feeddrive_machine.faults[0].message
    assert abs(feeddrive_machine.velocity_m_s()) < 1e-3  # the fault reaction stopped the axis
