"""Frames as plain records between the in-process nodes of a lockstep run.

On the in-process bus (:class:`drivers.virtual_bus.FastVirtualBus`) a frame that goes from
one of this project's nodes to another does not need to be a :class:`can.Message`: it is
handed over as a :data:`FrameRecord`, a tuple ``(can_id, data, timestamp_s, flags)`` that
every receiver shares (a tuple of an int, :class:`bytes`, a float and an int cannot be
changed, so no receiver needs its own copy). A :class:`can.Message` is built only where
python-can needs one: for a python-can :class:`~can.interfaces.virtual.VirtualBus` on the
same channel, and when a node calls :meth:`~can.BusABC.recv` instead of
:meth:`~drivers.virtual_bus.FastVirtualBus.recv_record`. The bytes, the identifiers, the
timestamps and the order of the frames are the same either way; only the Python objects
that carry them differ.

This module is not compiled with the hot path (:mod:`drivers.compiled`): it subclasses
:class:`queue.SimpleQueue`, a C type.
"""

from __future__ import annotations

import queue

#: ``(can_id, data, timestamp_s, flags)``: the arbitration ID, the payload (:class:`bytes`),
#: the frame time (s; simulation time on a lockstep bus) and the
#: :data:`drivers.frame_log.FLAG_EXTENDED` ... :data:`~drivers.frame_log.FLAG_RX` bits of
#: the frame as its receiver sees it.
FrameRecord = tuple[int, bytes, float, int]


class RecordQueue(queue.SimpleQueue):  # type: ignore[type-arg]
    """The receive queue of a :class:`~drivers.virtual_bus.FastVirtualBus`: it takes
    :data:`FrameRecord` tuples from the other fast buses on its channel and
    :class:`can.Message` objects from python-can's own virtual buses, in arrival order.

    Its type is what tells a sender that the receiver takes records; every other queue on
    a channel (python-can's :class:`~can.interfaces.virtual.VirtualBus` has a
    :class:`queue.Queue`) gets a :class:`can.Message` of its own.
    """


__all__ = ["FrameRecord", "RecordQueue"]
