"""What the CNC configures in one CiA 402 drive at bring-up (:class:`DriveConfig`).

The PDO mappings default to the drive's EDS (the single source of truth): the RPDO is the
EDS default RPDO that carries the mode's target (CSP 0x607A, CSV 0x60FF, CST 0x6071), the
TPDOs are the EDS default TPDOs that are enabled. The CNC always sends its RPDO as RPDO1
(COB-ID 0x200 + node) and configures the drive accordingly.

Scaling follows the drive's units: position in motor encoder increments (0x608F), the
feed constant (0x2200.2, nm/rev) converts increments to metres of table travel, the linear
scale reads in increments of 0x2200.1 nm, torque in ‰ of the rated torque 0x6076 (mN m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from cosim.errors import ScenarioError
from drivers.busload import PeriodicFrame
from drivers.cia402 import OperationMode
from drivers.firmware_api import FirmwareGains
from drivers.od import SERVO_DRIVE_EDS, ObjectDictionary, OdAccessError
from drivers.pdo import (
    MAX_ENTRIES,
    MAX_PDO_BITS,
    PDO_COUNT,
    RPDO_COMM_BASE,
    RPDO_MAP_BASE,
    TPDO_COMM_BASE,
    TPDO_MAP_BASE,
    MappingEntry,
    cob_id_valid,
)

#: (index, sub-index, bits) of one mapped object.
MappingTuple = tuple[int, int, int]
#: One PDO mapping.
Mapping = tuple[MappingTuple, ...]

#: Target object of each cyclic synchronous mode (CiA 402-2).
MODE_TARGET: dict[OperationMode, int] = {
    OperationMode.CSP: 0x607A,  # target position, inc
    OperationMode.CSV: 0x60FF,  # target velocity, inc/s
    OperationMode.CST: 0x6071,  # target torque, ‰ of 0x6076
}
CONTROLWORD = (0x6040, 0, 16)
STATUSWORD = (0x6041, 0, 16)
POSITION_ACTUAL = (0x6064, 0, 32)
_DRIVE_TICK_US = 125  # the bus cycle is a whole number of drive ticks (docs/architecture.md "Time")


def interpolation_period(cycle_us: int) -> tuple[int, int]:
    """0x60C2 (value, index) with value · 10^index s = ``cycle_us`` µs, value ≤ 255.

    Raises
    ------
    cosim.errors.ScenarioError
        If the period cannot be coded with an index in −6..−3.
    """
    for index in (-3, -4, -5, -6):
        scale = 10 ** (index + 6)  # µs per unit of the value
        if cycle_us % scale == 0 and cycle_us // scale <= 255:
            return cycle_us // scale, index
    raise ScenarioError(f"cycle_us={cycle_us} cannot be coded in 0x60C2 (value ≤ 255)")


def _eds_defaults(
    od: ObjectDictionary, comm_base: int, map_base: int
) -> list[tuple[bool, Mapping]]:
    """(enabled, mapping) of each default PDO in the EDS."""
    result = []
    for n in range(PDO_COUNT):
        count = int(od.get(map_base + n, 0))
        raws = [int(od.get(map_base + n, s)) for s in range(1, count + 1)]
        entries = tuple(
            (m.index, m.subindex, m.bits) for m in (MappingEntry.from_raw(r) for r in raws)
        )
        result.append((cob_id_valid(int(od.get(comm_base + n, 1))), entries))
    return result


@dataclass(frozen=True)
class DriveConfig:
    """Bring-up configuration of one drive.

    Parameters
    ----------
    node_id : int
        CANopen node-ID, 1..127.
    mode : OperationMode
        CSP, CSV or CST (0x6060).
    rpdo : tuple of mappings, optional
        RPDO1.. mappings (tuples of (index, sub, bits)); default from the EDS for ``mode``.
    tpdo : tuple of mappings, optional
        TPDO1.. mappings; default: the EDS's enabled TPDOs.
    cycle_us : int
        Bus cycle, µs (0x1006, 0x60C2); a multiple of the 125 µs drive tick.
    heartbeat_ms : int
        Drive heartbeat producer time 0x1017, ms (0 off).
    following_error_window_m : float
        0x6065 in metres of table travel (converted to increments).
    following_error_timeout_ms : int
        0x6066, ms.
    encoder_counts_per_rev : int
        Motor encoder increments per revolution (0x608F.1).
    feed_constant_m_per_rev : float
        Table travel per motor revolution, m (0x2200.2 in nm).
    scale_resolution_m : float
        Linear scale resolution, m (0x2200.1 in nm).
    rated_torque_Nm : float
        Motor rated torque 0x6076 (in mN m), the base of all torque values in ‰.
    gains : FirmwareGains, optional
        Written to 0x2000 and 0x6072 when given.
    cnc_node_id : int
        Node-ID of the CNC's own heartbeat.
    heartbeat_consumer_ms : int
        Drive's consumer time for the CNC heartbeat (0x1016.1), ms; 0 off.
    eds_path : Path
        The drive's EDS.
    manufacturer_objects : bool
        Write the virtual drive's manufacturer objects at bring-up (0x2200 scale resolution
        and feed constant, 0x2000 gains). False for a real drive, whose manufacturer objects
        differ: the CNC then keeps the scaling to itself, and the drive keeps its own tuning.

    Raises
    ------
    cosim.errors.ScenarioError
        On any invalid field; the message names it and its value.
    """

    node_id: int
    mode: OperationMode = OperationMode.CSV
    rpdo: tuple[Mapping, ...] | None = None
    tpdo: tuple[Mapping, ...] | None = None
    cycle_us: int = 1000
    heartbeat_ms: int = 100
    following_error_window_m: float = 1.25e-3
    following_error_timeout_ms: int = 10
    encoder_counts_per_rev: int = 1 << 20
    feed_constant_m_per_rev: float = 0.020
    scale_resolution_m: float = 10e-9
    rated_torque_Nm: float = 10.0
    gains: FirmwareGains | None = None
    cnc_node_id: int = 0x7F
    heartbeat_consumer_ms: int = 0
    eds_path: Path = field(default=SERVO_DRIVE_EDS)
    manufacturer_objects: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.node_id, int) or not 1 <= self.node_id <= 127:
            raise ScenarioError(f"node_id={self.node_id!r} must be an int in 1..127")
        if not 1 <= self.cnc_node_id <= 127 or self.cnc_node_id == self.node_id:
            raise ScenarioError(
                f"cnc_node_id={self.cnc_node_id!r} must be in 1..127 and differ from node_id"
            )
        try:
            mode = OperationMode(self.mode)
        except ValueError as err:
            raise ScenarioError(f"mode={self.mode!r} is not a CiA 402 mode") from err
        if mode not in MODE_TARGET:
            raise ScenarioError(f"mode={mode.name} is not a cyclic synchronous mode (CSP/CSV/CST)")
        object.__setattr__(self, "mode", mode)
        object.__setattr__(self, "eds_path", Path(self.eds_path))
        if not self.eds_path.is_file():
            raise ScenarioError(f"eds_path={str(self.eds_path)!r} does not exist")
        od = ObjectDictionary.from_eds(self.eds_path, self.node_id)
        self._check_timing()
        self._check_scaling()
        rpdo = self.rpdo if self.rpdo is not None else self._default_rpdo(od, mode)
        tpdo = self.tpdo if self.tpdo is not None else self._default_tpdo(od)
        object.__setattr__(self, "rpdo", self._normalise("rpdo", rpdo, od, rx=True))
        object.__setattr__(self, "tpdo", self._normalise("tpdo", tpdo, od, rx=False))
        rx_objects = {e[:2] for pdo in self.rpdos for e in pdo}
        tx_objects = {e[:2] for pdo in self.tpdos for e in pdo}
        for needed, where in ((CONTROLWORD, "rpdo"), ((MODE_TARGET[mode], 0, 0), "rpdo")):
            if needed[:2] not in rx_objects:
                raise ScenarioError(
                    f"{where} mapping {self.rpdo} lacks 0x{needed[0]:04X} needed for {mode.name}"
                )
        for needed in (STATUSWORD, POSITION_ACTUAL):
            if needed[:2] not in tx_objects:
                raise ScenarioError(f"tpdo mapping {self.tpdo} lacks 0x{needed[0]:04X}")
        if self.gains is not None:
            self._check_gains(self.gains)

    # -- validation helpers

    def _check_timing(self) -> None:
        if not isinstance(self.cycle_us, int) or self.cycle_us <= 0:
            raise ScenarioError(f"cycle_us={self.cycle_us!r} must be a positive int")
        if self.cycle_us % _DRIVE_TICK_US:
            raise ScenarioError(
                f"cycle_us={self.cycle_us} is not a whole number of {_DRIVE_TICK_US} µs ticks"
            )
        interpolation_period(self.cycle_us)
        for name in ("heartbeat_ms", "heartbeat_consumer_ms", "following_error_timeout_ms"):
            value = getattr(self, name)
            if not isinstance(value, int) or not 0 <= value <= 0xFFFF:
                raise ScenarioError(f"{name}={value!r} must be an int in 0..65535")

    def _check_scaling(self) -> None:
        for name in (
            "feed_constant_m_per_rev",
            "scale_resolution_m",
            "rated_torque_Nm",
            "following_error_window_m",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ScenarioError(f"{name}={value!r} must be finite and > 0")
        counts = self.encoder_counts_per_rev
        if not isinstance(counts, int) or not 1 <= counts <= 0xFFFFFFFF:
            raise ScenarioError(f"encoder_counts_per_rev={counts!r} must be an int in 1..2^32-1")
        for name, value, unit in (
            ("feed_constant_m_per_rev", self.feed_constant_nm, 1e-9),
            ("scale_resolution_m", self.scale_resolution_nm, 1e-9),
            ("rated_torque_Nm", self.rated_torque_mNm, 1e-3),
        ):
            exact = getattr(self, name) / unit
            if not 1 <= value <= 0xFFFFFFFF or abs(exact - value) > 1e-6 * max(1.0, exact):
                raise ScenarioError(
                    f"{name}={getattr(self, name)!r} is not a whole number of {unit:g} units "
                    "in UNSIGNED32"
                )
        if not 0 < self.following_error_window_inc < 0xFFFFFFFF:
            raise ScenarioError(
                f"following_error_window_m={self.following_error_window_m!r} gives "
                f"{self.following_error_window_inc} inc, outside 1..2^32-2"
            )

    def _check_gains(self, gains: FirmwareGains) -> None:
        scale = self.feed_constant_m_per_rev / (2.0 * math.pi)
        if not math.isclose(gains.feedback_scale, scale, rel_tol=1e-9):
            raise ScenarioError(
                f"gains.feedback_scale={gains.feedback_scale!r} disagrees with "
                f"feed_constant_m_per_rev/2π = {scale!r}"
            )
        if gains.encoder_counts != self.encoder_counts_per_rev:
            raise ScenarioError(
                f"gains.encoder_counts={gains.encoder_counts} disagrees with "
                f"encoder_counts_per_rev={self.encoder_counts_per_rev}"
            )
        for name in ("Kp", "Ki", "Ka", "Kt", "acc_gain_s", "current_tau_s", "Kv_pos"):
            value = getattr(gains, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ScenarioError(f"gains.{name}={value!r} must be finite and >= 0")
        permille = self.max_torque_permille
        if not 1 <= permille <= 0xFFFF:
            raise ScenarioError(
                f"gains.torque_limit_Nm={gains.torque_limit_Nm!r} is {permille} ‰ of "
                f"rated_torque_Nm={self.rated_torque_Nm}, outside 1..65535 ‰"
            )

    @staticmethod
    def _default_rpdo(od: ObjectDictionary, mode: OperationMode) -> tuple[Mapping, ...]:
        target = MODE_TARGET[mode]
        for _, entries in _eds_defaults(od, RPDO_COMM_BASE, RPDO_MAP_BASE):
            if any(e[0] == target for e in entries) and any(e[0] == 0x6040 for e in entries):
                return (entries,)
        raise ScenarioError(f"the EDS has no default RPDO with 0x6040 and 0x{target:04X}")

    @staticmethod
    def _default_tpdo(od: ObjectDictionary) -> tuple[Mapping, ...]:
        return tuple(e for valid, e in _eds_defaults(od, TPDO_COMM_BASE, TPDO_MAP_BASE) if valid)

    def _normalise(
        self, name: str, pdos: tuple[Mapping, ...], od: ObjectDictionary, *, rx: bool
    ) -> tuple[Mapping, ...]:
        if not 1 <= len(pdos) <= PDO_COUNT:
            raise ScenarioError(f"{name}: {len(pdos)} PDOs, must be 1..{PDO_COUNT}")
        result: list[Mapping] = []
        for number, pdo in enumerate(pdos, 1):
            for item in pdo:
                if len(item) != 3:
                    raise ScenarioError(f"{name}{number}: entry {item} is not (index, sub, bits)")
            entries: Mapping = tuple((int(e[0]), int(e[1]), int(e[2])) for e in pdo)
            if not 1 <= len(entries) <= MAX_ENTRIES:
                raise ScenarioError(f"{name}{number}: {len(entries)} entries, must be 1..8")
            total = 0
            for index, sub, bits in entries:
                try:
                    obj = od.entry(index, sub)
                except OdAccessError as err:
                    raise ScenarioError(f"{name}{number}: {err.message}") from err
                direction_ok = obj.writable if rx else obj.readable
                if not obj.pdo_mappable or not direction_ok or obj.bits != bits:
                    raise ScenarioError(
                        f"{name}{number}: {obj.where()} cannot be mapped with {bits} bits "
                        f"(PDOMapping={int(obj.pdo_mappable)}, {obj.access}, {obj.bits} bits)"
                    )
                total += bits
            if total > MAX_PDO_BITS:
                raise ScenarioError(f"{name}{number}: {total} bits exceed {MAX_PDO_BITS}")
            result.append(entries)
        return tuple(result)

    # -- derived values

    @property
    def rpdos(self) -> tuple[Mapping, ...]:
        """RPDO mappings (resolved)."""
        assert self.rpdo is not None
        return self.rpdo

    @property
    def tpdos(self) -> tuple[Mapping, ...]:
        """TPDO mappings (resolved)."""
        assert self.tpdo is not None
        return self.tpdo

    @property
    def m_per_inc(self) -> float:
        """Table travel per motor encoder increment, m."""
        return self.feed_constant_m_per_rev / self.encoder_counts_per_rev

    @property
    def feed_constant_nm(self) -> int:
        """0x2200.2 value, nm/rev."""
        return round(self.feed_constant_m_per_rev * 1e9)

    @property
    def scale_resolution_nm(self) -> int:
        """0x2200.1 value, nm."""
        return round(self.scale_resolution_m * 1e9)

    @property
    def rated_torque_mNm(self) -> int:
        """0x6076 value, mN m."""
        return round(self.rated_torque_Nm * 1e3)

    @property
    def following_error_window_inc(self) -> int:
        """0x6065 value, inc."""
        return round(self.following_error_window_m / self.m_per_inc)

    @property
    def max_torque_permille(self) -> int:
        """0x6072 value for ``gains.torque_limit_Nm``, ‰ of the rated torque."""
        limit = (self.gains or FirmwareGains()).torque_limit_Nm
        return round(limit / self.rated_torque_Nm * 1000.0)

    @property
    def cycle_s(self) -> float:
        """Bus cycle, s."""
        return self.cycle_us * 1e-6

    def periodic_frames(self, name: str | None = None) -> list[PeriodicFrame]:
        """The cyclic frames of this axis (RPDOs and TPDOs), for the bus-load budget; the SYNC
        is shared by all axes and not included."""
        label = name or f"node{self.node_id}"
        frames = [
            PeriodicFrame(f"{label}.RPDO{n}", sum(e[2] for e in pdo) // 8, self.cycle_s)
            for n, pdo in enumerate(self.rpdos, 1)
        ]
        frames += [
            PeriodicFrame(f"{label}.TPDO{n}", sum(e[2] for e in pdo) // 8, self.cycle_s)
            for n, pdo in enumerate(self.tpdos, 1)
        ]
        return frames
