"""The sections of a machine file (scenario): one typed dataclass per TOML table.

:class:`Scenario` is the whole file: ``[machine]`` (type, plant FMU, firmware path),
``[[axes]]`` (each drive on the bus and its FMU ports), ``[bus]``, ``[timing]``, ``[plant]``,
``[drive]``, ``[cnc]``, ``[experiments]``, ``[output]``, ``[limits]`` and the sections of the
shipped machine types. Each field's range is in its metadata; :mod:`cosim.scenario_build` checks
them, and :mod:`cosim.scenario` loads a file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.errors import ScenarioError

PlantValue = float | int | bool


def _positive(lo: float = 0.0, hi: float = math.inf, inclusive: bool = False) -> dict[str, Any]:
    return {"range": (lo, hi, inclusive)}


@dataclass
class FaultRuleSection:
    """``[[bus.faults.rules]]``: one fault rule (see :class:`drivers.fault_bus.FaultRule`).

    Attributes
    ----------
    kind : str
        ``drop``, ``delay``, ``duplicate`` or ``corrupt_dlc``.
    cob_id : int
        Match only this COB-ID; -1 matches any.
    function : str
        Match only ``sync``, ``rpdo``, ``tpdo``, ``emcy``, ``sdo``, ``heartbeat`` or ``nmt``
        frames; empty matches any.
    probability : float
        Chance in [0, 1] that a matching frame is hit (when ``frames`` is empty).
    frames : list of int
        Exact 0-based indices of the matching frames to hit, counted from ``from_cycle``.
    delay_cycles : int
        Bus cycles a ``delay`` holds the frame.
    dlc : int
        DLC of a ``corrupt_dlc`` frame; -1: one byte fewer than its payload.
    from_cycle : int
        First bus cycle (SYNCs sent since the start) the rule applies in.
    """

    kind: str = "drop"
    cob_id: int = -1
    function: str = ""
    probability: float = field(default=0.0, metadata=_positive(0.0, 1.0, True))
    frames: list[int] = field(default_factory=list)
    delay_cycles: int = field(default=1, metadata=_positive(1, math.inf, True))
    dlc: int = -1
    from_cycle: int = field(default=0, metadata=_positive(0, math.inf, True))

    def __post_init__(self) -> None:
        from drivers.errors import BusConfigError

        try:
            self.to_rule()
        except BusConfigError as err:
            raise ScenarioError(f"bus.faults.rules: {err}") from err

    def to_rule(self) -> Any:
        """The :class:`drivers.fault_bus.FaultRule` of this section."""
        from drivers.fault_bus import FaultRule

        return FaultRule(
            kind=self.kind, cob_id=None if self.cob_id < 0 else self.cob_id,
            function=self.function or None, probability=self.probability,
            frames=tuple(self.frames), delay_cycles=self.delay_cycles,
            dlc=None if self.dlc < 0 else self.dlc, from_cycle=self.from_cycle,
        )


@dataclass
class FaultsSection:
    """``[bus.faults]``: seeded fault injection on the in-process bus.

    With rules, every frame the CNC and the drives send passes the injector.

    Attributes
    ----------
    seed : int
        Seed of the injector's random generator.
    rules : list of FaultRuleSection
        Applied in order; the first that fires on a frame wins.
    """

    seed: int = 0
    rules: list[FaultRuleSection] = field(default_factory=list)


@dataclass
class BusSection:
    """``[bus]``: where the CAN traffic goes.

    Attributes
    ----------
    spec : str
        python-can ``interface[:channel]``, e.g. ``virtual``, ``socketcan:vcan0``.
    bitrate : int
        Nominal bit rate in bit/s, used for the bus-load calculation.
    faults : FaultsSection
        ``[bus.faults]``: seeded fault injection (no rules: none).
    allow_network : bool
        Allow a ``spec`` whose frames leave this machine over an IP network
        (``udp_multicast``, ``socketcand``, a serial channel ``socket://host:port`` to
        another host, a PCAN-LAN channel, a python-can plug-in:
        :func:`drivers.bus.network_exposure`). Off by default: such a bus is refused when
        the machine file is loaded, since anyone on that network could read and send the
        drives' frames.
    """

    spec: str = "virtual"
    bitrate: int = field(default=1_000_000, metadata=_positive(10_000, 8_000_000, True))
    faults: FaultsSection = field(default_factory=FaultsSection)
    allow_network: bool = False


#: Longest bus cycle, µs: what the interpolation period 0x60C2 codes (255 × 1 ms).
MAX_BUS_CYCLE_US = 255_000
#: Most encoder increments per revolution: the drive holds them in 0x608F:01, the fast
#: path's firmware in an FMI Integer (32-bit signed).
MAX_ENCODER_COUNTS = (1 << 31) - 1


@dataclass
class TimingSection:
    """``[timing]``: the drive tick and the bus cycle, both in µs (whole numbers).

    Attributes
    ----------
    drive_tick_us, bus_cycle_us : int
        Drive tick (current and velocity loops) and bus cycle (SYNC), µs.
    realtime_spin_us : int
        Real-time mode (``--realtime``): busy-wait this long before each cycle's deadline
        and sleep before that, µs. The default (a whole cycle or more) never sleeps: the
        most exact pacing, at the price of one core at 100 %; a sleep can wake up
        milliseconds late in a virtual machine. 0 sleeps only.
    """

    drive_tick_us: int = field(default=125, metadata=_positive(0, MAX_BUS_CYCLE_US))
    bus_cycle_us: int = field(default=1000, metadata=_positive(0, MAX_BUS_CYCLE_US))
    realtime_spin_us: int = field(default=1_000_000, metadata=_positive(0, 10_000_000, True))


@dataclass
class GainsSection:
    """``[drive.gains]``: drive firmware gains (see :class:`drivers.firmware_api.FirmwareGains`)."""

    Kp: float = field(default=700.0, metadata=_positive(0.0, math.inf, True))
    Ki: float = field(default=500.0, metadata=_positive(0.0, math.inf, True))
    Ka: float = field(default=0.887, metadata=_positive())
    Kt: float = field(default=0.72, metadata=_positive())
    torque_limit_Nm: float = field(default=20.0, metadata=_positive())
    current_tau_s: float = field(default=0.0, metadata=_positive(0.0, 1.0, True))
    #: The drive's own position-loop gain in CSP and interpolated position, 1/s.
    Kv_pos: float = field(default=30.0, metadata=_positive(0.0, math.inf, True))


@dataclass
class DriveSection:
    """``[drive]``: the CiA 402 drive as the CNC configures it at bring-up.

    Attributes
    ----------
    encoder_counts : int
        Motor encoder increments per revolution (0x608F).
    rated_torque_Nm : float
        Motor rated torque (0x6076); torques on the bus are in ‰ of it.
    scale_resolution_m : float
        Linear-scale increment (0x60E4.1 unit), m.
    following_error_window_m : float
        Following error window (0x6065) at the table, m.
    following_error_timeout_ms : int
        Following error time-out (0x6066), ms.
    heartbeat_ms : int
        Heartbeat producer time (0x1017), ms.
    heartbeat_consumer_ms : int
        The drive's consumer time of the CNC heartbeat (0x1016.1), ms; 0: not watched. A
        drive that misses the CNC for this long faults (EMCY 0x8130) and stops the axis.
    quick_stop_decel_m_s2 : float
        Quick-stop deceleration (0x6085), m/s².
    position_feedforward : float
        Of the virtual drive: the fraction (0..1) of its position target's slope that it adds
        to its velocity set-point in CSP and interpolated position (a real drive's "speed
        feed-forward" parameter). Set it as the user's drive is set; 0: none.
    eds : str
        The drive's EDS or DCF (object types and defaults for the bring-up and the PDO
        codecs) for every axis that names none; empty: the shipped
        ``drivers/eds/servo_drive.eds``. A relative path is taken from the machine file's
        folder.
    rpdo, tpdo : list of list of str
        PDO mappings, one list per PDO of objects ``"0xIIII.S:BITS"`` (e.g.
        ``["0x6041.0:16", "0x6064.0:32"]``); empty: the EDS defaults for the mode.
    manufacturer_objects : bool
        Write the virtual drive's manufacturer objects at bring-up (0x2000 gains, 0x2200
        scaling, 0x2300 tension torque) and its rated torque 0x6076; set false for a real
        drive: its own tuning and torque base stay (0x6076 is read, not written), the CNC
        keeps the scaling to itself, and of the CiA 402 objects it writes only those the
        drive's EDS has (``cosim drive-check`` lists them).
    keep_mapping : bool
        Keep the drive's own PDO mapping (its EDS defaults, at their PDO numbers): the CNC
        writes no mapping parameter, only enables the PDOs it uses; ``rpdo``/``tpdo`` empty.
    gains : GainsSection
        Firmware gains, written by SDO at bring-up.
    """

    encoder_counts: int = field(default=1 << 20, metadata=_positive(0, MAX_ENCODER_COUNTS))
    rated_torque_Nm: float = field(default=5.0, metadata=_positive())
    scale_resolution_m: float = field(default=1e-7, metadata=_positive())
    following_error_window_m: float = field(default=2e-3, metadata=_positive())
    following_error_timeout_ms: int = field(default=10, metadata=_positive(0, 65535, True))
    heartbeat_ms: int = field(default=100, metadata=_positive(0, 65535, True))
    heartbeat_consumer_ms: int = field(default=150, metadata=_positive(0, 65535, True))
    quick_stop_decel_m_s2: float = field(default=5.0, metadata=_positive())
    position_feedforward: float = field(default=0.0, metadata=_positive(0.0, 1.0, True))
    eds: str = ""
    rpdo: list[list[str]] = field(default_factory=list)
    tpdo: list[list[str]] = field(default_factory=list)
    manufacturer_objects: bool = True
    keep_mapping: bool = False
    gains: GainsSection = field(default_factory=GainsSection)


@dataclass
class CncSection:
    """``[cnc]``: our CNC as a node on the bus.

    Attributes
    ----------
    node_id : int
        The CNC's node-ID (its heartbeat 0x700 + node_id), 1..127.
    heartbeat_ms : int
        The CNC's heartbeat producer time, ms; 0: none (then set
        ``drive.heartbeat_consumer_ms = 0`` too).
    drive_heartbeat_timeout_ms : int
        How long the CNC accepts a drive's silence before it quick-stops the axis, ms;
        0: not watched.
    tpdo_timeout_ms : int
        Lockstep over a bus (``cosim cnc``): how long the CNC waits for the TPDOs of one SYNC
        before it reports the drive as not answering, ms of wall time.
    mode : str
        The CiA 402 mode of ``cosim cnc``'s moves: ``"CSV"`` (the CNC closes the position
        loop), ``"CSP"`` or ``"IP"`` (interpolated position; the drive closes it), ``"CST"``
        (refused by programs that need the drive's velocity loop), or ``"auto"``: the first
        mode of the machine's program that every drive's EDS offers (0x6502).
    """

    node_id: int = field(default=127, metadata=_positive(1, 127, True))
    heartbeat_ms: int = field(default=50, metadata=_positive(0, 65535, True))
    drive_heartbeat_timeout_ms: int = field(default=300, metadata=_positive(0, 65535, True))
    tpdo_timeout_ms: int = field(default=2000, metadata=_positive(1, 600_000, True))
    mode: str = "auto"


@dataclass
class ChirpSection:
    """A drive measuring-function chirp (linear sweep), injected at the drive tick.

    Attributes
    ----------
    amplitude : float
        Amplitude in N m (torque injection) or m/s (velocity injection).
    f_start_Hz, f_end_Hz : float
        Sweep start and end frequency, Hz.
    duration_s : float
        Sweep duration, s (one sweep; ``repeats`` sweeps are averaged by Welch segments).
    repeats : int
        Number of sweeps run back to back.
    band_Hz : list[float]
        Frequency band [lo, hi] used for the modal fit, Hz.
    """

    amplitude: float = field(default=0.2, metadata=_positive())
    f_start_Hz: float = field(default=20.0, metadata=_positive())
    f_end_Hz: float = field(default=1000.0, metadata=_positive())
    duration_s: float = field(default=4.0, metadata=_positive())
    repeats: int = field(default=2, metadata=_positive(1, 100, True))
    band_Hz: list[float] = field(default_factory=lambda: [120.0, 400.0])


@dataclass
class ActiveDampingSection:
    """``[experiments.active_damping]``: acceleration feedback s/ω0 (text Fig. 6.15)."""

    omega0_rad_s: float = field(default=1553.6, metadata=_positive())


@dataclass
class MoveSection:
    """``[experiments.move]``: a jerk-limited point-to-point move under the CNC position loop.

    Attributes
    ----------
    distance_m : float
        Signed move length at the table, m.
    v_max_m_s, a_max_m_s2, j_max_m_s3 : float
        Profile limits.
    Kv_1_s : float
        CNC position-loop P gain, 1/s (16.67 1/s = 1 (m/min)/mm).
    feedforward : float
        Velocity feed-forward fraction, 0..1.
    settle_tolerance_m : float
        Band around the target for the settling time, m.
    dwell_s : float
        Time simulated after the profile ends, s.
    position_feedback : str
        ``scale`` (direct, linear scale) or ``motor`` (indirect, motor encoder).
    """

    distance_m: float = 0.05
    v_max_m_s: float = field(default=0.25, metadata=_positive())
    a_max_m_s2: float = field(default=3.0, metadata=_positive())
    j_max_m_s3: float = field(default=100.0, metadata=_positive())
    Kv_1_s: float = field(default=50.0, metadata=_positive())
    feedforward: float = field(default=1.0, metadata=_positive(0.0, 1.0, True))
    settle_tolerance_m: float = field(default=5e-6, metadata=_positive())
    dwell_s: float = field(default=0.3, metadata=_positive())
    position_feedback: str = "scale"


@dataclass
class ShakerSection:
    """``[experiments.shaker]``: an electrodynamic shaker at the tool tip (paper §3).

    Attributes
    ----------
    f_start_Hz, f_end_Hz : float
        Linear sweep, Hz.
    duration_s : float
        One sweep, s.
    repeats : int
        Sweeps averaged (Welch segments of one sweep).
    amplitude_start_N, amplitude_end_N : float
        Force amplitude at the start and the end of the sweep (linear in frequency), N.
    band_Hz : list[float]
        Band of the modal fit, Hz.
    n_modes : int
        Modes fitted together in the band (the 35 Hz mode with the 32 Hz one).
    settle_s : float
        Time under the position loop before the shaker starts, s.
    """

    f_start_Hz: float = field(default=25.0, metadata=_positive())
    f_end_Hz: float = field(default=100.0, metadata=_positive())
    duration_s: float = field(default=20.0, metadata=_positive())
    repeats: int = field(default=4, metadata=_positive(1, 100, True))
    amplitude_start_N: float = field(default=70.0, metadata=_positive())
    amplitude_end_N: float = field(default=60.0, metadata=_positive())
    band_Hz: list[float] = field(default_factory=lambda: [25.0, 100.0])
    n_modes: int = field(default=2, metadata=_positive(1, 8, True))
    settle_s: float = field(default=1.0, metadata=_positive(0.0, 100.0, True))


@dataclass
class RackPinionSection:
    """``[rackpinion]``: the master–slave axis's controller, in the paper's units.

    Attributes
    ----------
    Kp_Nms_rad : float
        Velocity PI gain of each motor, N m s/rad.
    Ti_s : float
        Velocity PI integral time, s.
    Kv_m_min_mm : float
        CNC position gain on the linear scale, (m/min)/mm (1 = 16.67 1/s).
    preload_percent : float
        Tension torque M_T, % of the rated torque (written by SDO 0x2300.1 at run time).
    preload_Kp : float
        Torque-equalisation PI gain, (rad/s)/(N m) of motor speed.
    preload_Ti_s : float
        Torque-equalisation integral time, s.
    K_TM, K_TS : float
        Weighting factors of the master and slave torques.
    torque_limit_Nm : float
        Torque limit of each drive, N m.
    """

    Kp_Nms_rad: float = field(default=2.5, metadata=_positive())
    Ti_s: float = field(default=0.010, metadata=_positive())
    Kv_m_min_mm: float = field(default=1.0, metadata=_positive())
    preload_percent: float = field(default=10.0, metadata=_positive(-100.0, 100.0, True))
    preload_Kp: float = field(default=0.1, metadata=_positive(0.0, math.inf, True))
    preload_Ti_s: float = field(default=0.05, metadata=_positive())
    K_TM: float = field(default=0.5, metadata=_positive(0.0, 1.0, True))
    K_TS: float = field(default=0.5, metadata=_positive(0.0, 1.0, True))
    torque_limit_Nm: float = field(default=210.0, metadata=_positive())


@dataclass
class PressBrakeSection:
    """``[pressbrake]``: the CNC bending cycle and its safety limits (docs/physics.md §3).

    Positions are cylinder strokes down from the top (y = 0), m; the sheet top is the FMU
    parameter ``sheet_top``.

    Attributes
    ----------
    depth_Y1_m, depth_Y2_m : float
        Programmed end positions of Y1 and Y2, m; their difference over the cylinder span is
        the tilt (at most 3°).
    rapid_speed_m_s, rapid_acc_m_s2 : float
        Rapid approach speed and acceleration.
    speed_change_m : float
        Speed-change point above the sheet top, m.
    press_speed_m_s, press_acc_m_s2 : float
        Pressing speed and acceleration.
    dwell_s : float
        Dwell at depth, s.
    decompression_m, decompression_s : float
        Lift (decompression) after the dwell and its duration.
    return_speed_m_s : float
        Return speed of Y1 (Y2 scaled to arrive together).
    force_limit_N : float
        Cylinder force limit per side (0x6072 ‰ of the rated force 0x6076).
    deviation_limit_m : float
        Largest |(y2 − y1) − programmed offset| before the CNC quick-stops both axes.
    """

    depth_Y1_m: float = field(default=0.204, metadata=_positive())
    depth_Y2_m: float = field(default=0.210, metadata=_positive())
    rapid_speed_m_s: float = field(default=0.060, metadata=_positive(0.0, 0.2))
    rapid_acc_m_s2: float = field(default=0.5, metadata=_positive(0.0, 10.0))
    speed_change_m: float = field(default=5e-3, metadata=_positive())
    press_speed_m_s: float = field(default=0.010, metadata=_positive(0.0, 0.2))
    press_acc_m_s2: float = field(default=0.1, metadata=_positive(0.0, 10.0))
    dwell_s: float = field(default=0.3, metadata=_positive(0.0, 60.0, True))
    decompression_m: float = field(default=0.3e-3, metadata=_positive(0.0, 0.05, True))
    decompression_s: float = field(default=0.1, metadata=_positive())
    return_speed_m_s: float = field(default=0.050, metadata=_positive(0.0, 0.2))
    force_limit_N: float = field(default=600e3, metadata=_positive())
    deviation_limit_m: float = field(default=1e-3, metadata=_positive())


@dataclass
class ExperimentsSection:
    """``[experiments]``: the commissioning steps, in the order they run (each machine uses
    its own: the ballscrew mechanics/velocity_loop/active_damping/move, the rack-and-pinion
    axis the shaker)."""

    mechanics: ChirpSection = field(default_factory=ChirpSection)
    velocity_loop: ChirpSection = field(
        default_factory=lambda: ChirpSection(amplitude=0.002, band_Hz=[120.0, 400.0])
    )
    active_damping: ActiveDampingSection = field(default_factory=ActiveDampingSection)
    move: MoveSection = field(default_factory=MoveSection)
    shaker: ShakerSection = field(default_factory=ShakerSection)


@dataclass
class OutputSection:
    """``[output]``: what the run writes besides ``summary.json``.

    Attributes
    ----------
    rerun, bus_log, report : bool
        Write ``recording.rrd``, the bus trace (with the DBC that decodes it beside it,
        ``bus.dbc``), ``report.md``.
    dcf : bool
        After each bring-up, write every drive's device configuration file:
        ``drives/<axis>.dcf`` (CiA 306) and ``drives/<axis>.cdcf`` (concise, CiA 302-3)
        (:mod:`cosim.cnc.bringup_outputs`).
    trace : str
        Bus trace file. In a machine file a bare file name, written in the output folder (a
        path is refused: a machine file does not write outside its run's folder); an
        absolute path comes only from the command line (``--trace``). Its extension picks
        python-can's writer (:data:`TRACE_SUFFIXES`): ``.log`` candump, ``.asc`` Vector ASCII,
        ``.blf`` Vector binary, ``.csv``, ``.trc`` PEAK.
    signal_decimation : int
        ``cosim machine`` (a served machine may run for days): record its signals
        (``signals.arrow``, :mod:`cosim.signals`) every ``signal_decimation``-th bus cycle;
        1 records every cycle.
    ring_buffer_s : float
        ``cosim machine``: keep only about the last ``ring_buffer_s`` of simulated time of
        those signals on disk (parts ``signals/part-*.arrow``, the oldest deleted), s; 0
        keeps the whole run.
    """

    rerun: bool = True
    bus_log: bool = True
    report: bool = True
    dcf: bool = True
    trace: str = "bus.log"
    signal_decimation: int = field(default=1, metadata=_positive(1, math.inf, True))
    ring_buffer_s: float = field(default=0.0, metadata=_positive(0.0, math.inf, True))

    def __post_init__(self) -> None:
        suffix = Path(self.trace).suffix.lower()
        if not self.trace or suffix not in TRACE_SUFFIXES:
            raise ScenarioError(
                f"output.trace = {self.trace!r}: the extension must be one of "
                f"{', '.join(TRACE_SUFFIXES)} (python-can's trace formats)"
            )


#: Trace extensions python-can both writes (can.Logger) and reads back (can.LogReader).
TRACE_SUFFIXES: tuple[str, ...] = (".log", ".asc", ".blf", ".csv", ".trc")


@dataclass
class LimitsSection:
    """``[limits]``: bounds on what one run may cost, checked before anything is simulated.

    Attributes
    ----------
    max_simulated_time_s : float
        Most simulated time of one run, s: ``cosim run`` (the commissioning: its chirps
        times their repeats, settling, moves and their dwells), ``cosim cnc`` (``--moves``
        moves with their dwells, or ``--duration``) and each point of ``cosim sweep`` (and
        its identification). A run planned longer is refused (exit 2); raise this key to
        run it. ``cosim machine`` is exempt: it serves a controller that is not ours, paced
        by that controller's SYNC, until it is stopped (Ctrl-C or SIGTERM).
    """

    max_simulated_time_s: float = field(default=3600.0, metadata=_positive())


@dataclass
class MachineSection:
    """``[machine]``: which machine, of which registered type, on which plant FMU.

    Attributes
    ----------
    name : str
        The machine's name: the entity prefix of its recording (``/{name}/{axis}/...``) and
        of its output folder.
    type : str
        The registered machine type (:mod:`cosim.machines`) whose commissioning job and
        models run it: ``torque_axes`` (any torque-in plant, one or more independent axes),
        ``ballscrew``, ``rackpinion`` or ``pressbrake``.
    fmu : str
        The plant: a shipped plant name (``ballscrew``, ``rackpinion``, ``pressbrake``,
        built on demand), or a path to an FMI 2.0 co-simulation FMU (relative to the
        machine file's folder).
    firmware_path : str
        ``fast``: the drive firmware runs in C inside the FMU (``<firmware_prefix>*``
        variables); ``python``: the Python firmware steps a bare torque-in FMU per drive tick.
    drive_type : str
        ``servo``: CiA 402 servo drives with current and velocity loops (torque-in plants);
        ``hydraulic``: hydraulic axis controllers inside the FMU, on a CiA 402-like mapping
        (linear position in encoder increments, force as torque).
    disturbances : list of str
        Real inputs of the FMU that the experiments set each cycle (a table force, a shaker
        force); they are checked against the FMU.
    """

    name: str = "machine"
    type: str = "torque_axes"
    fmu: str = ""
    firmware_path: str = "fast"  # "fast" (C in the FMU) or "python"
    drive_type: str = "servo"
    disturbances: list[str] = field(default_factory=list)

    @property
    def fmu_is_path(self) -> bool:
        """True when :attr:`fmu` names a file rather than a shipped plant."""
        return fmu_is_path(self.fmu)


def fmu_is_path(fmu: str) -> bool:
    """True when ``fmu`` names an FMU file (a path or a ``.fmu`` name), not a shipped plant."""
    return fmu.endswith(".fmu") or "/" in fmu or "\\" in fmu


#: Port roles of a drive and whether they are FMU inputs or outputs (all Real).
PORT_ROLES: dict[str, str] = {
    "torque_in": "input",
    "torque_output": "output",
    "theta_m": "output",
    "omega_m": "output",
    "x_load": "output",
    "v_load": "output",
    "a_load": "output",
    "x_scale": "output",
}


@dataclass
class PortsSection:
    """``[axes.ports]``: the FMU variables that are one drive's ports (empty: none).

    Attributes
    ----------
    torque_in : str
        Real input: the motor torque the drive applies, N m (Python firmware path).
    torque_output : str
        Real output: the torque the firmware in the FMU applied, N m (fast path).
    theta_m, omega_m : str
        Real outputs: motor angle, rad, and motor speed, rad/s.
    x_load, v_load, a_load : str
        Real outputs: load (table, carriage) position, m, velocity, m/s, and acceleration,
        m/s² (``a_load`` optional: without it there is no acceleration feedback).
    x_scale : str
        Real output: linear-scale position, m (optional: without it the position loop
        closes on the motor encoder).
    """

    torque_in: str = ""
    torque_output: str = ""
    theta_m: str = ""
    omega_m: str = ""
    x_load: str = ""
    v_load: str = ""
    a_load: str = ""
    x_scale: str = ""

    def named(self) -> dict[str, str]:
        """The ports that are set, role -> FMU variable name."""
        return {role: getattr(self, role) for role in PORT_ROLES if getattr(self, role)}


@dataclass
class AxisSection:
    """``[[axes]]``: one drive on the bus (a CAN node) and the plant ports it drives.

    Attributes
    ----------
    name : str
        The axis (entity ``/{machine}/{name}``): ``x``; the two motors of a master–slave
        axis are two entries (master first).
    node_id : int
        The drive's CANopen node ID, 1..127.
    firmware_prefix : str
        Fast path: the prefix of the firmware's variables in the FMU (``fw_`` gives
        ``fw_enable``, ``fw_Kp``, ...).
    feed_constant_m : float
        Load travel per motor revolution, m (0x6092 feed over 0x6092 shaft revolutions);
        0: from :attr:`feed_parameter`.
    feed_parameter : str
        The plant parameter that gives the feed (``h_p``, a screw lead in m, or
        ``r_pinion``, a pinion radius in m with ``feed_parameter_factor = 2π``).
    feed_parameter_factor : float
        Metres of travel per unit of :attr:`feed_parameter` and revolution.
    gear_ratio : float
        Motor revolutions per revolution of the screw or pinion (the feed is divided by it).
    encoder_counts : int
        Motor encoder increments per revolution (0x608F); 0: ``drive.encoder_counts``.
    eds : str
        The drive's EDS or DCF; empty: ``drive.eds``.
    dcf : str
        A device configuration file (CiA 306) to bring this drive up with: the CNC writes
        exactly its ``ParameterValue`` entries (checked against the drive's EDS) instead of
        planning the bring-up, and takes its PDO layout (``cosim cnc --dcf``). Empty: the
        planned bring-up. A relative path is taken from the machine file's folder.
    rpdo, tpdo : list of list of str
        This drive's PDO mappings (as ``drive.rpdo`` / ``drive.tpdo``); empty: those of
        ``[drive]``. E.g. a slave drive whose velocity and scale the CNC does not read keeps
        only TPDO1, which saves a frame per cycle on the bus.
    ports : PortsSection
        The FMU variables of this drive.
    travel_m : list of float
        ``[min, max]``: the axis's travel at the load, m (the CNC's software limits); a part
        program that leaves it is refused before anything moves. Empty: not checked.
    """

    name: str = "x"
    node_id: int = field(default=1, metadata=_positive(1, 127, True))
    firmware_prefix: str = ""
    feed_constant_m: float = field(default=0.0, metadata=_positive(0.0, 10.0, True))
    feed_parameter: str = ""
    feed_parameter_factor: float = field(default=1.0, metadata=_positive())
    gear_ratio: float = field(default=1.0, metadata=_positive())
    encoder_counts: int = field(default=0, metadata=_positive(0, MAX_ENCODER_COUNTS, True))
    eds: str = ""
    dcf: str = ""
    rpdo: list[list[str]] = field(default_factory=list)
    tpdo: list[list[str]] = field(default_factory=list)
    ports: PortsSection = field(default_factory=PortsSection)
    travel_m: list[float] = field(default_factory=list)


@dataclass
class Scenario:
    """A whole scenario. See the module docstring."""

    machine: MachineSection = field(default_factory=MachineSection)
    axes: list[AxisSection] = field(default_factory=list)
    bus: BusSection = field(default_factory=BusSection)
    timing: TimingSection = field(default_factory=TimingSection)
    plant: dict[str, PlantValue] = field(default_factory=dict)
    drive: DriveSection = field(default_factory=DriveSection)
    cnc: CncSection = field(default_factory=CncSection)
    experiments: ExperimentsSection = field(default_factory=ExperimentsSection)
    output: OutputSection = field(default_factory=OutputSection)
    limits: LimitsSection = field(default_factory=LimitsSection)
    rackpinion: RackPinionSection = field(default_factory=RackPinionSection)
    pressbrake: PressBrakeSection = field(default_factory=PressBrakeSection)
    seed: int = 0
