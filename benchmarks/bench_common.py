"""What the stack benchmarks share: a "no observers" row with nothing listening on the bus.

A commissioning session opens its bus trace as one more bus on the virtual channel (the
sniffer of :class:`cosim.observers.BusTrace`), so every frame is also delivered to it, and
the bus-load meter reads it. Taking the observers out of the master's list leaves that
delivery in place; :func:`nothing_listening` takes the sniffer's receive queue off the
channel for the timed loop, so the row measures the nodes and the plant alone, and puts it
back afterwards (the frames of that stretch are then missing from the trace, which the
benchmark does not keep).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import can


@contextmanager
def nothing_listening(sniffer: can.BusABC) -> Iterator[None]:
    """Detach ``sniffer`` (a virtual bus peer) from its channel for the ``with`` block.

    Raises
    ------
    TypeError
        If ``sniffer`` is not an in-process virtual bus (its queue is not on a channel).
    """
    channel = getattr(sniffer, "channel", None)
    queue = getattr(sniffer, "queue", None)
    if not isinstance(channel, list) or queue not in channel:
        raise TypeError(f"{sniffer!r} is not a virtual bus peer on a channel")
    channel.remove(queue)
    try:
        yield
    finally:
        channel.append(queue)
