"""Building a :class:`~cosim.scenario_sections.Scenario` from a parsed machine file:
every key typed and range-checked, the cross-field checks, PDO mappings and ``--set``
overrides. Every error names the dotted key, e.g. ``experiments.move.v_max_m_s = -1 must be
> 0``.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import types
import typing
from pathlib import Path
from typing import Any

from cosim.errors import ScenarioError
from cosim.scenario_sections import ChirpSection, Scenario
from drivers.od import REAL32_MAX


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


#: The largest magnitude of a float key: what a drive's REAL32 object holds (a float of the
#: machine file may be written to one); no physical setting comes near it.
FLOAT_MAX = REAL32_MAX


def _shown(value: Any) -> str:
    """``value`` for a message: its repr, a long integer shortened (``1.000e+300``)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**18:
        digits = str(abs(value)) if value.bit_length() < 14_000 else ""
        if not digits:
            return "a huge integer"
        sign = "-" if value < 0 else ""
        return f"{sign}{digits[0]}.{digits[1:4]}e+{len(digits) - 1} (an integer)"
    if isinstance(value, str) and len(value) > 200:
        return f"{value[:40]!r}... ({len(value)} characters)"
    return repr(value)


def _coerce(value: Any, tp: Any, key: str, base: Any = None) -> Any:
    """Check ``value`` against the annotation ``tp``; return it (ints widen to float). A
    table for a section starts from ``base``, the section's default (so a partly given
    ``[experiments.velocity_loop]`` keeps the velocity loop's defaults, not the class's)."""
    origin = typing.get_origin(tp)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ScenarioError(f"{key} must be a table, got {_shown(value)}")
        return _build(tp, value, key, base)
    if origin is list:
        (item_tp,) = typing.get_args(tp)
        if not isinstance(value, list):
            raise ScenarioError(f"{key} must be a list, got {_shown(value)}")
        return [_coerce(v, item_tp, f"{key}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            raise ScenarioError(f"{key} must be a table, got {_shown(value)}")
        out: dict[str, Any] = {}
        for k, v in value.items():
            if isinstance(v, (bool, int, float)):
                if isinstance(v, float) and not math.isfinite(v):
                    raise ScenarioError(f"{key}.{k} = {v!r} is not finite")
                out[k] = v
            else:
                what = "a table" if isinstance(v, dict) else "a list" if isinstance(
                    v, list) else _shown(v)
                raise ScenarioError(f"{key}.{k} = {what} must be a number or a boolean")
        return out
    if origin in (types.UnionType, typing.Union):
        for alt in typing.get_args(tp):
            try:
                return _coerce(value, alt, key)
            except ScenarioError:
                continue
        raise ScenarioError(f"{key} = {_shown(value)} has the wrong type")
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{key} = {_shown(value)} must be true or false")
        return value
    if tp is int:
        # bool is an int in Python: true/false (and 1.0) are refused for an integer key.
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{key} = {_shown(value)} must be an integer"
                                + (" (not a boolean)" if isinstance(value, bool) else ""))
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{key} = {_shown(value)} must be a number")
        if isinstance(value, int) and abs(value) > FLOAT_MAX:
            raise ScenarioError(f"{key} = {_shown(value)} is beyond {FLOAT_MAX:g}, the largest "
                                "value a drive's REAL32 holds")
        if not math.isfinite(value):
            raise ScenarioError(f"{key} = {value!r} is not finite")
        if abs(value) > FLOAT_MAX:
            raise ScenarioError(f"{key} = {value!r} is beyond {FLOAT_MAX:g}, the largest "
                                "value a drive's REAL32 holds")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{key} = {_shown(value)} must be a string")
        return value
    raise ScenarioError(f"{key}: unsupported type {_type_name(tp)}")  # pragma: no cover


def _check_range(value: Any, meta: dict[str, Any], key: str) -> None:
    if "range" not in meta or isinstance(value, bool):
        return
    lo, hi, inclusive = meta["range"]
    ok = (lo <= value <= hi) if inclusive else (lo < value <= hi)
    if not ok:
        bound = f">= {lo}" if inclusive else f"> {lo}"
        upper = "" if hi == math.inf else f" and <= {hi}"
        raise ScenarioError(f"{key} = {_shown(value)} must be {bound}{upper}")


def _field_default(f: dataclasses.Field[Any]) -> Any:
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None if f.default is dataclasses.MISSING else f.default


def _build(cls: type, data: dict[str, Any], prefix: str, base: Any = None) -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = f"{prefix}." if prefix else ""
        raise ScenarioError(
            f"unknown key {where}{unknown[0]!s}; valid keys here: {', '.join(sorted(fields))}"
        )
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        key = f"{prefix}.{name}" if prefix else name
        default = getattr(base, name) if base is not None else _field_default(fields[name])
        coerced = _coerce(value, hints[name], key,
                          default if dataclasses.is_dataclass(default) else None)
        _check_range(coerced, dict(fields[name].metadata), key)
        kwargs[name] = coerced
    # Nested sections given only partially keep their defaults for the rest: those of the
    # section where it has its own (``base``), else the class's.
    return cls(**kwargs) if base is None else dataclasses.replace(base, **kwargs)


def _validate(sc: Scenario) -> None:
    """Cross-field checks that a single key's type/range cannot express."""
    t = sc.timing
    if (t.bus_cycle_us * 1000) % (t.drive_tick_us * 1000) or t.bus_cycle_us < t.drive_tick_us:
        raise ScenarioError(
            f"timing.bus_cycle_us = {t.bus_cycle_us} must be a whole multiple of "
            f"timing.drive_tick_us = {t.drive_tick_us}"
        )
    if t.bus_cycle_us // t.drive_tick_us > 16:
        raise ScenarioError(
            f"timing.bus_cycle_us / timing.drive_tick_us = {t.bus_cycle_us // t.drive_tick_us} "
            "exceeds the 16 drive ticks per cycle the firmware traces"
        )
    for name in ("mechanics", "velocity_loop"):
        ch: ChirpSection = getattr(sc.experiments, name)
        nyquist = 0.5e6 / t.drive_tick_us
        if not ch.f_start_Hz < ch.f_end_Hz <= nyquist:
            raise ScenarioError(
                f"experiments.{name}: need f_start_Hz < f_end_Hz <= {nyquist:g} Hz (Nyquist of "
                f"the drive tick), got {ch.f_start_Hz} and {ch.f_end_Hz}"
            )
        if len(ch.band_Hz) != 2 or not ch.band_Hz[0] < ch.band_Hz[1]:
            raise ScenarioError(f"experiments.{name}.band_Hz = {ch.band_Hz} must be [lo, hi]")
        _check_sweep(f"experiments.{name}", ch.f_start_Hz, ch.f_end_Hz, ch.band_Hz,
                     ch.duration_s)
    sh = sc.experiments.shaker
    if not sh.f_start_Hz < sh.f_end_Hz <= 0.5e6 / t.drive_tick_us:
        raise ScenarioError(
            f"experiments.shaker: need f_start_Hz < f_end_Hz <= Nyquist, got {sh.f_start_Hz} "
            f"and {sh.f_end_Hz}"
        )
    if len(sh.band_Hz) != 2 or not sh.band_Hz[0] < sh.band_Hz[1]:
        raise ScenarioError(f"experiments.shaker.band_Hz = {sh.band_Hz} must be [lo, hi]")
    # the shaker's sweep is also the drives' torque chirp of the identification (sweep)
    _check_sweep("experiments.shaker", sh.f_start_Hz, sh.f_end_Hz, sh.band_Hz, sh.duration_s)
    if sc.experiments.move.position_feedback not in ("scale", "motor"):
        raise ScenarioError(
            f"experiments.move.position_feedback = {sc.experiments.move.position_feedback!r} "
            "must be 'scale' or 'motor'"
        )
    if sc.experiments.move.distance_m == 0:
        raise ScenarioError("experiments.move.distance_m = 0.0: the move needs a length (the "
                            "signed travel of the table, m); its settling and overshoot are "
                            "measured against it")
    _check_interpolation_period(t.bus_cycle_us)
    _validate_output(sc)
    _validate_bus(sc)
    parse_pdo_mappings(sc.drive.rpdo, "drive.rpdo")
    parse_pdo_mappings(sc.drive.tpdo, "drive.tpdo")
    for i, ax in enumerate(sc.axes):
        parse_pdo_mappings(ax.rpdo, f"axes[{i}].rpdo")
        parse_pdo_mappings(ax.tpdo, f"axes[{i}].tpdo")
        travel = ax.travel_m
        if travel and not (len(travel) == 2 and all(isinstance(v, (int, float)) and
                                                    math.isfinite(v) for v in travel)
                           and travel[0] < travel[1]):
            raise ScenarioError(f"axes[{i}].travel_m = {travel!r} must be [min, max] in m, "
                                "min < max")
    _validate_machine(sc)
    if sc.drive.heartbeat_consumer_ms and not sc.cnc.heartbeat_ms:
        raise ScenarioError(
            f"drive.heartbeat_consumer_ms = {sc.drive.heartbeat_consumer_ms} needs a CNC "
            "heartbeat: cnc.heartbeat_ms = 0 would fault the drive"
        )
    if 0 < sc.drive.heartbeat_consumer_ms <= sc.cnc.heartbeat_ms:
        raise ScenarioError(
            f"drive.heartbeat_consumer_ms = {sc.drive.heartbeat_consumer_ms} must exceed "
            f"cnc.heartbeat_ms = {sc.cnc.heartbeat_ms} (CiA 301: consumer > producer time)"
        )
    if 0 < sc.cnc.drive_heartbeat_timeout_ms <= sc.drive.heartbeat_ms or (
        sc.cnc.drive_heartbeat_timeout_ms and not sc.drive.heartbeat_ms
    ):
        raise ScenarioError(
            f"cnc.drive_heartbeat_timeout_ms = {sc.cnc.drive_heartbeat_timeout_ms} must exceed "
            f"drive.heartbeat_ms = {sc.drive.heartbeat_ms} (and that must not be 0)"
        )


def _check_sweep(key: str, f_start_Hz: float, f_end_Hz: float, band_Hz: list[float],
                 duration_s: float) -> None:
    """A chirp's fit band within its sweep; one sweep within what the drive's measuring
    function traces (:data:`drivers.measuring.MAX_DURATION_S`)."""
    from drivers.measuring import MAX_DURATION_S

    lo, hi = band_Hz
    if not f_start_Hz <= lo < hi <= f_end_Hz:
        raise ScenarioError(
            f"{key}.band_Hz = [{lo!r}, {hi!r}] must lie within the sweep {key}.f_start_Hz.."
            f"f_end_Hz = {f_start_Hz:g}..{f_end_Hz:g} Hz (the fit needs excited frequencies, "
            "and the sweep ends at or below the Nyquist frequency of the drive tick)")
    if duration_s > MAX_DURATION_S:
        raise ScenarioError(
            f"{key}.duration_s = {duration_s!r} s is longer than the drive's measuring "
            f"function traces: at most {MAX_DURATION_S:g} s per sweep (raise {key}.repeats "
            "for more averages)")


def _check_interpolation_period(cycle_us: int) -> None:
    """The bus cycle as the drives' interpolation period 0x60C2 codes it (value ≤ 255 of
    1 ms, 100 µs, 10 µs or 1 µs)."""
    from cosim.cnc.drive_config import interpolation_period

    try:
        interpolation_period(cycle_us)
    except ScenarioError:
        raise ScenarioError(
            f"timing.bus_cycle_us = {cycle_us} cannot be told to the drives as their "
            "interpolation period (0x60C2: at most 255 units of 1 ms, 100 µs, 10 µs or 1 µs, "
            "e.g. 1000, 2000, 2500, 4000)") from None


def _validate_output(sc: Scenario) -> None:
    """``output.trace`` of a machine file: a bare file name in the output folder."""
    trace = sc.output.trace
    if Path(trace).name != trace or trace in (".", "..") or "/" in trace or "\\" in trace:
        raise ScenarioError(
            f"output.trace = {trace!r} must be a bare file name (the trace is written in the "
            "output folder); a trace elsewhere is given on the command line (--trace PATH)")


def _validate_bus(sc: Scenario) -> None:
    """``bus.spec`` parses, and keeps the CAN traffic on this machine unless
    ``bus.allow_network`` (:func:`drivers.bus.network_exposure`)."""

    b = sc.bus
    refuse_network_bus(b.spec, "bus.spec", allowed=b.allow_network,
                       how_to_allow="bus.allow_network = true", bitrate=b.bitrate)


def refuse_network_bus(text: str, key: str, *, allowed: bool, how_to_allow: str,
                       bitrate: int | None = None) -> None:
    """Refuse the bus ``text`` (given as ``key``: a scenario key or a command-line option)
    when it does not parse, or when its frames leave this machine
    (:func:`drivers.bus.network_exposure`) and ``allowed`` is False.

    Raises
    ------
    ScenarioError
        Naming ``key``, the spec and, for a network bus, ``how_to_allow``.
    """
    from drivers.bus import BusSpec, network_exposure
    from drivers.errors import BusConfigError

    try:
        spec = BusSpec.parse(text, bitrate=bitrate)
    except BusConfigError as err:
        raise ScenarioError(f"{key} = {text!r}: {err}") from None
    reason = network_exposure(spec)
    if reason is not None and not allowed:
        raise ScenarioError(
            f"{key} = {text!r}: {reason}; anyone on that network could read the drives' "
            "frames and send them commands. Use a local bus (virtual, socketcan, a USB "
            f"adapter), or allow it with {how_to_allow}")


def _validate_machine(sc: Scenario) -> None:
    """``[machine]`` and ``[[axes]]``: names, node IDs and ports that can be checked without
    the FMU (the FMU itself is checked by :mod:`cosim.plant_check` when it is opened)."""
    m = sc.machine
    if m.firmware_path not in ("fast", "python"):
        raise ScenarioError(
            f"machine.firmware_path = {m.firmware_path!r} must be 'fast' or 'python'"
        )
    if m.drive_type not in ("servo", "hydraulic"):
        raise ScenarioError(f"machine.drive_type = {m.drive_type!r} must be 'servo' or "
                            "'hydraulic'")
    if not _NAME.match(m.name) or len(m.name) > MAX_NAME_LENGTH:
        raise ScenarioError(f"machine.name = {_shown(m.name)} must be a name of letters, digits, "
                            f"'_' and '-', at most {MAX_NAME_LENGTH} long, starting with a "
                            "letter (it names the output folder and the entities)")
    if not m.fmu:
        raise ScenarioError("machine.fmu is empty: name a shipped plant or the path of an FMU")
    if not sc.axes:
        raise ScenarioError("the machine has no [[axes]]: give one [[axes]] table per drive "
                            "(name, node_id and its [axes.ports])")
    seen: dict[int, str] = {}
    for i, ax in enumerate(sc.axes):
        key = f"axes[{i}] ({ax.name})"
        if not _NAME.match(ax.name):
            raise ScenarioError(f"axes[{i}].name = {ax.name!r} must be a name of letters, "
                                "digits, '_' and '-'")
        if ax.node_id in seen:
            raise ScenarioError(f"{key}.node_id = {ax.node_id} is also the node ID of "
                                f"{seen[ax.node_id]}")
        seen[ax.node_id] = key
        if ax.node_id == sc.cnc.node_id:
            raise ScenarioError(f"{key}.node_id = {ax.node_id} is cnc.node_id; they must differ")
        if m.firmware_path == "fast" and not ax.firmware_prefix:
            raise ScenarioError(f"{key}.firmware_prefix is empty: the fast path needs the "
                                "prefix of the drive's firmware variables in the FMU")
    prefixes = [ax.firmware_prefix for ax in sc.axes if ax.firmware_prefix]
    if len(set(prefixes)) != len(prefixes):
        raise ScenarioError(f"axes[].firmware_prefix = {prefixes}: every drive needs its own")
    names = [ax.name for ax in sc.axes]
    for i, name in enumerate(names):
        if name in names[:i] and names[i - 1] != name:
            raise ScenarioError(f"axes[{i}].name = {name!r}: the drives of one axis "
                                "(master first) must follow each other")


_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]*$")
#: Longest ``machine.name`` (it names folders and files).
MAX_NAME_LENGTH = 64


_PDO_OBJECT = re.compile(r"^0x([0-9A-Fa-f]{4})\.(\d{1,3}):(\d{1,2})$")


def parse_pdo_mappings(
    pdos: list[list[str]], key: str
) -> tuple[tuple[tuple[int, int, int], ...], ...]:
    """PDO mappings from ``[["0x6041.0:16", "0x6064.0:32"], ...]`` to (index, sub, bits).

    Raises
    ------
    ScenarioError
        Naming the item that is not ``0xIIII.S:BITS`` with BITS in 8, 16, 32 (or 1..64 as the
        drive's EDS allows: checked again at bring-up), or a PDO over 64 bits.
    """
    out = []
    for n, pdo in enumerate(pdos):
        entries = []
        for i, item in enumerate(pdo):
            m = _PDO_OBJECT.match(item.strip()) if isinstance(item, str) else None
            if m is None:
                raise ScenarioError(
                    f"{key}[{n}][{i}] = {item!r}: expected an object as \"0xIIII.S:BITS\", "
                    "e.g. \"0x6064.0:32\""
                )
            index, sub, bits = int(m[1], 16), int(m[2]), int(m[3])
            if sub > 255 or not 1 <= bits <= 64:
                raise ScenarioError(f"{key}[{n}][{i}] = {item!r}: sub-index or bit length out "
                                    "of range")
            entries.append((index, sub, bits))
        if not entries or sum(e[2] for e in entries) > 64:
            raise ScenarioError(f"{key}[{n}] = {pdo!r}: a PDO maps 1 to 64 bits")
        out.append(tuple(entries))
    return tuple(out)


def scenario_from_dict(data: dict[str, Any]) -> Scenario:
    """Validate a parsed TOML document into a :class:`Scenario`.

    Raises
    ------
    ScenarioError
        On any unknown key, wrong type or out-of-range value (the message names it).
    """
    sc = _build(Scenario, data, "")
    _validate(sc)
    return sc


def _parse_literal(text: str, key: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except ValueError:  # tomllib.TOMLDecodeError, or an integer of thousands of digits
        # A bare word (socketcan:vcan0) is taken as a string.
        if text and all(c not in text for c in "\"'[]{}=\n"):
            return text
        raise ScenarioError(f"--set {key}={text}: cannot parse the value") from None


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``KEY=VALUE`` overrides (dotted keys) to a parsed scenario document in place.

    Parameters
    ----------
    data : dict
        The parsed TOML document.
    overrides : list of str
        Items like ``drive.gains.Kp=500``, ``plant.J_m=6e-4`` or ``axes.1.node_id=5`` (a
        number indexes a list of tables: the second ``[[axes]]``).

    Returns
    -------
    dict
        ``data``, modified.

    Raises
    ------
    ScenarioError
        When an item has no ``=``, an empty key, or walks through a non-table value.
    """
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(f"--set {item!r}: expected KEY=VALUE")
        key, text = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        if not key or any(not p for p in parts):
            raise ScenarioError(f"--set {item!r}: empty key")
        node: Any = data
        for i, part in enumerate(parts[:-1]):
            node = _child(node, part, key, ".".join(parts[: i + 1]))
        last = parts[-1]
        value = _parse_literal(text.strip(), key)
        if isinstance(node, list):
            node[_list_index(node, last, key, ".".join(parts))] = value
        else:
            node[last] = value
    return data


def _list_index(items: list[Any], part: str, key: str, where: str) -> int:
    if not part.isdigit() or int(part) >= len(items):
        raise ScenarioError(f"--set {key}: {where} indexes a list of {len(items)} item(s); use "
                            f"0..{len(items) - 1}")
    return int(part)


def _child(node: Any, part: str, key: str, where: str) -> Any:
    """One step of a dotted ``--set`` key: a table's key, or a list item by its index
    (``axes.1.node_id``)."""
    if isinstance(node, list):
        nxt = node[_list_index(node, part, key, where)]
    else:
        nxt = node.setdefault(part, {})
    if not isinstance(nxt, (dict, list)):
        raise ScenarioError(f"--set {key}: {where} is a value, not a table")
    return nxt
