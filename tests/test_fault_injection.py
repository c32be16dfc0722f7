"""Seeded fault injection on the in-process bus (``[bus.faults]``).

Every test runs a real :class:`CommissioningSession` of the ballscrew (CSV, enabled, a
velocity program) with ``[bus.faults]`` rules from the scenario, and checks the fault's
effect on the drive and the CNC, that no node crashed (the axis stays Operation enabled and
follows the program) and that the recording holds every cycle up to the last one.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
import pytest

from cosim.commissioning.session import CommissioningSession
from cosim.errors import ScenarioError
from cosim.rerun_read import read_recording
from cosim.scenario import load_scenario
from drivers.cia402 import OperationMode
from drivers.fault_bus import FaultInjector, FaultKind, FaultRule, FaultyBus, InjectedFault

#: Bus cycle the rules start in; bring-up and enabling take fewer cycles (checked).
FROM_CYCLE = 100
#: Cycles of the velocity program after enabling.
N_CYCLES = 150
CYCLE_NS = 1_000_000
#: Velocity ramp of the program, m/s per bus cycle (a new target every cycle, so a target
#: the drive did not latch is visible in 0x60FF).
RAMP_M_S_PER_CYCLE = 1e-4
OBJ_TARGET_VELOCITY = 0x60FF  # CiA 402 target velocity, inc/s


def _rules(*rules: dict[str, object]) -> str:
    """A ``--set`` override for ``bus.faults.rules`` (TOML inline tables)."""
    def value(v: object) -> str:
        return f'"{v}"' if isinstance(v, str) else str(v).lower() if isinstance(v, bool) else str(v)

    tables = ["{" + ", ".join(f"{k} = {value(v)}" for k, v in r.items()) + "}" for r in rules]
    return "bus.faults.rules=[" + ", ".join(tables) + "]"


@dataclass
class Run:
    """What one faulted run left behind, per program cycle (index 0: first program cycle)."""

    cycle: np.ndarray  # injector cycle number (SYNCs sent) of each program cycle
    drive_target: np.ndarray  # 0x60FF latched by the drive after the cycle, inc/s
    program_target: np.ndarray  # what the CNC sent in the cycle, inc/s
    syncs: np.ndarray  # drive counters after the cycle
    rpdos: np.ndarray
    tpdos: np.ndarray
    rpdo_too_short: np.ndarray
    cnc_actual_time_s: np.ndarray  # time stamp of the CNC's actual values after the cycle
    cycle_end_ns: np.ndarray
    session: CommissioningSession
    faults: FaultInjector | None
    cnc_bus: can.BusABC
    emcy_codes: list[int]
    missed_syncs: int
    end_ns: int
    recording: dict[str, tuple[np.ndarray, np.ndarray]]


def _run(tmp_path: Path, *overrides: str) -> Run:
    """Configure CSV, enable, stand still up to cycle FROM_CYCLE - 10, then run the velocity
    ramp cycle by cycle; stop and read the recording back."""
    sc = load_scenario("ballscrew", list(overrides))
    with CommissioningSession(sc, tmp_path, entity="/ballscrew/x", blueprint_images=[],
                              total_sim_s=1.0, progress=False) as s:
        s.configure(OperationMode.CSV)
        s.enable()
        clock = s.master.clock
        done = clock.time_ns // CYCLE_NS  # cycles so far = SYNCs the CNC sent
        assert done < FROM_CYCLE - 10  # the rules act during the program only
        s.run(FROM_CYCLE - 10 - done)
        drive, axis = s.machine.drive, s.cnc.axis
        m_per_inc = axis.config.m_per_inc
        t0 = clock.time_ns
        c = drive.counters
        rows: list[tuple[float, ...]] = []

        def ramp(t_ns: int, actual: object) -> float:
            return RAMP_M_S_PER_CYCLE * ((t_ns - t0) // CYCLE_NS + 1)

        for _ in range(N_CYCLES):
            s.run(1, ramp)
            rows.append((
                clock.time_ns // CYCLE_NS,  # number of this cycle's SYNC (1 = first)
                int(drive.od.get(OBJ_TARGET_VELOCITY)),
                round(s.cnc.target / m_per_inc),
                c.syncs, c.rpdos, c.tpdos, c.rpdo_too_short,
                s.cnc.axis.actual.time_s,
                clock.time_ns,
            ))
            assert s.cnc.enabled, "the drive left Operation enabled"
        end_ns = clock.time_ns
        missed = s.master.missed_syncs
        emcy = [m.code for m in s.cnc.axis.emcy]
        s.stop()
    cols = list(zip(*rows, strict=True))
    recording = read_recording(tmp_path / "recording.rrd", "/ballscrew/**")
    return Run(
        cycle=np.array(cols[0]), drive_target=np.array(cols[1]),
        program_target=np.array(cols[2]), syncs=np.array(cols[3]), rpdos=np.array(cols[4]),
        tpdos=np.array(cols[5]), rpdo_too_short=np.array(cols[6]),
        cnc_actual_time_s=np.array(cols[7]), cycle_end_ns=np.array(cols[8]), session=s,
        faults=s.machine.faults, cnc_bus=s.cnc_bus, emcy_codes=emcy, missed_syncs=missed,
        end_ns=end_ns, recording=recording,
    )


def _assert_recording_complete(run: Run) -> None:
    """The recording holds one sample per cycle up to the very last one, and the move."""
    t, v = run.recording["/ballscrew/x/velocity"]
    assert t[-1] == run.end_ns
    assert np.all(np.diff(t) == CYCLE_NS)  # no cycle missing, none twice
    # the ramp ends at N_CYCLES * 0.1 mm/s = 15 mm/s; the axis follows within 1 mm/s
    assert v[-1] == pytest.approx(N_CYCLES * RAMP_M_S_PER_CYCLE, abs=1e-3)


def _axis_signals(run: Run) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    return {k: v for k, v in run.recording.items() if k.startswith("/ballscrew/x/")}


def _assert_identical(a: dict[str, tuple[np.ndarray, np.ndarray]],
                      b: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
    assert a.keys() == b.keys() and a
    for key in a:
        assert np.array_equal(a[key][0], b[key][0]), key
        assert a[key][1].tobytes() == b[key][1].tobytes(), key  # bit for bit, NaN included


def _k(run: Run, rpdo: bool = False) -> int:
    """Index of the program cycle whose SYNC number is FROM_CYCLE (``rpdo``: FROM_CYCLE + 1:
    the RPDOs for SYNC n + 1 are sent in cycle n, after SYNC n, so the first RPDO a rule
    from FROM_CYCLE on hits is the one for SYNC FROM_CYCLE + 1)."""
    (idx,) = np.flatnonzero(run.cycle == FROM_CYCLE + (1 if rpdo else 0))
    return int(idx)


@pytest.fixture(scope="module")
def baseline(tmp_path_factory: pytest.TempPathFactory) -> Run:
    """The same run without ``[bus.faults]`` (no injector, the buses are not wrapped)."""
    return _run(tmp_path_factory.mktemp("baseline"))


# ----------------------------------------------------------------------------- the faults


def test_fault_free_run_latches_every_target(baseline: Run) -> None:
    # The reference the fault tests rely on: at every SYNC the drive latches the target the
    # CNC sent just before it, and the CNC's actual values carry this cycle's SYNC time.
    assert baseline.faults is None
    assert np.array_equal(baseline.drive_target, baseline.program_target)
    assert np.all(np.diff(baseline.syncs) == 1)
    sync_s = (baseline.cycle_end_ns - CYCLE_NS) * 1e-9
    assert np.array_equal(baseline.cnc_actual_time_s, sync_s)
    assert baseline.missed_syncs == 0
    _assert_recording_complete(baseline)


def test_lost_sync_skips_the_cycles_targets_and_the_run_goes_on(tmp_path: Path) -> None:
    run = _run(tmp_path, _rules({"kind": "drop", "function": "sync", "frames": [0],
                                 "from_cycle": FROM_CYCLE}))
    k = _k(run)
    assert run.faults is not None
    assert run.faults.counters.dropped == 1
    assert run.faults.log == [InjectedFault(FROM_CYCLE, FaultKind.DROP, 0x080, "cnc")]
    assert run.missed_syncs == 1  # the master counted it and still stepped the plant
    # the drive saw one SYNC fewer: none in cycle k, one in every other cycle
    assert run.syncs[k] == run.syncs[k - 1]
    assert run.syncs[-1] - run.syncs[0] == N_CYCLES - 2
    # ... so it did not latch cycle k's target (0x60FF keeps cycle k-1's) and sent no TPDO
    assert run.rpdos[k] == run.rpdos[k - 1] + 1  # the RPDO itself was received
    assert run.drive_target[k] == run.program_target[k - 1] != run.program_target[k]
    assert run.tpdos[k] == run.tpdos[k - 1]
    assert run.cnc_actual_time_s[k] == run.cnc_actual_time_s[k - 1]  # CNC: no fresh values
    # the next SYNC latches the newest target again
    assert run.drive_target[k + 1] == run.program_target[k + 1]
    assert np.array_equal(np.delete(run.drive_target, k), np.delete(run.program_target, k))
    _assert_recording_complete(run)


def test_late_tpdo_is_counted_by_the_cnc_and_the_drive_keeps_its_setpoints(
    tmp_path: Path, baseline: Run
) -> None:
    n_tpdo = len(baseline.session.cnc.axis.config.tpdos)  # every TPDO of one SYNC is late
    run = _run(tmp_path, _rules({"kind": "delay", "function": "tpdo",
                                 "frames": list(range(n_tpdo)), "delay_cycles": 1,
                                 "from_cycle": FROM_CYCLE}))
    k = _k(run)
    assert run.faults is not None
    c = run.faults.counters
    assert (c.delayed, c.released, run.faults.held) == (n_tpdo, n_tpdo, 0)
    # CNC side: the late TPDOs arrived one cycle late, with the older SYNC's time stamp
    assert isinstance(run.cnc_bus, FaultyBus)
    assert run.cnc_bus.late_tpdos == n_tpdo
    assert run.cnc_actual_time_s[k] == run.cnc_actual_time_s[k - 1]  # stale in cycle k
    sync_s = (run.cycle_end_ns - CYCLE_NS) * 1e-9
    assert np.array_equal(np.delete(run.cnc_actual_time_s, k), np.delete(sync_s, k))
    # drive side: unaffected, it latched every setpoint the CNC sent, SYNC by SYNC
    assert np.all(np.diff(run.syncs) == 1) and run.missed_syncs == 0
    assert np.array_equal(run.drive_target, run.program_target)
    _assert_recording_complete(run)


def test_late_rpdo_drive_holds_its_last_setpoint(tmp_path: Path) -> None:
    run = _run(tmp_path, _rules({"kind": "delay", "function": "rpdo", "frames": [0],
                                 "delay_cycles": 1, "from_cycle": FROM_CYCLE}))
    k = _k(run, rpdo=True)
    assert run.faults is not None
    assert (run.faults.counters.delayed, run.faults.counters.released) == (1, 1)
    # CiA 402: without a new RPDO before the SYNC the target object keeps its last value
    assert run.rpdos[k] == run.rpdos[k - 1]
    assert run.drive_target[k] == run.program_target[k - 1] != run.program_target[k]
    # the late frame missed its SYNC and is overwritten by the next cycle's target
    assert run.drive_target[k + 1] == run.program_target[k + 1]
    assert run.program_target[k] not in run.drive_target
    assert run.rpdos[-1] - run.rpdos[0] == N_CYCLES - 1  # it did arrive, one cycle late
    assert np.all(np.diff(run.syncs) == 1)
    _assert_recording_complete(run)


def test_duplicated_rpdo_is_harmless_and_counted(tmp_path: Path, baseline: Run) -> None:
    run = _run(tmp_path, _rules({"kind": "duplicate", "function": "rpdo",
                                 "frames": [0, 1, 2, 3, 4], "from_cycle": FROM_CYCLE}))
    k = _k(run, rpdo=True)
    assert run.faults is not None and run.faults.counters.duplicated == 5
    assert run.rpdos[k + 4] - run.rpdos[k - 1] == 10  # the drive got each one twice ...
    assert np.all(np.diff(run.syncs) == 1)
    assert np.array_equal(run.drive_target, run.program_target)  # ... latched once per SYNC
    # and the axis did exactly what it did without the duplicates, bit for bit
    _assert_identical(_axis_signals(run), _axis_signals(baseline))
    _assert_recording_complete(run)


def test_corrupted_dlc_is_ignored_counted_and_reported_by_emcy(tmp_path: Path) -> None:
    run = _run(tmp_path, _rules({"kind": "corrupt_dlc", "function": "rpdo", "frames": [0],
                                 "from_cycle": FROM_CYCLE}))
    k = _k(run, rpdo=True)
    assert run.faults is not None and run.faults.counters.corrupted == 1
    assert run.rpdo_too_short[k] == run.rpdo_too_short[k - 1] + 1
    assert run.rpdo_too_short[-1] == run.rpdo_too_short[k]  # only that one
    assert run.rpdos[k] == run.rpdos[k - 1]  # not taken as an RPDO ...
    assert run.drive_target[k] == run.program_target[k - 1]  # ... the last target held
    assert run.drive_target[k + 1] == run.program_target[k + 1]
    # CiA 301 EMCY 0x8210 "PDO not processed due to length error", then the error reset
    # (0x0000) when the next RPDO of the right length arrives
    assert run.emcy_codes == [0x8210, 0x0000]
    _assert_recording_complete(run)


# ----------------------------------------------------------------------------- determinism

_RANDOM_FAULTS = _rules(
    {"kind": "drop", "function": "sync", "probability": 0.03, "from_cycle": FROM_CYCLE},
    {"kind": "delay", "function": "tpdo", "probability": 0.05, "delay_cycles": 2,
     "from_cycle": FROM_CYCLE},
    {"kind": "duplicate", "function": "rpdo", "probability": 0.05, "from_cycle": FROM_CYCLE},
    {"kind": "corrupt_dlc", "function": "rpdo", "probability": 0.03, "from_cycle": FROM_CYCLE},
)


def test_same_seed_gives_identical_runs(tmp_path: Path, baseline: Run) -> None:
    a = _run(tmp_path / "a", "bus.faults.seed=7", _RANDOM_FAULTS)
    b = _run(tmp_path / "b", "bus.faults.seed=7", _RANDOM_FAULTS)
    c = _run(tmp_path / "c", "bus.faults.seed=8", _RANDOM_FAULTS)
    assert a.faults is not None and b.faults is not None and c.faults is not None
    kinds = {f.kind for f in a.faults.log}
    assert kinds == set(FaultKind)  # every kind was injected at least once
    assert a.faults.log == b.faults.log
    _assert_identical(a.recording, b.recording)
    assert c.faults.log != a.faults.log  # the seed matters
    assert a.missed_syncs == a.faults.counters.dropped
    assert isinstance(a.cnc_bus, FaultyBus)
    assert a.cnc_bus.late_tpdos == a.faults.counters.delayed
    _assert_recording_complete(a)


# ----------------------------------------------------------------------------- the parts


def test_bad_fault_rule_in_a_scenario_is_named() -> None:
    with pytest.raises(ScenarioError, match="fault kind 'smash' unknown"):
        load_scenario("ballscrew", [_rules({"kind": "smash"})])
    with pytest.raises(ScenarioError, match="function 'pdo' unknown"):
        load_scenario("ballscrew", [_rules({"kind": "drop", "function": "pdo"})])
    with pytest.raises(ScenarioError, match="probability = 1.5"):
        load_scenario("ballscrew", [_rules({"kind": "drop", "probability": 1.5})])


def test_release_on_a_closed_bus_is_counted_not_raised() -> None:
    channel = "fault-injection-unit"
    sender = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    receiver = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    injector = FaultInjector([FaultRule("delay", cob_id=0x181, probability=1.0,
                                        delay_cycles=2)], seed=1)
    bus = injector.wrap(sender, "drive 1")
    try:
        bus.send(can.Message(arbitration_id=0x181, data=b"\x01\x02", is_extended_id=False))
        injector.tick()
        assert receiver.recv(0.0) is None  # still held after one cycle
        bus.send(can.Message(arbitration_id=0x181, data=b"\x03", is_extended_id=False))
        injector.tick()
        first = receiver.recv(0.0)
        assert first is not None and bytes(first.data) == b"\x01\x02"
        bus.shutdown()
        injector.tick()  # the second frame is due now, on a closed bus
        assert injector.counters.release_failed == 1
        assert injector.counters.released == 1
    finally:
        bus.shutdown()
        receiver.shutdown()
