"""Integer simulation time: ticks, never a float sum (docs/architecture.md "Time").

The base tick is the drive cycle (125 µs, 8 kHz). The bus cycle (CiA 402 0x60C2 and
SYNC period 0x1006) is a whole number of base ticks. Simulation time in ns is always
``tick * tick_ns``; it is kept apart from the wall clock.

The default tick and cycle are the drives' (:mod:`drivers.timebase`); they are re-exported
here, so ``cosim.clock.DRIVE_TICK_NS`` and ``drivers.timebase.DRIVE_TICK_NS`` are one value.
"""

from __future__ import annotations

from dataclasses import dataclass

from cosim.errors import ScenarioError
from drivers.timebase import BUS_CYCLE_NS, DRIVE_TICK_NS


@dataclass
class TickClock:
    """A simulation clock counting drive ticks.

    Parameters
    ----------
    tick_ns : int
        Drive tick in ns.
    cycle_ns : int
        Bus cycle in ns; must be a whole multiple of ``tick_ns``.
    """

    tick_ns: int = DRIVE_TICK_NS
    cycle_ns: int = BUS_CYCLE_NS
    ticks: int = 0

    def __post_init__(self) -> None:
        if self.tick_ns <= 0 or self.cycle_ns <= 0:
            raise ScenarioError(f"tick_ns={self.tick_ns} and cycle_ns={self.cycle_ns} must be > 0")
        if self.cycle_ns % self.tick_ns:
            raise ScenarioError(
                f"bus cycle {self.cycle_ns} ns is not a whole number of drive ticks "
                f"({self.tick_ns} ns)"
            )

    @property
    def ticks_per_cycle(self) -> int:
        """Drive ticks per bus cycle."""
        return self.cycle_ns // self.tick_ns

    @property
    def time_ns(self) -> int:
        """Simulation time, ns."""
        return self.ticks * self.tick_ns

    @property
    def time_s(self) -> float:
        """Simulation time, s (for display and timestamps only)."""
        return self.ticks * self.tick_ns * 1e-9

    @property
    def cycles(self) -> int:
        """Whole bus cycles elapsed."""
        return self.ticks // self.ticks_per_cycle

    def advance_cycle(self) -> None:
        """Advance by one bus cycle."""
        self.ticks += self.ticks_per_cycle


__all__ = ["BUS_CYCLE_NS", "DRIVE_TICK_NS", "TickClock"]
