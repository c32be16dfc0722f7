"""The per-cycle signal recorder: samples kept across its fixed-size blocks, streamed in
chunks exactly as recorded."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.clock import TickClock
from cosim.errors import CosimError
from cosim.observers import _CHUNK, SignalRecorder


class _Master:
    def __init__(self) -> None:
        self.clock = TickClock(tick_ns=125_000, cycle_ns=1_000_000)


def test_recorder_keeps_every_sample_across_blocks_and_streams_them_once() -> None:
    master = _Master()
    k = [0]

    def sample() -> tuple[float, float]:
        return float(k[0]), -0.5 * k[0]

    rec = SignalRecorder(["/a", "/b"], sample)
    streamed_t, streamed_a = [], []
    n = 2 * _CHUNK + 123  # three blocks
    for i in range(n):
        k[0] = i
        master.clock.advance_cycle()
        rec.on_cycle(master)  # type: ignore[arg-type]
        if i % 1000 == 999 or i == n - 1:
            t, values = rec.take_new()
            streamed_t.append(t)
            streamed_a.append(values["/a"])
    expected = np.arange(n, dtype=float)
    assert np.array_equal(rec.values("/a"), expected)
    assert np.array_equal(rec.values("/b"), -0.5 * expected)
    assert np.array_equal(rec.t_ns, (np.arange(n) + 1) * 1_000_000)
    # the chunks handed out are every sample once, in order
    assert np.array_equal(np.concatenate(streamed_a), expected)
    assert np.array_equal(np.concatenate(streamed_t), rec.t_ns)
    assert rec.take_new()[0].size == 0
    assert set(rec.as_dict()) == {"/a", "/b"}


def test_decimation_records_every_nth_cycle() -> None:
    master = _Master()
    rec = SignalRecorder(["/x"], lambda: (1.0,), decimate=3)
    for _ in range(10):
        master.clock.advance_cycle()
        rec.on_cycle(master)  # type: ignore[arg-type]
    assert np.array_equal(rec.t_ns, np.array([3, 6, 9]) * 1_000_000)


def test_a_sample_that_does_not_fit_is_refused_and_the_samples_before_it_stay() -> None:
    """A sample with the wrong number of values, or a value that is no number, raises a
    CosimError naming it; the recorder keeps every sample before it, aligned, and goes on
    recording."""
    master = _Master()
    bad: list[tuple[object, ...]] = []

    def sample() -> tuple[object, ...]:
        return bad.pop() if bad else (1.0, 2.0)

    rec = SignalRecorder(["/a", "/b"], sample)  # type: ignore[arg-type]
    for _ in range(3):
        master.clock.advance_cycle()
        rec.on_cycle(master)  # type: ignore[arg-type]
    for wrong, words in (((1.0,), "1 values for 2 signals"), ((5.0, "x"), "must be real")):
        bad.append(wrong)
        with pytest.raises(CosimError, match=f"does not fit the recorder: .*{words}"):
            rec.record(master.clock.time_ns + 1)
    assert rec.count == 3 and rec.last("/b") == 2.0
    master.clock.advance_cycle()
    rec.on_cycle(master)  # type: ignore[arg-type]
    assert np.array_equal(rec.values("/a"), [1.0] * 4)
    assert np.array_equal(rec.values("/b"), [2.0] * 4)
    assert np.array_equal(rec.t_ns, np.arange(1, 5) * 1_000_000)
