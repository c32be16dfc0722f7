"""Reading Rerun recordings back (rerun-sdk 0.41): scalar series and their legend names,
text logs, state changes, images, 3D poses, static 3D boxes and labels, the stored
blueprint (its views and their visible time spans, its root tabs, its time panel) and the
cameras of its 3D views; the chunk counts of its stores.

Written for tests and for users who post-process a run: ``read_recording`` gives
``{entity: (t_ns, values)}`` on the ``sim_time`` timeline, exactly as logged by
:class:`cosim.rerun_log.RerunRecorder`.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import rerun as rr

from cosim.rerun_conventions import (
    _BOX_CENTERS,
    _BOX_HALF_SIZES,
    _IMAGE_BLOB,
    _LEVEL,
    _PROPERTIES_PREFIX,
    _QUATERNION,
    _ROW_ID,
    _SCALARS,
    _SERIES_NAMES,
    _STATE,
    _TEXT,
    _TRANSLATION,
    _VIEW_CLASS,
    _VIEW_CONTENTS_SUFFIX,
    _VIEW_NAME,
    _VIEW_ORIGIN,
    _VIEW_QUERY,
    _VIEW_RANGES,
    _VIEW_RANGES_SUFFIX,
    TIMELINE,
    RecordingError,
    RecordingNotFoundError,
    _check_entity,
)


@dataclass(frozen=True)
class TextLogData:
    """Rows of one text-log entity, in logging order.

    Attributes
    ----------
    t_ns : numpy.ndarray
        ``sim_time`` of each row, int64 ns, non-decreasing.
    texts : list of str
        The messages.
    levels : list of str or None
        Level of each message (one of :data:`TEXT_LOG_LEVELS`), None where none was logged.
    """

    t_ns: np.ndarray
    texts: list[str]
    levels: list[str | None]


@dataclass(frozen=True)
class Transform3DData:
    """A static box and its pose over ``sim_time``, as logged by :meth:`RerunRecorder.ram_3d`.

    Rerun stores 3D vectors and quaternions as float32, so these arrays are float32.

    Attributes
    ----------
    t_ns : numpy.ndarray
        int64 ns, shape ``(n,)``, strictly increasing.
    translation_m : numpy.ndarray
        float32, shape ``(n, 3)``.
    quaternion_xyzw : numpy.ndarray
        float32, shape ``(n, 4)``, scalar last.
    half_size_m : numpy.ndarray
        float32, shape ``(3,)``: half the box extent along x, y, z.
    center_m : numpy.ndarray
        float32, shape ``(3,)``: box centre in the entity's own frame.
    """

    t_ns: np.ndarray
    translation_m: np.ndarray
    quaternion_xyzw: np.ndarray
    half_size_m: np.ndarray
    center_m: np.ndarray


@dataclass(frozen=True)
class BlueprintView:
    """One view of the blueprint stored in a recording.

    Attributes
    ----------
    kind : str
        Rerun's view class identifier, e.g. ``"TimeSeries"``, ``"TextLog"``, ``"2D"``,
        ``"3D"``.
    origin : str
        The view's space origin, an entity path.
    name : str or None
        Display name, if one was given.
    contents : tuple of str
        The view's entity-path query, e.g. ``("$origin/velocity_cmd", "$origin/velocity")``.
    time_range : (int, int) or None
        The span of ``sim_time`` the view shows, ``(start_ns, end_ns)``, when its visible
        time range on ``sim_time`` has absolute boundaries (a move tab's plots); None when
        it shows the view class's default range.
    """

    kind: str
    origin: str
    name: str | None
    contents: tuple[str, ...] = ()
    time_range: tuple[int, int] | None = None

    def shows(self, entity: str) -> bool:
        """Whether the view's query takes in ``entity``: ``$origin`` resolved, a trailing
        ``/**`` matching the path and everything below it, ``-`` rules excluding (the last
        matching rule wins, as in rerun)."""
        shown = False
        for rule in self.contents:
            rule = rule.strip()
            include = not rule.startswith("-")
            rule = rule.lstrip("+-").strip().replace("$origin", self.origin.rstrip("/"))
            if rule.endswith("/**"):
                base = rule[:-3]
                hit = entity == base or entity.startswith(base + "/") or base == ""
            else:
                hit = entity == rule
            if hit:
                shown = include
        return shown


# ----------------------------------------------------------------------------------------
# Writer
# ----------------------------------------------------------------------------------------


def _open(path: Path) -> rr.chunk.RrdReader:
    path = Path(path)
    if not path.is_file():
        raise RecordingNotFoundError(f"recording {str(path)!r} does not exist")
    try:
        return rr.chunk.RrdReader(path)
    except Exception as err:  # rerun raises ValueError/OSError on a corrupt file
        raise RecordingError(f"cannot read recording {str(path)!r}: {err}") from err


def _collect(path: Path, what: str, **filters: Any) -> rr.chunk.ChunkStore:
    """The recording's chunks that pass ``LazyChunkStream.filter(**filters)``."""
    reader = _open(path)
    try:
        return reader.stream().filter(**filters).collect()
    except Exception as err:
        raise RecordingError(f"cannot read {what} from {str(path)!r}: {err}") from err


def _rows_by_time_then_log_order(batches: list[pa.RecordBatch], columns: list[str]) -> pa.Table:
    """Concatenate chunk batches and sort by ``sim_time`` then row id (= logging order).

    Rerun row ids are TUIDs: a big-endian wall-clock ns prefix plus a counter, so their
    byte order is the order of logging.
    """
    keep = [TIMELINE, _ROW_ID, *columns]
    tables = []
    for rb in batches:
        cols = {}
        for c in keep:
            if c in rb.schema.names:
                arr = rb.column(c)
                # Strip rerun's Arrow extension type (TUID) so pyarrow can sort the bytes.
                if isinstance(arr.type, pa.ExtensionType):
                    arr = arr.storage
                cols[c] = arr
            else:
                cols[c] = pa.nulls(rb.num_rows)
        tables.append(pa.table(cols))
    if not tables:
        return pa.table({c: pa.array([]) for c in keep})
    table = pa.concat_tables(tables, promote_options="permissive")
    return table.sort_by([(TIMELINE, "ascending"), (_ROW_ID, "ascending")])


def _times_ns(column: pa.ChunkedArray | pa.Array) -> np.ndarray:
    return np.asarray(column.cast(pa.int64()).to_numpy(zero_copy_only=False), dtype=np.int64)


def read_recording(path: Path, contents: str = "/**") -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Read every scalar series of a recording.

    Parameters
    ----------
    path : pathlib.Path
        The ``.rrd`` file (a file without a footer, left by a crashed run, also works).
    contents : str
        Rerun entity-path filter, e.g. ``"/**"`` (all) or ``"/press/ram/**"``.

    Returns
    -------
    dict of str to (numpy.ndarray, numpy.ndarray)
        Entity path -> ``(t_ns, values)``: ``t_ns`` int64 ns, strictly increasing, shape
        ``(n,)``; ``values`` float64, shape ``(n,)`` for one series per entity or
        ``(n, k)`` for ``k``. All chunks of an entity are merged.

    Raises
    ------
    RecordingNotFoundError
        If the file does not exist.
    RecordingError
        If the file cannot be read, or an entity repeats a time stamp (the DataFusion view
        would silently keep only one of the samples), or mixes series widths.
    """
    store = _collect(
        path, "scalar series", content=contents, has_timeline=TIMELINE, components=_SCALARS
    )
    # Count the samples actually logged, to detect any collapsed by the one-row-per-time view.
    logged: dict[str, int] = {}
    for chunk in store.stream():
        column = chunk.to_record_batch().column(_SCALARS)
        n_logged = len(column) - column.null_count
        logged[chunk.entity_path] = logged.get(chunk.entity_path, 0) + n_logged
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for entity in sorted(logged):
        try:
            table = (
                store.reader(index=TIMELINE, contents=entity).sort(TIMELINE).to_arrow_table()
            )
        except Exception as err:
            raise RecordingError(f"cannot query {entity} in {str(path)!r}: {err}") from err
        column = table.column(f"{entity}:{_SCALARS}")
        present = pc.invert(pc.is_null(column))
        table = table.filter(present)
        column = table.column(f"{entity}:{_SCALARS}")
        t = _times_ns(table.column(TIMELINE))
        if t.size != logged[entity]:
            raise RecordingError(
                f"{entity} in {str(path)!r}: {logged[entity]} samples logged but only {t.size} "
                "distinct sim_time stamps; repeated time stamps cannot be read back"
            )
        widths = pc.list_value_length(column).to_numpy(zero_copy_only=False)
        width = int(widths[0]) if widths.size else 1
        if widths.size and not np.all(widths == width):
            raise RecordingError(
                f"{entity} in {str(path)!r}: rows hold {sorted(set(widths.tolist()))} "
                "scalars; a series entity must keep one width"
            )
        flat = pc.list_flatten(column).to_numpy(zero_copy_only=False).astype(np.float64, copy=False)
        values = flat if width == 1 else flat.reshape(t.size, width)
        out[entity] = (t, values)
    return out


def read_text_log(path: Path, entity: str) -> TextLogData:
    """Read every message of a text-log entity, repeated time stamps included.

    Parameters
    ----------
    path : pathlib.Path
        The ``.rrd`` file.
    entity : str
        The text-log entity, e.g. :data:`BUS_FRAMES_ENTITY`.

    Returns
    -------
    TextLogData
        Messages sorted by ``sim_time``, and in logging order within one time stamp.

    Raises
    ------
    RecordingNotFoundError
        If the file does not exist.
    RecordingError
        If the file cannot be read or holds no text log at ``entity``.
    """
    _check_entity(entity)
    store = _collect(
        path,
        f"text log {entity}",
        content=entity,
        has_timeline=TIMELINE,
        components=[_TEXT, _LEVEL],
    )
    batches = [c.to_record_batch() for c in store.stream()]
    if not batches:
        raise RecordingError(f"{str(path)!r} holds no text log at {entity}")
    table = _rows_by_time_then_log_order(batches, [_TEXT, _LEVEL])
    table = table.filter(pc.invert(pc.is_null(table.column(_TEXT))))
    texts = [row[0] for row in table.column(_TEXT).to_pylist()]
    levels = [None if row is None else row[0] for row in table.column(_LEVEL).to_pylist()]
    return TextLogData(t_ns=_times_ns(table.column(TIMELINE)), texts=texts, levels=levels)


@dataclass(frozen=True)
class StateData:
    """The state changes of one entity (``rr.StateChange``), in time order.

    Attributes
    ----------
    t_ns : numpy.ndarray
        ``sim_time`` of each change, int64 ns, strictly increasing.
    states : list of str
        The state entered at each time (an empty string: no state, a gap).
    """

    t_ns: np.ndarray
    states: list[str]


def read_states(path: Path, entity: str) -> StateData:
    """Read the state changes logged by :meth:`RerunRecorder.states`.

    Parameters
    ----------
    path : pathlib.Path
        The ``.rrd`` file.
    entity : str
        The state entity, e.g. ``/ballscrew/x/cia402_state``.

    Returns
    -------
    StateData

    Raises
    ------
    RecordingNotFoundError
        If the file does not exist.
    RecordingError
        If the file cannot be read or holds no state change at ``entity``.
    """
    _check_entity(entity)
    store = _collect(path, f"states {entity}", content=entity, has_timeline=TIMELINE,
                     components=_STATE)
    batches = [c.to_record_batch() for c in store.stream()]
    if not batches:
        raise RecordingError(f"{str(path)!r} holds no state change at {entity}")
    table = _rows_by_time_then_log_order(batches, [_STATE])
    table = table.filter(pc.invert(pc.is_null(table.column(_STATE))))
    states = [row[0] if row else "" for row in table.column(_STATE).to_pylist()]
    return StateData(t_ns=_times_ns(table.column(TIMELINE)), states=states)


def read_series_names(path: Path, contents: str = "/**") -> dict[str, list[str]]:
    """The legend names (unit included, ``"position [mm]"``) of the scalar series.

    Parameters
    ----------
    path : pathlib.Path
        The ``.rrd`` file.
    contents : str
        Rerun entity-path filter.

    Returns
    -------
    dict of str to list of str
        Entity path -> the static ``SeriesLines`` names, one per series of the entity.

    Raises
    ------
    RecordingNotFoundError
        If the file does not exist.
    RecordingError
        If the file cannot be read.
    """
    store = _collect(path, "series names", content=contents, is_static=True,
                     components=_SERIES_NAMES)
    out: dict[str, list[str]] = {}
    for chunk in store.stream():
        cells = [c for c in chunk.to_record_batch().column(_SERIES_NAMES).to_pylist() if c]
        if cells:
            out[chunk.entity_path] = [str(n) for n in cells[-1]]
    return dict(sorted(out.items()))


def read_images(path: Path, entity: str) -> list[tuple[int | None, bytes]]:
    """Read the encoded images logged at ``entity``.

    Parameters
    ----------
    path : pathlib.Path
        The ``.rrd`` file.
    entity : str
        The image entity.

    Returns
    -------
    list of (int or None, bytes)
        ``(t_ns, file bytes)`` per image, static ones first with ``t_ns`` None, then by
        time.

    Raises
    ------
    RecordingNotFoundError
        If the file does not exist.
    RecordingError
        If the file cannot be read or holds no image at ``entity``.
    """
    _check_entity(entity)
    store = _collect(path, f"images {entity}", content=entity, components=_IMAGE_BLOB)
    found: list[tuple[int | None, bytes, bytes]] = []
    for chunk in store.stream():
        rb = chunk.to_record_batch()
        times = _times_ns(rb.column(TIMELINE)) if TIMELINE in rb.schema.names else None
        row_ids = rb.column(_ROW_ID)
        row_ids = row_ids.storage if isinstance(row_ids.type, pa.ExtensionType) else row_ids
        blobs = rb.column(_IMAGE_BLOB)
        for i in range(rb.num_rows):
            cell = blobs[i]
            if not cell.is_valid:
                continue
            data = cell.values[0].values.to_numpy(zero_copy_only=False).tobytes()
            found.append((None if times is None else int(times[i]), row_ids[i].as_py(), data))
    if not found:
        raise RecordingError(f"{str(path)!r} holds no image at {entity}")
    found.sort(key=lambda x: (x[0] is not None, x[0] or 0, x[1]))
    return [(t, data) for t, _, data in found]


def read_transform_3d(path: Path, entity: str) -> Transform3DData:
    """Read the box and poses logged by :meth:`RerunRecorder.ram_3d`.

    Parameters
    ----------
    path : pathlib.Path
        The ``.rrd`` file.
    entity : str
        The box entity.

    Returns
    -------
    Transform3DData
        The static box and the poses sorted by ``sim_time``.

    Raises
    ------
    RecordingNotFoundError
        If the file does not exist.
    RecordingError
        If the file cannot be read or has no box or no pose at ``entity``.
    """
    _check_entity(entity)
    boxes = _collect(path, f"box {entity}", content=entity, is_static=True,
                     components=[_BOX_HALF_SIZES, _BOX_CENTERS])
    half: np.ndarray | None = None
    center = np.zeros(3, dtype=np.float32)
    for chunk in boxes.stream():
        rb = chunk.to_record_batch()
        if _BOX_HALF_SIZES in rb.schema.names:
            half = np.asarray(rb.column(_BOX_HALF_SIZES).to_pylist()[-1][0], dtype=np.float32)
        if _BOX_CENTERS in rb.schema.names:
            center = np.asarray(rb.column(_BOX_CENTERS).to_pylist()[-1][0], dtype=np.float32)
    if half is None:
        raise RecordingError(f"{str(path)!r} holds no static Boxes3D at {entity}")
    poses = _collect(path, f"poses {entity}", content=entity, has_timeline=TIMELINE,
                     components=[_TRANSLATION, _QUATERNION])
    batches = [c.to_record_batch() for c in poses.stream()]
    if not batches:
        raise RecordingError(f"{str(path)!r} holds no Transform3D over sim_time at {entity}")
    table = _rows_by_time_then_log_order(batches, [_TRANSLATION, _QUATERNION])

    def vectors(name: str, width: int) -> np.ndarray:
        # list<fixed_size_list<float32, width>>: one vector per row.
        flat = pc.list_flatten(pc.list_flatten(table.column(name)))
        return flat.to_numpy(zero_copy_only=False).astype(np.float32).reshape(-1, width)

    translation = vectors(_TRANSLATION, 3)
    quaternion = vectors(_QUATERNION, 4)
    t = _times_ns(table.column(TIMELINE))
    if translation.shape[0] != t.size or quaternion.shape[0] != t.size:
        raise RecordingError(
            f"{entity} in {str(path)!r}: {t.size} poses but {translation.shape[0]} translations "
            f"and {quaternion.shape[0]} quaternions"
        )
    return Transform3DData(
        t_ns=t, translation_m=translation, quaternion_xyzw=quaternion,
        half_size_m=half, center_m=center,
    )


def list_entities(path: Path) -> dict[str, list[str]]:
    """The entities of a recording and their components.

    Parameters
    ----------
    path : pathlib.Path
        The ``.rrd`` file.

    Returns
    -------
    dict of str to list of str
        Entity path -> sorted component names (e.g. ``"Scalars:scalars"``); rerun's own
        ``/__properties`` entity is left out.

    Raises
    ------
    RecordingNotFoundError
        If the file does not exist.
    RecordingError
        If the file cannot be read.
    """
    reader = _open(path)
    try:
        schema = reader.stream().collect().schema()
    except Exception as err:
        raise RecordingError(f"cannot read {str(path)!r}: {err}") from err
    out: dict[str, set[str]] = {}
    for col in schema.component_columns():
        if col.entity_path.startswith(_PROPERTIES_PREFIX):
            continue
        out.setdefault(col.entity_path, set()).add(col.component)
    return {e: sorted(c) for e, c in sorted(out.items())}


#: Type code of an absolute boundary in rerun's ``TimeRangeBoundary`` union.
_ABSOLUTE_BOUNDARY = 2


def _absolute_span(ranges: pa.Array) -> tuple[int, int] | None:
    """The ``sim_time`` span of one ``VisibleTimeRanges:ranges`` cell, if both of its
    boundaries are absolute."""
    for i in range(len(ranges)):
        item = ranges[i]
        if item["timeline"].as_py() != TIMELINE:
            continue
        ends = []
        for key in ("start", "end"):
            boundary = item["range"][key]
            if boundary.type_code != _ABSOLUTE_BOUNDARY:
                return None
            ends.append(int(boundary.value.as_py()))
        return ends[0], ends[1]
    return None


def read_blueprint_views(path: Path) -> list[BlueprintView]:
    """The views of the blueprint stored in a recording.

    Parameters
    ----------
    path : pathlib.Path
        The ``.rrd`` file.

    Returns
    -------
    list of BlueprintView
        Sorted by kind, origin and name; empty if the file stores no blueprint.

    Raises
    ------
    RecordingNotFoundError
        If the file does not exist.
    RecordingError
        If the file cannot be read.
    """
    reader = _open(path)
    wanted = [_VIEW_CLASS, _VIEW_ORIGIN, _VIEW_NAME, _VIEW_QUERY]
    fields: dict[str, dict[str, Any]] = {}
    spans: dict[str, tuple[int, int] | None] = {}
    try:
        for entry in reader.blueprints():
            stream = reader.stream(store=entry).filter(components=[*wanted, _VIEW_RANGES])
            for chunk in stream.collect().stream():
                rb = chunk.to_record_batch()
                # A view's query and visible time range live on its child entities
                # ``/view/<id>/ViewContents`` and ``/view/<id>/VisibleTimeRanges``.
                view = chunk.entity_path.removesuffix(_VIEW_CONTENTS_SUFFIX).removesuffix(
                    _VIEW_RANGES_SUFFIX)
                for name in wanted:
                    if name in rb.schema.names:
                        cells = [c for c in rb.column(name).to_pylist() if c]
                        if cells:
                            fields.setdefault(view, {})[name] = cells[-1]
                if _VIEW_RANGES in rb.schema.names:
                    column = rb.column(_VIEW_RANGES)
                    valid = [k for k in range(len(column)) if column[k].is_valid]
                    if valid:
                        spans[view] = _absolute_span(column[valid[-1]].values)
    except Exception as err:
        raise RecordingError(f"cannot read the blueprint of {str(path)!r}: {err}") from err
    views = [
        BlueprintView(
            kind=str(f[_VIEW_CLASS][0]),
            origin=str(f[_VIEW_ORIGIN][0]) if _VIEW_ORIGIN in f else "/",
            name=str(f[_VIEW_NAME][0]) if _VIEW_NAME in f else None,
            contents=tuple(str(q) for q in f.get(_VIEW_QUERY, ())),
            time_range=spans.get(view),
        )
        for view, f in fields.items()
        if _VIEW_CLASS in f
    ]
    return sorted(views, key=lambda v: (v.kind, v.origin, v.name or ""))


@dataclass(frozen=True)
class BlueprintTimePanel:
    """The time panel of the blueprint stored in a recording (``rrb.TimePanel``).

    Attributes
    ----------
    state : str or None
        ``"Expanded"``, ``"Collapsed"`` or ``"Hidden"``; None if not set.
    timeline : str or None
        The timeline shown.
    play_state : str or None
        ``"Paused"``, ``"Playing"`` or ``"Following"``.
    loop_mode : str or None
        ``"Off"``, ``"Selection"`` or ``"All"``.
    time_selection_ns : (int, int) or None
        The selected span of the timeline, ``(start, end)``, ns.
    """

    state: str | None
    timeline: str | None
    play_state: str | None
    loop_mode: str | None
    time_selection_ns: tuple[int, int] | None


@dataclass(frozen=True)
class BlueprintTabs:
    """The tabs at the root of the blueprint stored in a recording.

    Attributes
    ----------
    names : tuple of str
        Each tab's name, in order (a view's or container's name; its kind without one).
    active : str or None
        The name of the tab shown when the recording is opened (None: the viewer's choice,
        the first).
    """

    names: tuple[str, ...]
    active: str | None


def _blueprint_cells(path: Path) -> dict[str, dict[str, Any]]:
    """Every entity of the stored blueprint(s): entity path -> component -> its last value."""
    reader = _open(path)
    out: dict[str, dict[str, Any]] = {}
    try:
        for entry in reader.blueprints():
            for chunk in reader.stream(store=entry).to_chunks():
                rb = chunk.to_record_batch()
                for name in rb.schema.names:
                    if ":" not in name or name.startswith("rerun."):
                        continue
                    cells = [c for c in rb.column(name).to_pylist() if c is not None]
                    if cells:
                        out.setdefault(chunk.entity_path, {})[name] = cells[-1]
    except Exception as err:
        raise RecordingError(f"cannot read the blueprint of {str(path)!r}: {err}") from err
    return out


def read_time_panel(path: Path) -> BlueprintTimePanel:
    """The time panel of the blueprint stored in a recording.

    Parameters
    ----------
    path : pathlib.Path
        The ``.rrd`` file.

    Returns
    -------
    BlueprintTimePanel
        Every field None when the blueprint sets none (or there is no blueprint).

    Raises
    ------
    RecordingNotFoundError
        If the file does not exist.
    RecordingError
        If the file cannot be read.
    """
    import rerun.blueprint.components as rbc

    cells = _blueprint_cells(path).get("/time_panel", {})

    def one(component: str) -> Any:
        cell = cells.get(f"TimePanelBlueprint:{component}")
        return cell[0] if cell else None

    def enum(component: str, kind: Any) -> str | None:
        value = one(component)
        return None if value is None else str(kind(value).name)

    selection = one("time_selection")
    return BlueprintTimePanel(
        state=enum("state", rbc.PanelState),
        timeline=one("timeline"),
        play_state=enum("play_state", rbc.PlayState),
        loop_mode=enum("loop_mode", rbc.LoopMode),
        time_selection_ns=(None if selection is None
                           else (int(selection["min"]), int(selection["max"]))),
    )


def read_blueprint_tabs(path: Path) -> BlueprintTabs:
    """The tabs at the root of the blueprint stored in a recording, and the active one.

    Parameters
    ----------
    path : pathlib.Path
        The ``.rrd`` file.

    Returns
    -------
    BlueprintTabs
        No names when the root is no tabs container (or there is no blueprint).

    Raises
    ------
    RecordingNotFoundError
        If the file does not exist.
    RecordingError
        If the file cannot be read.
    """
    cells = _blueprint_cells(path)
    root = cells.get("/viewport", {}).get("ViewportBlueprint:root_container")
    if not root:
        return BlueprintTabs((), None)
    root_ref = "container/" + str(uuid.UUID(bytes=bytes(root[0])))
    box = cells.get("/" + root_ref, {})
    kind = box.get("ContainerBlueprint:container_kind")
    if not kind or kind[0] != 1:  # rrb.ContainerKind.Tabs
        return BlueprintTabs((), None)

    def label(ref: str) -> str:
        entity = cells.get("/" + ref, {})
        name = (entity.get("ContainerBlueprint:display_name")
                or entity.get("ViewBlueprint:display_name"))
        if name:
            return str(name[0])
        return ref.split("/", 1)[0]

    contents = [str(c) for c in box.get("ContainerBlueprint:contents", [])]
    active = box.get("ContainerBlueprint:active_tab")
    active_ref = str(active[0]) if active else None
    return BlueprintTabs(tuple(label(c) for c in contents),
                         label(active_ref) if active_ref in contents else None)


_POINTS_LABELS = "Points3D:labels"
_POINTS_POSITIONS = "Points3D:positions"
_EYE_SUFFIX = "/EyeControls3D"
_EYE_FIELDS = {"position": "EyeControls3D:position", "look_target": "EyeControls3D:look_target",
               "eye_up": "EyeControls3D:eye_up"}


@dataclass(frozen=True)
class EyeControls3DData:
    """The fixed camera of a 3D view of the stored blueprint (``rrb.EyeControls3D``).

    Attributes
    ----------
    view : BlueprintView
        The view it belongs to.
    position : numpy.ndarray or None
        Eye position, m, float32, shape ``(3,)``; None if not set.
    look_target : numpy.ndarray or None
        The point looked at, m, float32, shape ``(3,)``; None if not set.
    eye_up : numpy.ndarray or None
        The up direction, float32, shape ``(3,)``; None if not set.
    """

    view: BlueprintView
    position: np.ndarray | None
    look_target: np.ndarray | None
    eye_up: np.ndarray | None


def read_eye_controls_3d(path: Path) -> list[EyeControls3DData]:
    """The cameras of the stored blueprint's 3D views that fix one (``eye_controls``).

    Parameters
    ----------
    path : pathlib.Path
        The ``.rrd`` file.

    Returns
    -------
    list of EyeControls3DData
        One per 3D view with eye controls, in the order of :func:`read_blueprint_views`; a
        3D view without any is left out.

    Raises
    ------
    RecordingNotFoundError
        If the file does not exist.
    RecordingError
        If the file cannot be read.
    """
    reader = _open(path)
    wanted = [_VIEW_CLASS, _VIEW_ORIGIN, _VIEW_NAME, _VIEW_QUERY, *_EYE_FIELDS.values()]
    fields: dict[str, dict[str, Any]] = {}
    try:
        for entry in reader.blueprints():
            stream = reader.stream(store=entry).filter(components=wanted)
            for chunk in stream.collect().stream():
                rb = chunk.to_record_batch()
                # a view's query and camera live on its children /view/<id>/<archetype>
                view = chunk.entity_path.removesuffix(_VIEW_CONTENTS_SUFFIX).removesuffix(
                    _EYE_SUFFIX)
                for name in wanted:
                    if name in rb.schema.names:
                        cells = [c for c in rb.column(name).to_pylist() if c]
                        if cells:
                            fields.setdefault(view, {})[name] = cells[-1]
    except Exception as err:
        raise RecordingError(f"cannot read the blueprint of {str(path)!r}: {err}") from err

    def vec(f: dict[str, Any], key: str) -> np.ndarray | None:
        cell = f.get(_EYE_FIELDS[key])
        return None if cell is None else np.asarray(cell[0], dtype=np.float32)

    out = [
        EyeControls3DData(
            view=BlueprintView(
                kind=str(f[_VIEW_CLASS][0]),
                origin=str(f[_VIEW_ORIGIN][0]) if _VIEW_ORIGIN in f else "/",
                name=str(f[_VIEW_NAME][0]) if _VIEW_NAME in f else None,
                contents=tuple(str(q) for q in f.get(_VIEW_QUERY, ())),
            ),
            position=vec(f, "position"), look_target=vec(f, "look_target"),
            eye_up=vec(f, "eye_up"),
        )
        for f in fields.values()
        if _VIEW_CLASS in f and any(c in f for c in _EYE_FIELDS.values())
    ]
    return sorted(out, key=lambda e: (e.view.kind, e.view.origin, e.view.name or ""))


@dataclass(frozen=True)
class Boxes3DData:
    """Static boxes of one entity, as logged by :meth:`RerunRecorder.boxes_3d`.

    Attributes
    ----------
    half_sizes_m : numpy.ndarray
        float32, shape ``(n, 3)``.
    centers_m : numpy.ndarray
        float32, shape ``(n, 3)``.
    """

    half_sizes_m: np.ndarray
    centers_m: np.ndarray


def read_boxes_3d(path: Path, entity: str) -> Boxes3DData:
    """Read the static boxes of an entity (the last logged, all boxes of it).

    Parameters
    ----------
    path : pathlib.Path
        The ``.rrd`` file.
    entity : str
        The entity, e.g. ``/ballscrew/scene/screw``.

    Returns
    -------
    Boxes3DData

    Raises
    ------
    RecordingNotFoundError
        If the file does not exist.
    RecordingError
        If the file cannot be read or holds no static Boxes3D at ``entity``.
    """
    _check_entity(entity)
    store = _collect(path, f"boxes {entity}", content=entity, is_static=True,
                     components=[_BOX_HALF_SIZES, _BOX_CENTERS])
    # static rows in logging order (row ids): the last logged wins, as in rerun
    table = _rows_by_time_then_log_order([c.to_record_batch() for c in store.stream()],
                                         [_BOX_HALF_SIZES, _BOX_CENTERS])
    halves = [c for c in table.column(_BOX_HALF_SIZES).to_pylist() if c]
    centers = [c for c in table.column(_BOX_CENTERS).to_pylist() if c]
    half = halves[-1] if halves else None
    center = centers[-1] if centers else None
    if not half:
        raise RecordingError(f"{str(path)!r} holds no static Boxes3D at {entity}")
    hs = np.asarray(half, dtype=np.float32).reshape(-1, 3)
    ct = (np.zeros_like(hs) if not center
          else np.asarray(center, dtype=np.float32).reshape(-1, 3))
    return Boxes3DData(half_sizes_m=hs, centers_m=ct)


def read_labels_3d(path: Path, entity: str) -> list[str]:
    """The labels of the static ``Points3D`` at ``entity`` (:meth:`RerunRecorder.label_3d`;
    the last logged).

    Parameters
    ----------
    path : pathlib.Path
        The ``.rrd`` file.
    entity : str
        The label entity.

    Returns
    -------
    list of str

    Raises
    ------
    RecordingNotFoundError
        If the file does not exist.
    RecordingError
        If the file cannot be read or holds no labelled point at ``entity``.
    """
    _check_entity(entity)
    store = _collect(path, f"labels {entity}", content=entity, is_static=True,
                     components=[_POINTS_LABELS, _POINTS_POSITIONS])
    # static rows in logging order (row ids): the last logged wins, as in rerun
    table = _rows_by_time_then_log_order([c.to_record_batch() for c in store.stream()],
                                         [_POINTS_LABELS])
    cells = [c for c in table.column(_POINTS_LABELS).to_pylist() if c]
    labels = [str(s) for s in cells[-1]] if cells else None
    if not labels:
        raise RecordingError(f"{str(path)!r} holds no labelled Points3D at {entity}")
    return labels


def read_chunk_counts(path: Path) -> dict[str, int]:
    """How many chunks the file's stores hold, from its footer (no chunk is loaded).

    Parameters
    ----------
    path : pathlib.Path
        The ``.rrd`` file; it must have its footer (a file its writer closed).

    Returns
    -------
    dict of str to int
        ``{"recording": n, "blueprint": m}``: the chunks of the recording store and of the
        blueprint store (0 when the file stores no blueprint), as ``rerun rrd stats``
        counts them (``num_chunks_indexed``).

    Raises
    ------
    RecordingNotFoundError
        If the file does not exist.
    RecordingError
        If the file cannot be read or has no footer.
    """
    reader = _open(path)
    try:
        recording = len(reader.store())
        blueprint = sum(len(reader.store(store=entry)) for entry in reader.blueprints())
    except Exception as err:
        raise RecordingError(f"cannot count the chunks of {str(path)!r}: {err}") from err
    return {"recording": recording, "blueprint": blueprint}
