"""``cosim replay``: play one side of a recorded CAN trace, check what the other side answers.

A bus trace (``bus.log`` of a :class:`~cosim.commissioning.session.CommissioningSession`,
``cosim machine``'s trace, or any python-can log) holds two conversations interleaved: what
the controller sent and what the drives answered. Replay is a regression test of one side
against the recording of the other:

* ``cosim replay --to machine SCENARIO TRACE`` plays the **controller side** into a fresh
  virtual machine of SCENARIO and compares what its drives send with the drive side of the
  recording (a check of drive firmware, plant or gains against a reference run);
* ``cosim replay --to cnc TRACE --bus SPEC`` plays the **drive side** for a CNC under test on
  a bus: it waits for each recorded controller frame, compares it with the one received, and
  answers with the drive frames that followed it in the recording (a check of CNC code
  against a recorded machine).

The two sides (:func:`frame_side`)
----------------------------------
Frames are attributed by COB-ID, CiA 301 predefined connection set: the controller sends
NMT 0x000, SYNC 0x080, RPDO1..4 0x200/0x300/0x400/0x500 + node, SDO requests 0x600 + node
and its own heartbeat 0x700 + CNC node-ID (``DriveConfig.cnc_node_id``); the drives send
EMCY 0x080 + node, TPDO1..4 0x180/0x280/0x380/0x480 + node, SDO responses 0x580 + node,
boot-up and heartbeat 0x700 + node. Anything else (TIME 0x100, LSS, node 0 of a per-node
function, extended, remote or error frames, a node the scenario has no drive for) is not
guessed: it is counted and listed as *unattributed* and not played.

The model
---------
The trace is cut into *segments* (:func:`split_trace`): a run of controller frames and the
run of drive frames that followed it. A lockstep run writes exactly this structure: in one
bus cycle the CNC sends its RPDOs, queued SDO requests and the SYNC, then the drives answer
(heartbeat when due, SDO answers, TPDOs, EMCY after the plant step). During a bring-up each
SDO request and its answer form a segment. Drive frames before the first controller frame
(the boot-ups, when the trace listened before the drives booted) are the *pre-roll*.

In-process replay to a machine is lockstep, with no thread: for each segment the recorded
controller frames are sent in order on a fresh virtual channel; after each SYNC every drive
is polled, the plant is stepped one bus cycle and every drive runs ``after_cycle``, in the
order of :class:`cosim.master.LockstepMaster`; controller frames after the segment's last
SYNC (bring-up SDO, NMT) are handed to the drives with a poll at the current cycle time, as
``cosim machine`` does. Then the frames the drives sent are compared, position by position,
with the drive frames of the recorded segment.

"Identical" means: the same number of drive frames in every segment, and each with the same
COB-ID, frame type (extended, remote, error), DLC and data bytes. Heartbeats are the one
exception to "in its segment": they are paced by time, and a drive sends a due heartbeat
when it is polled, which the lockstep master does after the CNC's frames of the cycle and
``cosim machine`` right after the previous cycle. So heartbeats are matched per node in
order, NMT state byte and count exact, within one cycle of the recorded one (a heartbeat of
the trace's last cycle that only one side sent is counted apart). Timestamps are ignored:
they are simulation time in a lockstep trace but reception time on a kernel bus, .log keeps
only microseconds, and the bytes already carry everything the other side can act on. The
replay keeps its own integer clock (one bus cycle per SYNC, as the master does). A run is a
pure function of scenario and frames, so a replay of an unchanged machine is bit-identical;
a changed plant parameter or gain shows up at the first TPDO whose value it changes.

What cannot be replayed
-----------------------
* What never crossed the bus: the drive's measuring-function trace (fetched from the drive's
  buffer, not by SDO), the plant's own states, the CNC's internal position loop.
* Fault injection (``[bus.faults]``): the injector would act a second time on the replay;
  such scenarios are refused.
* A recording from a :class:`~cosim.commissioning.session.CommissioningSession` answers its
  bring-up SDO from the drive's ``serving()`` thread, which sends no heartbeat; the replay
  polls instead (like ``cosim machine``). A re-configuration that falls exactly on a due
  heartbeat would show that heartbeat one segment early (reported as a mismatch, not hidden).
* Over a real bus (``--bus``) the replay waits for the recorded number of drive frames per
  segment (bounded by ``--timeout-s``); a machine that sends an extra frame shifts it into the
  next segment, where it is reported. The pre-roll (boot-ups) is not compared there: the
  machine booted before the replay started.

Exit codes: 0 identical, 1 mismatches found (or the other side fell silent), 2 bad usage or
trace; ``replay.json`` in ``--out`` (default ``results/replay``) holds the counts and the
first mismatches.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from cosim.exit_codes import EXIT_CHECK_FAILED, EXIT_CODES_HELP, EXIT_OK, EXIT_USAGE
from cosim.replay.compare import (
    Mismatch,
    ReplayResult,
)
from cosim.replay.play import (
    replay_to_cnc,
    replay_to_machine,
)
from cosim.replay.trace import (
    EMCY_BASE,
    HEARTBEAT_BASE,
    MISMATCHES_LISTED,
    NMT_COB_ID,
    RPDO_BASES,
    SDO_RX_BASE,
    SDO_TX_BASE,
    SYNC_COB_ID,
    TIME_COB_ID,
    TPDO_BASES,
    ReplayError,
    Segment,
    Side,
    SplitTrace,
    TraceFileError,
    TraceFrame,
    default_cnc_node_id,
    describe_cob_id,
    frame_side,
    read_trace,
    split_trace,
)

__all__ = [
    "EMCY_BASE",
    "HEARTBEAT_BASE",
    "MISMATCHES_LISTED",
    "NMT_COB_ID",
    "RPDO_BASES",
    "SDO_RX_BASE",
    "SDO_TX_BASE",
    "SYNC_COB_ID",
    "TIME_COB_ID",
    "TPDO_BASES",
    "Mismatch",
    "ReplayError",
    "ReplayResult",
    "Segment",
    "Side",
    "SplitTrace",
    "TraceFileError",
    "TraceFrame",
    "default_cnc_node_id",
    "describe_cob_id",
    "frame_side",
    "read_trace",
    "register",
    "replay_to_cnc",
    "replay_to_machine",
    "run_replay_command",
    "split_trace",
]

# ---------------------------------------------------------------------------------- CLI


def register(
    subparsers: argparse._SubParsersAction,  # type: ignore[type-arg]
    load_machine: Any,
) -> None:
    """Add the ``replay`` subcommand; ``load_machine`` is the machine-file loader it uses
    (:func:`cosim.machines.load_machine`: the CLI composes the layers).

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers()`` returned in :func:`cosim.cli.build_parser`.
    """
    p = subparsers.add_parser(
        "replay", help="play one side of a recorded CAN trace, check the other (regression)",
        epilog=EXIT_CODES_HELP + "\nreplay: 0 identical, 1 mismatches found, 2 bad usage or trace",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        usage="cosim replay --to machine SCENARIO TRACE [--bus SPEC] [options]\n"
        "       cosim replay --to cnc TRACE --bus SPEC [options]",
        description="""\
--to machine SCENARIO TRACE: play the controller frames of TRACE into a fresh
  virtual machine of SCENARIO (lockstep, in-process; or onto --bus, where a machine
  serves) and compare the drives' frames with the recording: COB-ID, DLC and data
  bytes, segment by segment; timestamps are not compared.
--to cnc TRACE --bus SPEC: play the recorded drive frames for a CNC under test on
  SPEC, comparing each controller frame it sends with the recording.
Writes replay.json (counts, first mismatches) to --out.""",
    )
    p.add_argument("--to", choices=["machine", "cnc"], required=True,
                   help="the side under test")
    p.add_argument("inputs", nargs="+", metavar="SCENARIO|TRACE",
                   help="machine: scenario name or TOML file, then the trace; cnc: the trace")
    p.add_argument("--bus", help="python-can interface[:channel], e.g. socketcan:vcan0 "
                   "(required with --to cnc)")
    p.add_argument("--allow-network-bus", action="store_true",
                   help="allow a --bus whose frames leave this machine (udp_multicast, "
                   "socketcand, a serial URL to another host)")
    p.add_argument("--out", default="results/replay",
                   help="folder for replay.json (default results/replay)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario or plant value, e.g. plant.J_m=6e-4 (repeatable)")
    p.add_argument("--cnc-node", type=lambda s: int(s, 0), default=None, metavar="ID",
                   help="node-ID of the controller's heartbeat (default 0x7F)")
    p.add_argument("--timeout-s", type=float, default=1.0,
                   help="longest wait for the other side's frames on a bus, s (default 1)")
    p.set_defaults(func=run_replay_command, load_machine=load_machine)


def run_replay_command(args: argparse.Namespace) -> int:
    """The ``cosim replay`` command: returns 0 identical, 1 mismatches, 2 bad usage/trace.

    Raises
    ------
    cosim.errors.ScenarioError
        If the scenario does not load (``cosim`` maps it to exit code 2).
    """
    import sys

    try:
        result = _run(args)
    except ReplayError as err:
        print(f"cosim replay: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    from cosim.json_out import write_json

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "replay.json", result.to_json())  # strict JSON, atomically
    print(result.text_summary())
    print(f"summary written to {out / 'replay.json'}")
    return EXIT_OK if result.identical else EXIT_CHECK_FAILED


def _run(args: argparse.Namespace) -> ReplayResult:
    if args.cnc_node is not None and not 1 <= args.cnc_node <= 127:
        raise ReplayError(f"--cnc-node {args.cnc_node} is outside 1..127")
    if not (math.isfinite(args.timeout_s) and args.timeout_s > 0):
        raise ReplayError(f"--timeout-s {args.timeout_s} must be > 0")
    if args.bus:
        from cosim.errors import ScenarioError
        from cosim.scenario_build import refuse_network_bus

        try:
            refuse_network_bus(args.bus, "--bus", allowed=args.allow_network_bus,
                               how_to_allow="--allow-network-bus")
        except ScenarioError as err:
            raise ReplayError(str(err)) from None
    if args.to == "machine":
        if len(args.inputs) != 2:
            raise ReplayError(f"--to machine takes SCENARIO TRACE, got {args.inputs}")
        scenario = args.load_machine(args.inputs[0], args.set)
        return replay_to_machine(scenario, args.inputs[1], bus=args.bus,
                                 cnc_node_id=args.cnc_node, timeout_s=args.timeout_s)
    if len(args.inputs) != 1:
        raise ReplayError(f"--to cnc takes one TRACE, got {args.inputs}")
    if not args.bus:
        raise ReplayError("--to cnc needs --bus SPEC: the bus the CNC under test is on")
    if args.set:
        raise ReplayError(f"--set {args.set} has no scenario to act on with --to cnc")
    return replay_to_cnc(args.inputs[0], args.bus, cnc_node_id=args.cnc_node,
                         timeout_s=args.timeout_s)
