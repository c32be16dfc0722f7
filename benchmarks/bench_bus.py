"""The in-process bus alone: µs per frame sent and received, by transport.

One sender and one receiver on a channel of their own, nothing else on it; each row is the
best of 5 runs of ``--frames`` send + non-blocking receive pairs of an 8-byte classic frame:

* python-can's own ``VirtualBus`` (a ``copy.deepcopy`` of every frame per receiver);
* :class:`drivers.virtual_bus.FastVirtualBus` with ``can.Message`` objects (``send`` /
  ``recv``: a slot-wise copy per receiver);
* the same bus's record port (:class:`drivers.virtual_bus.RecordPort`: one shared tuple per
  frame, the path the project's nodes take every cycle).

The compiled hot path runs when ``cosim build-compiled`` built it (``FEEDDRIVE_COMPILED=0``
measures the Python source). Run from the repository root::

    .venv/bin/python benchmarks/bench_bus.py [--frames 20000]
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import can

from drivers import compiled
from drivers.bus import open_bus
from drivers.virtual_bus import FastVirtualBus

_channels = itertools.count()
RUNS = 5


def _best_us(step: Callable[[], object], frames: int, buses: tuple[can.BusABC, ...]) -> float:
    """The best of :data:`RUNS` runs of ``frames`` calls of ``step``, µs per call; then the
    buses are shut down."""
    try:
        best = float("inf")
        for _ in range(RUNS):
            t0 = time.perf_counter()
            for _ in range(frames):
                step()
            best = min(best, (time.perf_counter() - t0) / frames * 1e6)
        return best
    finally:
        for bus in buses:
            bus.shutdown()


def messages_us(spec: str, frames: int) -> float:
    """µs per ``send(msg)`` + ``recv(0.0)`` between two endpoints of ``spec``."""
    a = open_bus(spec, preserve_timestamps=True)
    b = open_bus(spec)
    msg = can.Message(arbitration_id=0x183, is_extended_id=False, data=bytes(8), timestamp=1.0)

    def step() -> None:
        a.send(msg)
        b.recv(0.0)

    return _best_us(step, frames, (a, b))


def records_us(frames: int) -> float:
    """µs per record-port ``send`` + ``recv(0.0)`` between two fast buses."""
    channel = f"bench-records-{next(_channels)}"
    a = FastVirtualBus(channel=channel, preserve_timestamps=True)
    b = FastVirtualBus(channel=channel, preserve_timestamps=True)
    pa, pb = a.record_port, b.record_port
    data = bytes(8)

    def step() -> None:
        pa.send(0x183, data, 1.0)
        pb.recv(0.0)

    return _best_us(step, frames, (a, b))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=20000, help="send + receive pairs per run")
    args = ap.parse_args()
    rows = [
        ("python-can VirtualBus, can.Message (deepcopy per receiver)",
         messages_us(f"virtual:bench-plain-{next(_channels)}?copy=1", args.frames)),
        ("FastVirtualBus, can.Message (slot-wise copy per receiver)",
         messages_us(f"virtual:bench-fast-{next(_channels)}", args.frames)),
        ("FastVirtualBus record port, shared record", records_us(args.frames)),
    ]
    print(f"in-process bus, one sender and one receiver, 8-byte frames, best of {RUNS} x "
          f"{args.frames}, hot path: {compiled.active()[0]}")
    print(f"{'transport':<62} {'µs/frame':>9}")
    for name, us in rows:
        print(f"{name:<62} {us:9.2f}")


if __name__ == "__main__":
    main()
