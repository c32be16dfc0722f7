"""The real-time pacer: schedule, jitter statistics and overruns (no timing goal asserted:
those are measured in benchmarks/bench_realtime.py)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from cosim.errors import CosimError
from cosim.realtime import RealtimePacer


def test_paced_cycles_keep_the_schedule() -> None:
    pacer = RealtimePacer(2_000_000)  # 2 ms
    t0 = time.monotonic_ns()
    for _ in range(26):
        pacer.wait()
    elapsed_ms = (time.monotonic_ns() - t0) * 1e-6
    # 25 periods after the first call: never early (a deadline is never anticipated)
    assert elapsed_ms >= 50.0
    timing = pacer.timing()
    assert timing.cycles == 26 and timing.period_us == 2000.0
    assert min(pacer.jitter_ns) >= 0
    assert timing.jitter_median_us <= timing.jitter_p99_us <= timing.jitter_max_us


def test_an_overrun_is_counted_and_the_schedule_is_re_anchored() -> None:
    pacer = RealtimePacer(1_000_000, spin_ns=0)
    pacer.wait()
    time.sleep(0.0035)  # one cycle's work takes 3.5 periods
    pacer.wait()
    assert pacer.overruns == 1
    late_ns = int(pacer.jitter_ns[-1])
    assert late_ns >= 2_500_000  # started 2.5 periods late, reported as such
    assert pacer.lag_ns == late_ns
    t = time.monotonic_ns()
    pacer.wait()  # no burst to catch up: a whole period after the late start
    assert time.monotonic_ns() - t >= 900_000
    assert pacer.overruns == 1
    assert pacer.timing().work_max_us >= 3500.0
    assert pacer.timing().lag_ms == pytest.approx(late_ns * 1e-6)


def test_resync_starts_a_new_schedule_and_keeps_statistics() -> None:
    pacer = RealtimePacer(1_000_000)
    pacer.wait()
    time.sleep(0.01)  # a pause on purpose (bring-up)
    pacer.resync()
    pacer.wait()
    pacer.wait()
    assert pacer.overruns == 0
    assert pacer.timing().cycles == 3


def test_bad_period() -> None:
    with pytest.raises(CosimError, match="-5"):
        RealtimePacer(-5)


def test_the_statistics_stay_bounded_and_within_half_a_microsecond() -> None:
    """Over a run of any length the pacer keeps a 1 µs histogram and the latest cycles only:
    the median and p99 of 200 000 recorded starts agree with numpy's within 0.5 µs (plus the
    interpolation of numpy's percentile), the maximum exactly."""
    from cosim.realtime import RECENT_CYCLES

    pacer = RealtimePacer(1_000_000)
    jitter = np.random.default_rng(7).gamma(2.0, 20_000.0, 200_000).astype(np.int64)
    jitter[123] = 150_000_000  # one start 150 ms late: beyond the histogram, still the max
    for j in jitter:
        pacer._record(int(j))
    timing = pacer.timing()
    assert timing.cycles == 200_000
    assert timing.jitter_median_us == pytest.approx(np.median(jitter) * 1e-3, abs=0.6)
    assert timing.jitter_p99_us == pytest.approx(np.percentile(jitter, 99) * 1e-3, abs=0.6)
    assert timing.jitter_max_us == 150_000.0
    recent = pacer.jitter_ns
    assert len(recent) == RECENT_CYCLES
    assert np.array_equal(recent, jitter[-RECENT_CYCLES:])
