"""pytest plugin: a virtual machine for integration tests of your own controller code.

Installed with the package (entry point ``pytest11``), it gives the fixture
``feeddrive_machine``: a :class:`~cosim.machine.VirtualMachine` (plant FMU and virtual CiA 402
drives) serving on a CAN bus in a background thread, by default the in-process python-can
``virtual`` bus on a channel of its own. Your controller talks to it through python-can alone::

    def test_my_controller(feeddrive_machine):
        bus = can.Bus(interface="virtual", channel=feeddrive_machine.channel,
                      ignore_config=True)
        ...  # NMT, SDO, RPDO + SYNC, read TPDOs: your code
        assert feeddrive_machine.faults == []
        assert abs(feeddrive_machine.position_m() - 0.01) < 1e-5

Choose the machine and the bus with a marker::

    @pytest.mark.feeddrive_machine("rackpinion", bus="socketcan:vcan0", set=["plant.J_m=6e-4"])

The fixture exposes what a test asserts on: positions and velocities of the plant, the
drives' states, their fault log and EMCY codes, the following error 0x60F4, and the frame
counters (ignored frames included).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest


def pytest_configure(config: pytest.Config) -> None:
    """Register the marker."""
    config.addinivalue_line(
        "markers",
        "feeddrive_machine(scenario='ballscrew', bus=None, set=()): the machine the "
        "feeddrive_machine fixture serves",
    )


@dataclass
class MachineFixture:
    """What the ``feeddrive_machine`` fixture hands to a test.

    Attributes
    ----------
    machine : cosim.machine.VirtualMachine
        The served machine.
    server : cosim.machine_server.MachineServer
        The serving thread (``cycles``, ``time_ns``, ``lock``).
    interface, channel : str
        Open your bus with ``can.Bus(interface=interface, channel=channel)``.
    """

    machine: Any
    server: Any
    interface: str
    channel: Any

    def output(self, name: str) -> float:
        """A plant FMU output by name (e.g. ``x_table``, ``v_table``, ``y1``)."""
        with self.server.lock:
            return self.machine.plant.output(name)

    def position_m(self, drive: int = 0) -> float:
        """Load position of a drive's axis (table, carriage or cylinder: its ``x_load`` port
        in the machine file), m."""
        return self.output(self.machine.scenario.axes[drive].ports.x_load)

    def velocity_m_s(self, drive: int = 0) -> float:
        """Load velocity of a drive's axis (its ``v_load`` port), m/s."""
        return self.output(self.machine.scenario.axes[drive].ports.v_load)

    @property
    def drives(self) -> list[Any]:
        """The virtual drives (``state``, ``nmt_state``, ``counters``, ``od``)."""
        return self.machine.drives

    @property
    def states(self) -> list[Any]:
        """CiA 402 state of every drive."""
        return [d.state for d in self.machine.drives]

    @property
    def faults(self) -> list[Any]:
        """Every drive's fault records (time, EMCY code, message naming the value)."""
        return [f for d in self.machine.drives for f in d.fault_log]

    @property
    def emcy_codes(self) -> list[int]:
        """EMCY error codes the drives sent, in order."""
        return [f.code for f in self.faults]

    def following_error_inc(self, drive: int = 0) -> int:
        """Following error actual value 0x60F4 of a drive, increments (CSP)."""
        with self.server.lock:
            return int(self.machine.drives[drive].od.get(0x60F4))


@pytest.fixture
def feeddrive_machine(request: pytest.FixtureRequest) -> Iterator[MachineFixture]:
    """A virtual machine served on a CAN bus for the test (see the module docstring)."""
    from cosim.machine import VirtualMachine, bus_spec_of
    from cosim.machine_server import MachineServer
    from cosim.machines import load_machine

    marker = request.node.get_closest_marker("feeddrive_machine")
    args = marker.args if marker else ()
    kwargs = dict(marker.kwargs) if marker else {}
    scenario_name = args[0] if args else kwargs.get("scenario", "ballscrew")
    overrides = list(kwargs.get("set", ()))
    if kwargs.get("bus"):
        overrides.append(f"bus.spec={kwargs['bus']!r}".replace("'", '"'))
    scenario = load_machine(scenario_name, overrides)
    spec = bus_spec_of(scenario)
    machine = VirtualMachine(scenario, spec)
    server = MachineServer(machine)
    try:
        server.start()
        yield MachineFixture(machine, server, spec.interface, spec.channel)
    finally:
        try:
            server.stop()
        finally:
            machine.close()
