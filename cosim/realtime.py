"""Real-time pacing of a bus cycle to the wall clock, with its jitter and overruns.

In real-time mode the SYNC producer (our CNC, or the master of an in-process run) starts
cycle *k* at ``t0 + k · T`` of the monotonic clock. :class:`RealtimePacer` waits for that
instant: it sleeps until ``spin_ns`` before it and busy-waits the rest. ``time.sleep``
overshoots by 50–100 µs on a stock Linux kernel, and in a small VM a sleeping vCPU can wake
milliseconds late (measured here: 16 overruns in 20 s with a 600 µs spin, 1 with no sleep at
all), so the scenario's default (``timing.realtime_spin_us``) never sleeps.

It measures, per cycle,

* the **start jitter**: actual start − deadline, µs (≥ 0; a late start is never hidden);
* an **overrun**: the cycle's work ended after the next cycle's deadline. The next cycle
  then starts at once (the lockstep simulation never skips a cycle) and the schedule is
  re-anchored at that start: the following cycles keep the period T again instead of coming
  in a burst to catch up (a drive would see a burst of SYNCs as SYNC jitter). The
  simulation then runs that much behind the wall clock; :attr:`RealtimePacer.lag_ns` sums it.

:class:`CycleTiming` summarises both (median, p99, max, count) for the summary and the
benchmark; nothing is asserted here. The memory stays flat over runs of any length: the
median and the p99 come from a histogram of 1 µs bins up to 100 ms (a start later than that
counts in its last bin; the maximum is exact), and :attr:`RealtimePacer.jitter_ns` holds
the latest :data:`RECENT_CYCLES` cycles.
"""

from __future__ import annotations

import math
import time
from array import array
from dataclasses import dataclass

import numpy as np

from cosim.errors import CosimError

#: Sleep until this long before a deadline, then spin: covers the sleep overshoot (measured
#: on a 2-vCPU VM: median 93 µs, p99 395 µs, max 3.8 ms for a 500 µs sleep).
_SPIN_NS = 600_000
#: Cycles whose start jitter :attr:`RealtimePacer.jitter_ns` keeps (the latest).
RECENT_CYCLES = 65_536
_BIN_NS = 1_000  # histogram bin of the start jitter
_BINS = 100_000  # up to 100 ms; later starts count in the last bin


@dataclass(frozen=True)
class CycleTiming:
    """Timing statistics of a paced run.

    Attributes
    ----------
    cycles : int
        Cycles paced.
    period_us : float
        The cycle period, µs.
    jitter_median_us, jitter_p99_us, jitter_max_us : float
        Start jitter (start − deadline), µs; NaN before the first cycle. Median and p99 to
        0.5 µs (the middle of their 1 µs bin), the maximum exact.
    overruns : int
        Cycles whose work ended after the next deadline.
    work_max_us : float
        Longest work of one cycle (start to the next :meth:`RealtimePacer.wait`), µs.
    lag_ms : float
        How far the overruns put the simulation behind the wall clock, ms.
    """

    cycles: int
    period_us: float
    jitter_median_us: float
    jitter_p99_us: float
    jitter_max_us: float
    overruns: int
    work_max_us: float
    lag_ms: float = 0.0

    def as_dict(self) -> dict[str, float | int]:
        """For summary.json."""
        return {
            "cycles": self.cycles, "period_us": self.period_us,
            "jitter_median_us": self.jitter_median_us, "jitter_p99_us": self.jitter_p99_us,
            "jitter_max_us": self.jitter_max_us, "overruns": self.overruns,
            "work_max_us": self.work_max_us, "lag_ms": self.lag_ms,
        }

    def text(self) -> str:
        """One line for the console."""
        return (
            f"real-time: {self.cycles} cycles of {self.period_us:.0f} µs, start jitter median "
            f"{self.jitter_median_us:.1f} µs, p99 {self.jitter_p99_us:.1f} µs, max "
            f"{self.jitter_max_us:.1f} µs, {self.overruns} overrun(s) ({self.lag_ms:.1f} ms "
            f"behind the wall clock), longest cycle {self.work_max_us:.1f} µs"
        )


class RealtimePacer:
    """Waits for each cycle's deadline on the monotonic clock and records the timing.

    Parameters
    ----------
    period_ns : int
        Cycle period, ns (the bus cycle).
    spin_ns : int
        Busy-wait for the last ``spin_ns`` before a deadline (0: sleep only).

    Raises
    ------
    cosim.errors.CosimError
        If ``period_ns`` is not positive.
    """

    def __init__(self, period_ns: int, spin_ns: int = _SPIN_NS) -> None:
        if period_ns <= 0:
            raise CosimError(f"real-time period {period_ns!r} ns must be > 0")
        self.period_ns = int(period_ns)
        self.spin_ns = int(spin_ns)
        self._t0: int | None = None
        self._k = 0
        self._last_start = 0
        self._recent = np.zeros(RECENT_CYCLES, dtype=np.int64)  # a ring of the latest
        self._hist = array("q", bytes(8 * _BINS))  # counts of 1 µs bins, O(1) per cycle
        self._cycles = 0
        self._jitter_max_ns = 0
        self.overruns = 0
        self.lag_ns = 0
        self._work_max_ns = 0

    def wait(self) -> int:
        """Block until the next cycle's deadline; return the start jitter, ns.

        The first call fixes the schedule (its start is cycle 0's deadline).
        """
        now = time.monotonic_ns()
        if self._t0 is None:
            self._t0 = now
            self._last_start = now
            self._k = 0
            self._record(0)
            return 0
        work = now - self._last_start
        self._work_max_ns = max(self._work_max_ns, work)
        self._k += 1
        deadline = self._t0 + self._k * self.period_ns
        if now > deadline:
            self.overruns += 1  # this cycle starts late: reported, never hidden
            self.lag_ns += now - deadline
            self._t0 = now - self._k * self.period_ns  # re-anchor: no burst of late cycles
        else:
            sleep_ns = deadline - now - self.spin_ns
            if sleep_ns > 0:
                time.sleep(sleep_ns * 1e-9)
            while (now := time.monotonic_ns()) < deadline:
                pass
        self._last_start = now
        jitter = now - deadline
        self._record(jitter)
        return jitter

    def _record(self, jitter_ns: int) -> None:
        self._recent[self._cycles % RECENT_CYCLES] = jitter_ns
        self._hist[min(jitter_ns // _BIN_NS, _BINS - 1)] += 1
        self._cycles += 1
        self._jitter_max_ns = max(self._jitter_max_ns, jitter_ns)

    def resync(self) -> None:
        """Start a new schedule at the next :meth:`wait` (after a pause in which no cycle
        ran on purpose, e.g. the SDO bring-up before the SYNC starts); the statistics so far
        are kept."""
        self._t0 = None

    @property
    def jitter_ns(self) -> np.ndarray:
        """Start jitter of the latest cycles (up to :data:`RECENT_CYCLES`), oldest first, ns
        (a copy)."""
        n = self._cycles
        if n <= RECENT_CYCLES:
            return self._recent[:n].copy()
        k = n % RECENT_CYCLES
        return np.concatenate((self._recent[k:], self._recent[:k]))

    def _quantile_us(self, q: float) -> float:
        """The middle of the histogram bin holding quantile ``q``, µs (within 0.5 µs; capped at
        the maximum)."""
        counts = np.frombuffer(self._hist, dtype=np.int64)
        rank = q * (self._cycles - 1)
        k = int(np.searchsorted(np.cumsum(counts), math.floor(rank) + 1))
        return min((k + 0.5) * _BIN_NS, self._jitter_max_ns) * 1e-3

    def timing(self) -> CycleTiming:
        """The statistics so far (cycle 0, which fixes the schedule, counts with jitter 0)."""
        n = self._cycles
        nan = math.nan
        return CycleTiming(
            cycles=n,
            period_us=self.period_ns * 1e-3,
            jitter_median_us=self._quantile_us(0.5) if n else nan,
            jitter_p99_us=self._quantile_us(0.99) if n else nan,
            jitter_max_us=self._jitter_max_ns * 1e-3 if n else nan,
            overruns=self.overruns,
            work_max_us=self._work_max_ns * 1e-3,
            lag_ms=self.lag_ns * 1e-6,
        )
