"""The typed loggers of a Rerun recording: scalar series, text logs, state changes, PNG
images, a moving 3D box, static 3D boxes, paths and labels.

Each logger checks its input (entity path, integer ns times that continue the entity's
time axis, shapes, styling) and sends it to rerun in bulk as columns
(``send_columns``), one chunk per call; its static parts (series styling, the box) are
logged once, on the entity's first call. :class:`TypedLoggers` holds them as methods of
:class:`cosim.rerun_recorder.RerunRecorder`, which owns the recording stream, its sinks
and its lifecycle; the conventions they follow are in :mod:`cosim.rerun_conventions`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from cosim.rerun_conventions import (
    TEXT_LOG_LEVELS,
    Color,
    RecordingInputError,
    RecordingNotFoundError,
    _check_color,
    _check_entity,
    _check_times,
    _strict_rerun,
    _time_column,
)

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_QUATERNION_NORM_TOL = 1e-6


@dataclass
class _EntityState:
    """What the recorder remembers per entity to check appends against the first call."""

    kind: str
    last_t_ns: int
    width: int = 0
    style: tuple[Any, ...] = ()
    box: tuple[Any, ...] = field(default_factory=tuple)


class TypedLoggers:
    """The logging methods of a recording, one per kind of data.

    A base of :class:`cosim.rerun_recorder.RerunRecorder`, which provides the recording
    stream ``_rec``, the per-entity state ``_entities`` (what was logged first, and up to
    which time), the count of time-indexed chunks sent per entity ``_temporal_chunks`` and
    :meth:`_check_open`. An entity holds one kind of data: the first call decides which,
    and every later call must be of the same kind and continue its time axis.
    """

    _rec: rr.RecordingStream
    _entities: dict[str, _EntityState]
    _temporal_chunks: dict[str, int]

    def _check_open(self) -> None:
        """Raise :class:`~cosim.rerun_conventions.RecordingError` once the recording is
        closed (provided by the recorder)."""
        raise NotImplementedError

    def series(
        self,
        entity: str,
        t_ns: np.ndarray,
        values: np.ndarray,
        *,
        name: str | Sequence[str] | None = None,
        unit: str | None = None,
        color: Color | Sequence[Color] | None = None,
    ) -> None:
        """Append samples of a scalar time series (or of ``k`` series under one entity).

        The first call for an entity also logs its static ``rr.SeriesLines`` styling;
        later calls append further chunks and must continue the time axis.

        Parameters
        ----------
        entity : str
            Entity path, ``/{machine}/{axis}/{signal}``.
        t_ns : numpy.ndarray
            ``sim_time`` of each sample, integer ns, shape ``(n,)``, strictly increasing
            and after the last sample already logged for ``entity``.
        values : numpy.ndarray
            Samples, shape ``(n,)`` for one series or ``(n, k)`` for ``k`` series; stored
            as float64 (NaN and inf are kept as they are).
        name : str or sequence of str or None
            Legend name, or ``k`` names; default: the last part of ``entity`` (with
            ``[i]`` appended for ``k > 1``). Only the first call's styling is used; a later
            call that gives a different one raises.
        unit : str or None
            Unit appended to every name as ``"name [unit]"``.
        color : Color or sequence of Color or None
            One colour, or ``k`` colours; default: rerun's automatic colours.

        Raises
        ------
        RecordingInputError
            On a bad entity path, non-integer or non-increasing times, a shape mismatch,
            a change of ``k`` or of styling between calls, or non-numeric values.
        RecordingError
            If the recorder is closed or rerun refuses the data.
        """
        self._check_open()
        _check_entity(entity)
        t = _check_times(t_ns, f"series {entity}", strict=True)
        try:
            v = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise RecordingInputError(f"series {entity}: values are not numeric: {err}") from err
        if v.ndim not in (1, 2) or v.shape[0] != t.size:
            raise RecordingInputError(
                f"series {entity}: values shape {v.shape} must be ({t.size},) or ({t.size}, k) "
                f"to match t_ns"
            )
        width = 1 if v.ndim == 1 else v.shape[1]
        if width < 1:
            raise RecordingInputError(f"series {entity}: values shape {v.shape} has no series")
        state = self._state(entity, "series")
        styled = name is not None or unit is not None or color is not None
        # Styling is only built when it is logged or must be compared: an append per bus
        # cycle should not pay for it.
        style: tuple[Any, ...] = ()
        if styled or state is None:
            style = self._series_style(entity, width, name, unit, color)
        if state is not None:
            if state.width != width:
                raise RecordingInputError(
                    f"series {entity}: {width} series per sample, "
                    f"but earlier chunks had {state.width}"
                )
            if styled and style != state.style:
                raise RecordingInputError(
                    f"series {entity}: styling {style} differs from the first "
                    f"call's {state.style}"
                )
            if t.size and t[0] <= state.last_t_ns:
                raise RecordingInputError(
                    f"series {entity}: t_ns[0]={t[0]} does not follow the last logged "
                    f"sample at {state.last_t_ns} ns"
                )
        if t.size == 0:
            return
        with _strict_rerun(f"series {entity}"):
            if state is None:
                names, colors = style
                self._rec.log(
                    entity,
                    rr.SeriesLines(names=list(names), colors=colors),
                    static=True,
                )
            self._send_columns(
                entity, indexes=_time_column(t), columns=rr.Scalars.columns(scalars=v)
            )
        if state is None:
            self._entities[entity] = _EntityState("series", int(t[-1]), width=width, style=style)
        else:
            state.last_t_ns = int(t[-1])

    def text_log(
        self,
        entity: str,
        t_ns: np.ndarray,
        texts: Sequence[str],
        *,
        level: str | Sequence[str] = "INFO",
    ) -> None:
        """Append text messages in bulk: bus frames (``/bus/frames``) or ``/{machine}/events``.

        Several messages may share one time stamp (all frames of one bus cycle do).

        Parameters
        ----------
        entity : str
            Entity path.
        t_ns : numpy.ndarray
            ``sim_time`` of each message, integer ns, shape ``(n,)``, non-decreasing and
            not before the last message already logged for ``entity``.
        texts : sequence of str
            ``n`` messages.
        level : str or sequence of str
            One level for all, or ``n`` levels, from :data:`TEXT_LOG_LEVELS`.

        Raises
        ------
        RecordingInputError
            On a bad entity, time order, length mismatch or unknown level.
        RecordingError
            If the recorder is closed or rerun refuses the data.
        """
        self._check_open()
        _check_entity(entity)
        t = _check_times(t_ns, f"text_log {entity}", strict=False)
        text_list = [texts] if isinstance(texts, str) else list(texts)
        if len(text_list) != t.size:
            raise RecordingInputError(
                f"text_log {entity}: {len(text_list)} texts for {t.size} time stamps"
            )
        for i, s in enumerate(text_list):
            if not isinstance(s, (str, np.str_)):
                raise RecordingInputError(f"text_log {entity}: texts[{i}]={s!r} is not a str")
        levels = [level] * t.size if isinstance(level, str) else list(level)
        if len(levels) != t.size:
            raise RecordingInputError(
                f"text_log {entity}: {len(levels)} levels for {t.size} time stamps"
            )
        for lv in set(levels):
            if lv not in TEXT_LOG_LEVELS:
                raise RecordingInputError(
                    f"text_log {entity}: level {lv!r} is not one of {TEXT_LOG_LEVELS}"
                )
        state = self._state(entity, "text_log")
        if state is not None and t.size and t[0] < state.last_t_ns:
            raise RecordingInputError(
                f"text_log {entity}: t_ns[0]={t[0]} is before the last logged message "
                f"at {state.last_t_ns} ns"
            )
        if t.size == 0:
            return
        with _strict_rerun(f"text_log {entity}"):
            self._send_columns(
                entity,
                indexes=_time_column(t),
                columns=rr.TextLog.columns(text=[str(s) for s in text_list], level=levels),
            )
        if state is None:
            self._entities[entity] = _EntityState("text_log", int(t[-1]))
        else:
            state.last_t_ns = int(t[-1])

    def states(self, entity: str, t_ns: np.ndarray, states: Sequence[str]) -> None:
        """Append state changes (``rr.StateChange``), drawn as lanes in a state timeline view.

        Each entry starts a state at its time that lasts until the next one; an empty string
        ends the state (a gap, e.g. before the drive's first statusword).

        Parameters
        ----------
        entity : str
            Entity path, e.g. ``/{machine}/{axis}/cia402_state``.
        t_ns : numpy.ndarray
            ``sim_time`` of each change, integer ns, shape ``(n,)``, strictly increasing and
            after the last change already logged for ``entity``.
        states : sequence of str
            ``n`` state names.

        Raises
        ------
        RecordingInputError
            On a bad entity, time order, length mismatch or a state that is not a str.
        RecordingError
            If the recorder is closed or rerun refuses the data.
        """
        self._check_open()
        _check_entity(entity)
        t = _check_times(t_ns, f"states {entity}", strict=True)
        names = [states] if isinstance(states, str) else list(states)
        if len(names) != t.size:
            raise RecordingInputError(f"states {entity}: {len(names)} states for {t.size} "
                                      "time stamps")
        for i, s in enumerate(names):
            if not isinstance(s, (str, np.str_)):
                raise RecordingInputError(f"states {entity}: states[{i}]={s!r} is not a str")
        state = self._state(entity, "states")
        if state is not None and t.size and t[0] <= state.last_t_ns:
            raise RecordingInputError(
                f"states {entity}: t_ns[0]={t[0]} does not follow the last logged change "
                f"at {state.last_t_ns} ns"
            )
        if t.size == 0:
            return
        with _strict_rerun(f"states {entity}"):
            self._send_columns(
                entity, indexes=_time_column(t),
                columns=rr.StateChange.columns(state=[str(s) for s in names]),
            )
        if state is None:
            self._entities[entity] = _EntityState("states", int(t[-1]))
        else:
            state.last_t_ns = int(t[-1])

    def image(self, entity: str, png_path: Path, *, t_ns: int | None = None) -> None:
        """Log a PNG file (an FRF or Bode plot) as an ``rr.EncodedImage``.

        Parameters
        ----------
        entity : str
            Entity path, e.g. ``/{machine}/frf/velocity_loop``.
        png_path : pathlib.Path
            The PNG file; its bytes are stored unchanged.
        t_ns : int or None
            ``sim_time`` at which to log it; None logs it as static (valid at all times).

        Raises
        ------
        RecordingNotFoundError
            If ``png_path`` does not exist.
        RecordingInputError
            If the file is not a PNG, the entity is bad or ``t_ns`` is not an integer.
        RecordingError
            If the recorder is closed or rerun refuses the data.
        """
        self._check_open()
        _check_entity(entity)
        png_path = Path(png_path)
        if not png_path.is_file():
            raise RecordingNotFoundError(f"image {str(png_path)!r} for {entity} does not exist")
        data = png_path.read_bytes()
        if not data.startswith(_PNG_MAGIC):
            raise RecordingInputError(f"image {str(png_path)!r} for {entity} is not a PNG file")
        if t_ns is not None and not isinstance(t_ns, (int, np.integer)):
            raise RecordingInputError(f"image {entity}: t_ns={t_ns!r} must be integer ns")
        with _strict_rerun(f"image {entity}"):
            archetype = rr.EncodedImage(contents=data, media_type="image/png")
            if t_ns is None:
                self._rec.log(entity, archetype, static=True)
            else:
                t = np.array([int(t_ns)], dtype=np.int64)
                self._send_columns(
                    entity,
                    indexes=_time_column(t),
                    columns=rr.EncodedImage.columns(blob=[data], media_type=["image/png"]),
                )

    def ram_3d(
        self,
        entity: str,
        t_ns: np.ndarray,
        translation_m: np.ndarray,
        *,
        quaternion_xyzw: np.ndarray | None = None,
        half_size_m: Sequence[float] | None = None,
        center_m: Sequence[float] = (0.0, 0.0, 0.0),
        color: Color | None = None,
    ) -> None:
        """Log a rigid box (the press-brake ram) and its pose over ``sim_time``.

        The first call logs the static ``rr.Boxes3D``; every call appends poses with
        ``rr.Transform3D.columns(translation, quaternion)`` on the same entity, which moves
        the box. Rerun stores these as float32.

        Parameters
        ----------
        entity : str
            Entity path, e.g. ``/{machine}/ram``.
        t_ns : numpy.ndarray
            ``sim_time`` of each pose, integer ns, shape ``(n,)``, strictly increasing and
            after the last pose already logged.
        translation_m : numpy.ndarray
            Box origin, m, shape ``(n, 3)``.
        quaternion_xyzw : numpy.ndarray or None
            Orientation, shape ``(n, 4)``, scalar last, unit norm within 1e-6; None means
            no rotation.
        half_size_m : sequence of 3 float or None
            Half extent along x, y, z, m, all > 0. Required on the first call; later calls
            may omit it or must repeat the same value.
        center_m : sequence of 3 float
            Box centre in the entity frame, m (first call only).
        color : Color or None
            Box colour (first call only).

        Raises
        ------
        RecordingInputError
            On bad shapes, times, sizes or a non-unit quaternion.
        RecordingError
            If the recorder is closed or rerun refuses the data.
        """
        self._check_open()
        _check_entity(entity)
        t = _check_times(t_ns, f"ram_3d {entity}", strict=True)
        tr = np.asarray(translation_m, dtype=np.float64)
        if tr.shape != (t.size, 3) or not np.all(np.isfinite(tr)):
            raise RecordingInputError(
                f"ram_3d {entity}: translation_m shape {tr.shape} must be ({t.size}, 3), finite"
            )
        if quaternion_xyzw is None:
            q = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (t.size, 1))
        else:
            q = np.asarray(quaternion_xyzw, dtype=np.float64)
            if q.shape != (t.size, 4):
                raise RecordingInputError(
                    f"ram_3d {entity}: quaternion_xyzw shape {q.shape} must be ({t.size}, 4)"
                )
            norm_err = np.abs(np.linalg.norm(q, axis=1) - 1.0) if t.size else np.zeros(0)
            if t.size and not np.all(norm_err <= _QUATERNION_NORM_TOL):
                i = int(np.argmax(norm_err))
                raise RecordingInputError(
                    f"ram_3d {entity}: quaternion_xyzw[{i}]={q[i].tolist()} is not of unit norm"
                )
        state = self._state(entity, "ram_3d")
        box: tuple[Any, ...] = ()
        if half_size_m is not None:
            hs = tuple(float(x) for x in half_size_m)
            ct = tuple(float(x) for x in center_m)
            if len(hs) != 3 or not all(x > 0 and np.isfinite(x) for x in hs):
                raise RecordingInputError(
                    f"ram_3d {entity}: half_size_m={half_size_m!r} must be 3 positive numbers"
                )
            if len(ct) != 3 or not all(np.isfinite(x) for x in ct):
                raise RecordingInputError(
                    f"ram_3d {entity}: center_m={center_m!r} must be 3 numbers"
                )
            box = (hs, ct, None if color is None else tuple(_check_color(color, entity)))
        if state is None and not box:
            raise RecordingInputError(f"ram_3d {entity}: the first call needs half_size_m")
        if state is not None:
            if box and box != state.box:
                raise RecordingInputError(
                    f"ram_3d {entity}: box {box} differs from the first call's {state.box}"
                )
            if t.size and t[0] <= state.last_t_ns:
                raise RecordingInputError(
                    f"ram_3d {entity}: t_ns[0]={t[0]} does not follow the last logged pose "
                    f"at {state.last_t_ns} ns"
                )
        with _strict_rerun(f"ram_3d {entity}"):
            if state is None:
                hs, ct, col = box
                self._rec.log(
                    entity,
                    rr.Boxes3D(
                        half_sizes=[hs], centers=[ct], colors=None if col is None else [col]
                    ),
                    static=True,
                )
            if t.size:
                self._send_columns(
                    entity,
                    indexes=_time_column(t),
                    columns=rr.Transform3D.columns(translation=tr, quaternion=q),
                )
        last = int(t[-1]) if t.size else (state.last_t_ns if state else np.iinfo(np.int64).min)
        if state is None:
            self._entities[entity] = _EntityState("ram_3d", last, box=box)
        else:
            state.last_t_ns = last

    def path_3d(
        self,
        entity: str,
        points_m: np.ndarray,
        *,
        colors: np.ndarray | None = None,
        strip: bool = True,
        radius_m: float = 2e-4,
    ) -> None:
        """Log a path in space, static: ``rr.LineStrips3D`` through the points (``strip``)
        or ``rr.Points3D`` with one colour per point (a measured path coloured by its
        error).

        Parameters
        ----------
        entity : str
            Entity path, e.g. ``/{machine}/ballbar/ccw/path``.
        points_m : numpy.ndarray
            Positions, m, shape ``(n, 3)``, finite.
        colors : numpy.ndarray or None
            RGB(A) per point, ``uint8``, shape ``(n, 3)`` or ``(n, 4)``.
        strip : bool
            One line strip through the points; False logs the points themselves.
        radius_m : float
            Line or point radius, m.

        Raises
        ------
        RecordingInputError
            On bad shapes, non-finite points or colours of the wrong shape.
        RecordingError
            If the recorder is closed or rerun refuses the data.
        """
        self._check_open()
        _check_entity(entity)
        pts = np.asarray(points_m, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
            raise RecordingInputError(
                f"path_3d {entity}: points_m shape {pts.shape} must be (n, 3), finite")
        if colors is not None:
            colors = np.asarray(colors)
            if colors.dtype != np.uint8 or colors.shape not in ((pts.shape[0], 3),
                                                                (pts.shape[0], 4)):
                raise RecordingInputError(
                    f"path_3d {entity}: colors {colors.dtype} {colors.shape} must be uint8 "
                    f"({pts.shape[0]}, 3 or 4)")
        with _strict_rerun(f"path_3d {entity}"):
            if strip:
                archetype: Any = rr.LineStrips3D([pts], radii=[radius_m],
                                                 colors=None if colors is None else
                                                 [colors[0]])
            else:
                archetype = rr.Points3D(pts, radii=radius_m, colors=colors)
            self._rec.log(entity, archetype, static=True)

    def boxes_3d(
        self,
        entity: str,
        half_sizes_m: np.ndarray,
        centers_m: np.ndarray,
        *,
        color: Color | None = None,
        solid: bool = True,
    ) -> None:
        """Log static boxes, valid at all times: a machine's fixed parts (bed, screw, motor)
        as ``rr.Boxes3D``.

        Parameters
        ----------
        entity : str
            Entity path, e.g. ``/{machine}/scene/bed``.
        half_sizes_m : numpy.ndarray
            Half extent of each box along x, y, z, m, shape ``(n, 3)``, all > 0.
        centers_m : numpy.ndarray
            Centre of each box in the entity frame, m, shape ``(n, 3)``, finite.
        color : Color or None
            Colour of every box; None: rerun's automatic colour.
        solid : bool
            Filled boxes; False draws their edges only (as :meth:`ram_3d` does).

        Raises
        ------
        RecordingInputError
            On bad shapes, sizes or colour.
        RecordingError
            If the recorder is closed or rerun refuses the data.
        """
        self._check_open()
        _check_entity(entity)
        hs = np.asarray(half_sizes_m, dtype=np.float64)
        ct = np.asarray(centers_m, dtype=np.float64)
        if (hs.ndim != 2 or hs.shape[1] != 3 or hs.shape[0] < 1
                or not np.all(np.isfinite(hs)) or not np.all(hs > 0)):
            raise RecordingInputError(
                f"boxes_3d {entity}: half_sizes_m shape {hs.shape} must be (n, 3), all > 0")
        if ct.shape != hs.shape or not np.all(np.isfinite(ct)):
            raise RecordingInputError(
                f"boxes_3d {entity}: centers_m shape {ct.shape} must be {hs.shape}, finite")
        colors = None if color is None else [_check_color(color, entity)] * hs.shape[0]
        with _strict_rerun(f"boxes_3d {entity}"):
            self._rec.log(
                entity,
                rr.Boxes3D(half_sizes=hs, centers=ct, colors=colors,
                           fill_mode="solid" if solid else None),
                static=True,
            )

    def label_3d(
        self,
        entity: str,
        position_m: Sequence[float],
        text: str,
        *,
        color: Color | None = None,
    ) -> None:
        """Log a text label at a point in space, static: an ``rr.Points3D`` of one small
        point with its label shown (e.g. the magnification of a drawn deflection). A later
        call for the same entity replaces the label.

        Parameters
        ----------
        entity : str
            Entity path, e.g. ``/{machine}/scene/label``.
        position_m : sequence of 3 float
            Where the label sits, m, in the entity frame.
        text : str
            The label.
        color : Color or None
            Colour of the point and its label.

        Raises
        ------
        RecordingInputError
            On a bad position, text or colour.
        RecordingError
            If the recorder is closed or rerun refuses the data.
        """
        self._check_open()
        _check_entity(entity)
        pos = np.asarray(position_m, dtype=np.float64)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise RecordingInputError(
                f"label_3d {entity}: position_m={position_m!r} must be 3 finite numbers")
        if not isinstance(text, str) or not text:
            raise RecordingInputError(f"label_3d {entity}: text={text!r} must be a non-empty str")
        colors = None if color is None else [_check_color(color, entity)]
        with _strict_rerun(f"label_3d {entity}"):
            self._rec.log(
                entity,
                rr.Points3D([pos], radii=[0.005], colors=colors, labels=[text],
                            show_labels=True),
                static=True,
            )

    def _send_columns(self, entity: str, *, indexes: Any, columns: Any) -> None:
        """``send_columns``, one chunk of time-indexed data, counted per entity."""
        self._rec.send_columns(entity, indexes=indexes, columns=columns)
        self._temporal_chunks[entity] = self._temporal_chunks.get(entity, 0) + 1

    def _state(self, entity: str, kind: str) -> _EntityState | None:
        """The entity's state, checking it was logged by the same method before."""
        state = self._entities.get(entity)
        if state is not None and state.kind != kind:
            raise RecordingInputError(
                f"{kind} {entity}: the entity already holds {state.kind} data"
            )
        return state

    @staticmethod
    def _series_style(
        entity: str,
        width: int,
        name: str | Sequence[str] | None,
        unit: str | None,
        color: Color | Sequence[Color] | None,
    ) -> tuple[Any, ...]:
        """Legend names (unit included) and colours of a series, checked against ``k``."""
        base = entity.rsplit("/", 1)[-1]
        if name is None:
            names = [base] if width == 1 else [f"{base}[{i}]" for i in range(width)]
        elif isinstance(name, str):
            names = [name] if width == 1 else [f"{name}[{i}]" for i in range(width)]
        else:
            names = [str(n) for n in name]
            if len(names) != width:
                raise RecordingInputError(
                    f"series {entity}: {len(names)} names for {width} series"
                )
        if unit:
            names = [f"{n} [{unit}]" for n in names]
        colors: list[list[int]] | None
        if color is None:
            colors = None
        elif len(color) in (3, 4) and all(isinstance(c, (int, np.integer)) for c in color):
            colors = [_check_color(color, f"series {entity}")] * width
        else:
            colors = [
                _check_color(c, f"series {entity}") for c in color  # type: ignore[union-attr]
            ]
            if len(colors) != width:
                raise RecordingInputError(
                    f"series {entity}: {len(colors)} colours for {width} series"
                )
        return (tuple(names), None if colors is None else [list(c) for c in colors])

