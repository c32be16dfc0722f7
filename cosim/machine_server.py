"""A virtual machine serving a controller that is not ours: plant and drives as CAN nodes.

:class:`MachineServer` runs a :class:`~cosim.machine.VirtualMachine` in a thread of its own.
The drives answer whatever arrives on the bus (NMT, SDO, RPDOs) and, on each SYNC, send their
TPDOs, take their targets and step the plant one bus cycle: the controller's SYNC paces the
run (lockstep across threads; the same loop serves across processes on SocketCAN). The
controller under test needs nothing but python-can (and canopen, if it likes) on its side.

**Real time** (``realtime=True``): the machine also keeps its own clock, as real drives do.
When no SYNC has come 1.5 bus cycles after the last one, it runs the cycle without it
(:meth:`~drivers.virtual_drive.VirtualServoDrive.local_cycle`: no TPDOs, the setpoint held),
and then one such cycle per bus cycle of wall time. A controller that falls silent is thus
caught by the drives' heartbeat consumer (0x1016) and the axis stops within the consumer
time. In lockstep (the default) a silent controller simply freezes the simulation.

Lifecycle: construct, :meth:`MachineServer.start`, let the controller run, then
:meth:`MachineServer.stop` (also as a context manager), which joins the thread and re-raises
an error the loop met.

**Signals** (``cosim machine``): :func:`machine_signals` records what the plant does, each
drive's FMU output ports and statusword, after every served cycle (``on_cycle``), streamed
block by block to ``signals.arrow`` (:mod:`cosim.signals`): the memory stays flat however
long the machine is served, ``[output] signal_decimation`` thins the samples and
``[output] ring_buffer_s`` bounds what stays on disk.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Self

from cosim.errors import CosimError
from cosim.machine import VirtualMachine
from cosim.observers import SignalRecorder
from cosim.scenario_sections import PORT_ROLES
from cosim.signals import SignalWriter

#: How long a further drive may see a SYNC after the first one did, s.
SYNC_SKEW_S = 0.5


class MachineServer:
    """Serves a virtual machine on its bus from a background thread.

    Parameters
    ----------
    machine : VirtualMachine
        The machine (plant stepper and drives) to serve; it stays owned by the caller.
    poll_s : float
        How long the loop blocks waiting for a frame before it checks for a stop, s.
    realtime : bool
        Run cycles on the machine's own clock when the SYNC stays away (see above).
    on_poll : callable, optional
        Called from the serving thread after every poll (every served cycle, and at least
        every ``poll_s`` when idle), e.g. a bus trace's ``drain``: a kernel socket that is
        not read often enough drops frames once its buffer (about 280 frames) is full.
    on_cycle : callable, optional
        Called from the serving thread after every served cycle with the simulation time at
        its end, ns, e.g. :meth:`cosim.observers.SignalRecorder.record`.

    Attributes
    ----------
    cycles : int
        Bus cycles (SYNCs) served so far.
    time_ns : int
        Simulation time, ns (``cycles`` × the bus cycle).
    local_cycles : int
        Cycles run without a SYNC (real time only).
    last_sync_ns : int
        Simulation time at the start of the last cycle a SYNC paced, ns (-1: none yet).
    """

    def __init__(
        self, machine: VirtualMachine, poll_s: float = 0.02, *, realtime: bool = False,
        on_poll: Callable[[], None] | None = None,
        on_cycle: Callable[[int], None] | None = None,
    ) -> None:
        self.machine = machine
        self.on_poll = on_poll
        self.on_cycle = on_cycle
        self.poll_s = poll_s
        self.realtime = realtime
        self.local_cycles = 0
        self.last_sync_ns = -1
        self.cycles = 0
        self.time_ns = 0
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    @property
    def lock(self) -> threading.Lock:
        """Held while a cycle is served: take it to read the plant or the drives consistently."""
        return self._lock

    @property
    def running(self) -> bool:
        """True while the serving thread runs (False once it stopped, also on an error)."""
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> MachineServer:
        """Start serving (idempotent)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="machine-server", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        drives = self.machine.drives
        plant = self.machine.plant
        cycle_ns = self.machine.clock.cycle_ns
        cycle_s = cycle_ns * 1e-9
        realtime = self.realtime
        on_cycle = self.on_cycle
        deadline = time.monotonic() + 1.5 * cycle_s
        try:
            while not self._stop.is_set():
                wait_s = self.poll_s
                if realtime:
                    wait_s = max(0.0, min(wait_s, deadline - time.monotonic()))
                # Drive 0 blocks for the next frame; every drive sees every frame (SYNC too).
                seen = [drives[0].poll(self.time_ns, wait_s=wait_s)]
                seen += [drive.poll(self.time_ns) for drive in drives[1:]]
                synced = any(seen)
                if synced and not all(seen):
                    self._await_sync(seen)
                if self.on_poll is not None:
                    self.on_poll()
                if synced:
                    deadline = time.monotonic() + 1.5 * cycle_s
                    self.last_sync_ns = self.time_ns
                elif realtime and time.monotonic() >= deadline:
                    for drive in drives:  # the controller is late or silent: own clock
                        drive.local_cycle(self.time_ns)
                    self.local_cycles += 1
                    deadline += cycle_s
                else:
                    continue
                with self._lock:
                    plant.step_cycle()
                    self.cycles += 1
                    self.time_ns += cycle_ns
                    for drive in drives:
                        drive.after_cycle(self.time_ns)
                if on_cycle is not None:
                    on_cycle(self.time_ns)
        except BaseException as err:  # noqa: BLE001 - re-raised in the caller's thread by stop()
            self._error = err

    def _await_sync(self, seen: list[bool]) -> None:
        """Once one drive saw a SYNC, wait (bounded by :data:`SYNC_SKEW_S`) until the others
        have it too: their copies of the frame may still be on the way (another thread,
        another socket), and a drive that stepped a cycle late would break the lockstep. A
        drive that still has none missed this SYNC (dropped, not operational)."""
        deadline = time.monotonic() + SYNC_SKEW_S
        for i, drive in enumerate(self.machine.drives):
            while not seen[i] and (left := deadline - time.monotonic()) > 0:
                seen[i] = drive.poll(self.time_ns, wait_s=min(left, self.poll_s))

    def stop(self) -> None:
        """Stop and join the thread; re-raise what the serving loop raised.

        Raises
        ------
        CosimError
            If the thread does not stop, or chained to the loop's error.
        """
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            if self._thread.is_alive():
                raise CosimError("the machine server thread did not stop")
            self._thread = None
        if self._error is not None:
            err, self._error = self._error, None
            raise CosimError(f"the machine server stopped with {err!r}") from err

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


#: Unit of each output port role (:data:`cosim.scenario_sections.PORT_ROLES`).
PORT_UNITS: dict[str, str] = {
    "torque_output": "N m", "theta_m": "rad", "omega_m": "rad/s", "x_load": "m",
    "v_load": "m/s", "a_load": "m/s^2", "x_scale": "m",
}


def machine_signals(machine: VirtualMachine, out_dir: Path, *, decimation: int = 1,
                    ring_buffer_s: float = 0.0) -> tuple[SignalRecorder, SignalWriter]:
    """A streaming recorder of a served machine's signals and the file it writes.

    Columns: every output port the machine file names for a drive (by its FMU variable
    name, in ``[[axes]]`` order, each once) and ``statusword_node<N>`` of each drive. Pass
    ``recorder.record`` as the server's ``on_cycle``; after :meth:`MachineServer.stop`,
    ``recorder.flush()`` and ``writer.close()`` write the last block and the footer.

    Parameters
    ----------
    machine : VirtualMachine
        The served machine.
    out_dir : pathlib.Path
        Output folder of ``signals.arrow`` (or of the ring buffer's ``signals/`` parts).
    decimation : int
        Record every ``decimation``-th served cycle.
    ring_buffer_s : float
        Keep only about this much simulated time on disk, s (0: all).
    """
    plant = machine.plant
    columns: dict[str, str] = {}
    index: list[int] = []
    for ax in machine.scenario.axes:
        for role, name in ax.ports.named().items():
            if PORT_ROLES[role] != "output" or name in columns:
                continue
            try:
                index.append(plant.output_index(name))
            except KeyError:  # an output the plant stepper does not read
                continue
            columns[name] = PORT_UNITS.get(role, "")
    drives = machine.drives
    names = [*columns, *(f"statusword_node{d.node_id}" for d in drives)]
    units = {**columns, **{n: "" for n in names[len(columns):]}}

    def sample() -> tuple[float, ...]:
        outputs = plant.outputs  # read from the FMU once per cycle
        return (*(float(outputs[i]) for i in index), *(float(d.statusword) for d in drives))

    recorder = SignalRecorder(names, sample, decimation, keep=False)
    writer = SignalWriter(out_dir, names, units, ring_buffer_s=ring_buffer_s, metadata={
        "machine": machine.scenario.machine.name, "entity": f"/{machine.scenario.machine.name}",
        "bus_cycle_ns": str(machine.clock.cycle_ns), "decimation": str(decimation),
    })
    recorder.add_listener(writer.write)
    return recorder, writer
