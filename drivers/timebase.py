"""The drive's time base: the default drive tick and bus cycle, in integer ns.

The base tick is the drive cycle (125 µs, 8 kHz): the firmware runs once per tick. The bus
cycle (CiA 402 0x60C2 interpolation period, CiA 301 0x1006 SYNC period) is a whole number
of ticks. These are the defaults of the drives and of the co-simulation clock
(:mod:`cosim.clock` re-exports them); time is always ``tick * tick_ns``, never a float sum.
"""

from __future__ import annotations

#: Default drive tick, ns (8 kHz).
DRIVE_TICK_NS = 125_000
#: Default bus cycle, ns (1 kHz).
BUS_CYCLE_NS = 1_000_000

__all__ = ["BUS_CYCLE_NS", "DRIVE_TICK_NS"]
