"""Virtual commissioning jobs: the session (bring-up, measurements, moves over the bus) and
the jobs of the shipped machine types. ``cosim run`` finds a machine's job through its type
(:func:`cosim.machines.run_commissioning`)."""

from __future__ import annotations

from cosim.commissioning.result import CommissioningResult

__all__ = ["CommissioningResult"]
