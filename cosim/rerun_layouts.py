"""The recording layout of each machine type: its blueprint, display series and limit lines.

A machine type declares its layout with the machine (``MachineType.layout``,
:mod:`cosim.machines.registry`); :func:`recording_layout` picks it, or the generic one for a
type that declares none. A layout is a :class:`RecordingLayout`:

* the **blueprint** stored in the recording: an overview tab (setpoint against actual per
  axis, the following error in µm against its window, the CiA 402 states), one tab per axis
  (position, velocity, torque or force, each in its own view and unit; the drive's 8 kHz
  trace split by unit), the machine's own tabs, the report images and the bus log. Side
  panels and the time panel start collapsed, the time panel paused on ``sim_time``; the time
  axes of all plots are linked;
* the **display series**: recorded SI signals logged again in the unit engineers read
  (``following_error_um``, see :data:`~cosim.rerun_conventions.DISPLAY_UNITS`); the SI
  series stay beside them, as do ``summary.json`` and the signals file;
* the **limit lines**: constant series (the following-error window 0x6065, the torque
  limit, depth targets, tolerances) drawn in the views they belong to;
* the **unit corrections** of recorded signals whose generic unit does not fit the machine
  (a hydraulic drive's "torque" is its cylinder force, N);
* the **state entities**: each axis's ``statusword`` decoded to its CiA 402 state name
  (``cia402_state``, a state timeline);
* the **3D scene** of a machine whose geometry is known (:class:`Scene3D`: the ballscrew,
  the rack and pinion): fixed parts, moving boxes and a fixed camera; its job logs the
  geometry before the run and the poses, from the recorded signals, after it;
* the **move tabs** (:class:`MoveTab`): the segment of the run worth looking at first (the
  point-to-point move of each servo axis, the press brake's bending cycle, the rack and
  pinion's shaker test), each on a tab of its own whose plots show only its time span
  (setpoint and actual, the following error in µm against its window, velocity, torque or
  force). The span is known once the segment has run, so these tabs are in the **final
  blueprint** (:func:`final_blueprint`) that replaces the stored one when the run completes
  (:meth:`cosim.rerun_recorder.RerunRecorder.set_final_blueprint`): the first move tab
  active, the time panel paused with the moves selected (its loop selection), the limit
  lines drawn across each move. An interrupted run keeps the blueprint it started with.
"""

from __future__ import annotations

import copy
import dataclasses
import uuid
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
import rerun.blueprint as rrb
from rerun.blueprint.components import AbsoluteTimeRange
from rerun.encodings import TimeInt

from cosim.rerun_blueprint import default_blueprint
from cosim.rerun_conventions import (
    BUS_FRAMES_ENTITY,
    DISPLAY_UNITS,
    EMCY_ENTITY,
    STATE_SIGNAL,
    TIMELINE,
    Color,
    RecordingInputError,
    _check_entity,
    display_entity,
)
from cosim.scenario import Scenario

if TYPE_CHECKING:
    from cosim.rerun_loggers import TypedLoggers

#: Where a plot's legend sits.
Corner = Literal["LeftTop", "RightTop", "LeftBottom", "RightBottom"]

_LIMIT_COLOR: Color = (220, 60, 60)
_TARGET_COLOR: Color = (150, 150, 150)


@dataclass(frozen=True)
class DisplaySeries:
    """A recorded SI signal, logged again in a display unit.

    Attributes
    ----------
    source : str
        Entity of the recorded SI signal, e.g. ``/ballscrew/x/following_error`` (m).
    suffix : str
        Key of :data:`~cosim.rerun_conventions.DISPLAY_UNITS`, e.g. ``"um"``.
    name : str or None
        Legend name (the unit is appended); default: the entity's last part.
    """

    source: str
    suffix: str
    name: str | None = None

    @property
    def entity(self) -> str:
        """The display entity, ``{source}_{suffix}``."""
        return display_entity(self.source, self.suffix)

    @property
    def unit(self) -> str:
        """The display unit, e.g. ``"µm"``."""
        return DISPLAY_UNITS[self.suffix][0]

    @property
    def factor(self) -> float:
        """Display value per SI value, e.g. 1e6 for µm."""
        return DISPLAY_UNITS[self.suffix][1]


@dataclass(frozen=True)
class LimitLine:
    """Constant lines (a window, a limit, a target) logged over the run's time span.

    Attributes
    ----------
    entity : str
        Entity of the lines, e.g. ``/ballscrew/limits/following_error_window_um``.
    values : tuple of float
        One value per line, in ``unit``.
    names : tuple of str
        One legend name per line.
    unit : str
        Unit of ``values`` (matching the entity's display suffix, if it has one).
    color : Color or None
        Colour of every line; None: rerun's automatic colours.
    """

    entity: str
    values: tuple[float, ...]
    names: tuple[str, ...]
    unit: str
    color: Color | None = _LIMIT_COLOR

    def __post_init__(self) -> None:
        _check_entity(self.entity)
        if not self.values or len(self.values) != len(self.names):
            raise RecordingInputError(f"limit {self.entity}: {len(self.values)} values for "
                                      f"{len(self.names)} names")


@dataclass(frozen=True)
class MovePlot:
    """One plot of a move tab: a time series of the entities named.

    Attributes
    ----------
    name : str
        The view's name, unique in the blueprint, ending in the unit of every series in it
        (``"move: X following error [µm]"``).
    entities : tuple of str
        The entities drawn (absolute paths).
    corner : Corner
        Where the legend sits.
    """

    name: str
    entities: tuple[str, ...]
    corner: Corner = "LeftTop"

    def __post_init__(self) -> None:
        for e in self.entities:
            _check_entity(e)


@dataclass(frozen=True)
class MoveTab:
    """A segment of the run on a tab of its own, its plots limited to its time span.

    Attributes
    ----------
    step : str
        The step of the run that is the segment, as the commissioning session names it
        (:meth:`cosim.commissioning.session.CommissioningSession.step_done`, e.g.
        ``"move x"``); its span on ``sim_time`` runs from the first event noted in the step
        (the session's "move ..." or "bending cycle started") to the step's end.
    name : str
        The tab's name.
    plots : tuple of MovePlot
        Its plots, on a grid of two columns.
    """

    step: str
    name: str
    plots: tuple[MovePlot, ...]


@dataclass(frozen=True)
class RecordingLayout:
    """What a machine type's recording shows and how (module docstring).

    Attributes
    ----------
    blueprint : rerun.blueprint.Blueprint
        The blueprint stored in the recording.
    display : tuple of DisplaySeries
        Recorded signals logged again in display units, block by block with them.
    limits : tuple of LimitLine
        Constant lines logged when the run stops.
    states : mapping of str to str
        ``statusword`` entity -> entity of its decoded CiA 402 state.
    units : mapping of str to str
        Corrected units of recorded signals (entity -> unit).
    tabs : tuple
        The blueprint's tabs (empty where the blueprint is not a row of tabs), for
        :func:`with_tabs`.
    moves : tuple of MoveTab
        The segments shown on tabs of their own in the final blueprint
        (:func:`final_blueprint`), in the order of their tabs.
    """

    blueprint: rrb.Blueprint
    display: tuple[DisplaySeries, ...] = ()
    limits: tuple[LimitLine, ...] = ()
    states: Mapping[str, str] = field(default_factory=dict)
    units: Mapping[str, str] = field(default_factory=dict)
    tabs: tuple[rrb.Container | rrb.View, ...] = ()
    moves: tuple[MoveTab, ...] = ()


def with_tabs(layout: RecordingLayout,
              extra: Sequence[rrb.Container | rrb.View]) -> RecordingLayout:
    """``layout`` with ``extra`` tabs after its own (a job that logs more than the machine
    type's run, e.g. the circular test's 3D path); a layout that is no row of tabs
    (:func:`generic_layout`) is returned unchanged.

    Parameters
    ----------
    layout : RecordingLayout
        The machine type's layout.
    extra : sequence of rerun.blueprint views or containers
        The tabs to add.

    Returns
    -------
    RecordingLayout
    """
    if not extra or not layout.tabs:
        return layout
    tabs = (*layout.tabs, *extra)
    return dataclasses.replace(layout, blueprint=_blueprint(tabs), tabs=tabs)


def recorded_views(layout: RecordingLayout, entities: Collection[str],
                   companions: Collection[str] = ()) -> RecordingLayout:
    """``layout`` with only what a job that records ``entities`` can show: each view keeps
    its rules that take in one of them (an entity it names, a ``/**`` or ``$origin`` rule
    that matches one), and those of ``companions`` if it shows one of ``entities``; a view
    left without any is dropped, and so is a container left empty (a tab of views the job
    does not fill, a 3D scene it does not log).

    For a job that records fewer entities than the machine type's run, e.g. ``cosim cnc``
    (no plant signals, no acquisitions, no 3D scene). The plots of its move tabs are pruned
    alike (a move tab left without plots is dropped). A layout that is no row of tabs
    (:func:`generic_layout`) is returned unchanged.

    Parameters
    ----------
    layout : RecordingLayout
        The machine type's layout.
    entities : collection of str
        The entities the job records (signals, display series, decoded states, events).
    companions : collection of str
        Entities it records that are of no use in a view on their own (limit lines).

    Returns
    -------
    RecordingLayout
    """
    from cosim.rerun_read import BlueprintView  # the rule matching of the reader

    data, recorded = set(entities), {*entities, *companions}

    def rules_kept(view: rrb.View) -> list[str] | None:
        contents = view.contents if view.contents is not None else "$origin/**"
        rules = [contents] if isinstance(contents, str) else contents
        if not isinstance(rules, (list, tuple)) or not all(isinstance(r, str) for r in rules):
            return None  # a ViewContents object: kept as it is
        origin = str(view.origin) if view.origin is not None else "/"
        kept = []
        for rule in rules:
            probe = BlueprintView("", origin, None, (rule.lstrip("+").strip(),))
            if rule.strip().startswith("-") or any(probe.shows(e) for e in recorded):
                kept.append(rule)
        shows = BlueprintView("", origin, None, tuple(kept))
        return kept if any(shows.shows(e) for e in data) else []

    def prune(node: rrb.Container | rrb.View) -> rrb.Container | rrb.View | None:
        if isinstance(node, rrb.View):
            kept = rules_kept(node)
            if kept is None:
                return node
            if not kept:
                return None
            view = copy.copy(node)
            view.contents = kept
            view.id = uuid.uuid4()
            return view
        children = [c for c in (prune(c) for c in node.contents) if c is not None]
        if not children:
            return None
        box = copy.copy(node)
        box.contents = children
        box.id = uuid.uuid4()
        if len(children) != len(list(node.contents)):
            box.column_shares = box.row_shares = None  # one share per child
            if isinstance(box.active_tab, int) and box.active_tab >= len(children):
                box.active_tab = 0
        return box

    def prune_move(move: MoveTab) -> MoveTab | None:
        plots = []
        for plot in move.plots:
            kept = tuple(e for e in plot.entities if e in recorded)
            if any(e in data for e in kept):
                plots.append(dataclasses.replace(plot, entities=kept))
        return dataclasses.replace(move, plots=tuple(plots)) if plots else None

    if not layout.tabs:
        return layout
    tabs = tuple(t for t in (prune(t) for t in layout.tabs) if t is not None)
    moves = tuple(m for m in (prune_move(m) for m in layout.moves) if m is not None)
    return dataclasses.replace(layout, blueprint=_blueprint(tabs), tabs=tabs, moves=moves)


def move_spans(layout: RecordingLayout, steps: Mapping[str, tuple[int, int]]
               ) -> list[tuple[MoveTab, int, int]]:
    """The move tabs of ``layout`` whose step ran, with its span, in the layout's order.

    Parameters
    ----------
    layout : RecordingLayout
        The machine type's layout.
    steps : mapping of str to (int, int)
        The span ``(start_ns, end_ns)`` on ``sim_time`` of each step of the run
        (:attr:`cosim.rerun_recorder.RerunRecorder.steps`).

    Returns
    -------
    list of (MoveTab, int, int)
        Each move tab with the start and end of its step, ns; a step of no length is left
        out.
    """
    out = []
    for move in layout.moves:
        span = steps.get(move.step)
        if span is not None and span[1] > span[0]:
            out.append((move, int(span[0]), int(span[1])))
    return out


def final_blueprint(layout: RecordingLayout, steps: Mapping[str, tuple[int, int]]
                    ) -> rrb.Blueprint | None:
    """The blueprint of a complete run: ``layout``'s tabs with its move tabs, now that
    their spans are known.

    Each move tab whose step ran (:func:`move_spans`) comes after the layout's first tab
    (the overview), in the layout's order; its plots show only the step's span
    (``VisibleTimeRanges`` with absolute boundaries on ``sim_time``), their time axes linked
    to every other plot. The first move tab is the active one; the time panel is collapsed
    and paused on ``sim_time`` as in the start blueprint, with the span from the first
    move's start to the last move's end selected (``time_selection``) and the playback
    looping on that selection (``loop_mode``). Rerun 0.41's time panel blueprint has no
    time cursor: where the cursor stands when the file is opened is the viewer's choice.

    Parameters
    ----------
    layout : RecordingLayout
        The layout the recording was opened with.
    steps : mapping of str to (int, int)
        The span ``(start_ns, end_ns)`` of each step of the run.

    Returns
    -------
    rerun.blueprint.Blueprint or None
        None when no move tab's step ran, or the layout is no row of tabs
        (:func:`generic_layout`): the start blueprint stays.
    """
    spans = move_spans(layout, steps)
    if not spans or not layout.tabs:
        return None
    move_tabs = [
        rrb.Grid(contents=[_plot(p.name, p.entities, p.corner, (start, end))
                           for p in move.plots],
                 grid_columns=2, name=move.name)
        for move, start, end in spans
    ]
    tabs = [layout.tabs[0], *move_tabs, *layout.tabs[1:]]
    selection = (min(s for _, s, _ in spans), max(e for _, _, e in spans))
    return _blueprint(tabs, active_tab=1, selection=selection)


# ------------------------------------------------------------------------------ choosing


def recording_layout(
    scenario: Scenario, axes: Sequence[str], images: Sequence[str]
) -> RecordingLayout:
    """The layout of ``scenario``'s machine type (``MachineType.layout``), or
    :func:`generic_layout` when the type declares none.

    Parameters
    ----------
    scenario : Scenario
        The machine file as the session runs it.
    axes : sequence of str
        Entity of each recorded axis, ``/{machine}/{axis}``.
    images : sequence of str
        Entities of the report images that will be logged.

    Returns
    -------
    RecordingLayout
    """
    from cosim.machines.registry import machine_type  # the types registered, not imported

    hook = machine_type(scenario.machine.type).layout
    return (hook or generic_layout)(scenario, list(axes), list(images))


# ------------------------------------------------------------------------------ pieces


def _machine(axes: Sequence[str]) -> str:
    if not axes:
        raise RecordingInputError("a recording layout needs at least one axis")
    return "/" + axes[0].strip("/").split("/")[0]


def _label(axis: str) -> str:
    return axis.rsplit("/", 1)[-1].upper()


def _plot(name: str, entities: Sequence[str], corner: Corner = "LeftTop",
          span_ns: tuple[int, int] | None = None) -> rrb.TimeSeriesView:
    """A time series view of ``entities`` (absolute paths), its time axis linked to every
    other plot, its legend in ``corner``; with ``span_ns`` (start, end, ns) it shows only
    the data of that span of ``sim_time``."""
    for e in entities:
        _check_entity(e)
    ranges = None
    if span_ns is not None:
        ranges = [rrb.VisibleTimeRange(
            TIMELINE, start=rrb.TimeRangeBoundary.absolute(nanos=int(span_ns[0])),
            end=rrb.TimeRangeBoundary.absolute(nanos=int(span_ns[1])))]
    return rrb.TimeSeriesView(
        origin="/",
        contents=list(entities),
        name=name,
        axis_x=rrb.TimeAxis(link="LinkToGlobal"),
        plot_legend=rrb.PlotLegend(corner=corner, visible=True),
        time_ranges=ranges,
    )


def _states_share(axes: Sequence[str]) -> float:
    """The row share of the drive-state timeline beside plots of share 3: room for one
    lane (its label and bar) per drive."""
    return max(1.0, 0.8 * len(axes))


def _states_view(axes: Sequence[str]) -> rrb.StateTimelineView:
    return rrb.StateTimelineView(
        origin="/",
        contents=[f"{a}/{STATE_SIGNAL}" for a in axes],
        name="drive states (CiA 402)",
        time_view=rrb.TimeAxis(link="LinkToGlobal"),
    )


def _report_tab(images: Sequence[str]) -> rrb.Tabs | None:
    if not images:
        return None
    views = []
    for img in images:
        _check_entity(img)
        views.append(rrb.Spatial2DView(origin=img, name=img.rsplit("/", 1)[-1]))
    return rrb.Tabs(contents=views, name="report")


def _bus_tab(machine: str) -> rrb.Horizontal:
    return rrb.Horizontal(
        rrb.TextLogView(origin=BUS_FRAMES_ENTITY, name="bus frames"),
        rrb.TextLogView(origin="/", contents=[f"{machine}/events", EMCY_ENTITY],
                        name="events and EMCY"),
        column_shares=[1, 1],
        name="bus",
    )


def _blueprint(tabs: Sequence[rrb.Container | rrb.View | None], *, active_tab: int = 0,
               selection: tuple[int, int] | None = None) -> rrb.Blueprint:
    """Tabs at the root (tab ``active_tab`` of those given active), side panels collapsed,
    the time panel collapsed and paused on ``sim_time``; with ``selection`` (start, end,
    ns) that span selected on the time panel and the playback looping on it."""
    kept = [t for t in tabs if t is not None]
    panel = rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state="paused")
    if selection is not None:
        panel = rrb.TimePanel(
            state="collapsed", timeline=TIMELINE, play_state="paused", loop_mode="selection",
            time_selection=AbsoluteTimeRange(TimeInt(nanos=int(selection[0])),
                                             TimeInt(nanos=int(selection[1]))))
    return rrb.Blueprint(
        rrb.Tabs(contents=kept, active_tab=min(active_tab, max(len(kept) - 1, 0))),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        panel,
    )


def _states(axes: Sequence[str]) -> dict[str, str]:
    return {f"{a}/statusword": f"{a}/{STATE_SIGNAL}" for a in axes}


def _symmetric(entity: str, value: float, what: str, unit: str) -> LimitLine:
    return LimitLine(entity, (value, -value), (f"+{what}", f"−{what}"), unit)


def _window_um(machine: str, scenario: Scenario) -> LimitLine:
    return _symmetric(f"{machine}/limits/following_error_window_um",
                      scenario.drive.following_error_window_m * 1e6,
                      "following error window 0x6065", "µm")


def _um(entity: str) -> str:
    return display_entity(entity, "um")


def _mm(entity: str) -> str:
    return display_entity(entity, "mm")


# ------------------------------------------------------------------------------ servo axes


def _servo_display(axes: Sequence[str], position: str = "mm") -> list[DisplaySeries]:
    out: list[DisplaySeries] = []
    for a in axes:
        n = _label(a)
        out += [
            DisplaySeries(f"{a}/position_demand", position, f"{n} position demand"),
            DisplaySeries(f"{a}/position", position, f"{n} position (scale)"),
            DisplaySeries(f"{a}/position_motor", position, f"{n} position (motor)"),
            DisplaySeries(f"{a}/plant/table_position", position, f"{n} load (plant)"),
            DisplaySeries(f"{a}/following_error", "um", f"{n} following error"),
        ]
    return out


def _servo_overview(machine: str, axes: Sequence[str], position: str = "mm"
                    ) -> rrb.Vertical:
    unit = DISPLAY_UNITS[position][0]
    rows: list[rrb.Container | rrb.View] = []
    for a in axes:
        rows.append(rrb.Horizontal(
            _plot(f"{_label(a)} setpoint and actual [{unit}]",
                  [display_entity(f"{a}/position_demand", position),
                   display_entity(f"{a}/position", position)]),
            _plot(f"{_label(a)} following error [µm]",
                  [_um(f"{a}/following_error"),
                   f"{machine}/limits/following_error_window_um"], "RightTop"),
        ))
    rows.append(_states_view(axes))
    return rrb.Vertical(contents=rows, row_shares=[3] * len(axes) + [_states_share(axes)],
                        name="overview")


def _servo_axis_tab(machine: str, a: str, position: str = "mm") -> rrb.Grid:
    unit = DISPLAY_UNITS[position][0]
    n = _label(a)
    # the following error on its own scale here (the overview draws it against its window)
    return rrb.Grid(
        _plot(f"{n} position [{unit}]",
              [display_entity(f"{a}/{s}", position)
               for s in ("position_demand", "position", "position_motor",
                         "plant/table_position")]),
        _plot(f"{n} following error, own scale [µm]", [_um(f"{a}/following_error")],
              "RightTop"),
        _plot(f"{n} velocity [m/s]",
              [f"{a}/velocity_command", f"{a}/velocity", f"{a}/plant/table_velocity"]),
        _plot(f"{n} motor speed [rad/s]", [f"{a}/plant/motor_velocity"]),
        _plot(f"{n} torque [N m]", [f"{a}/torque", f"{machine}/limits/torque_limit"],
              "RightTop"),
        grid_columns=2,
        name=n,
    )


def _trace_tab(machine: str, a: str) -> rrb.Grid:
    n = _label(a)
    return rrb.Grid(
        _plot(f"{n} trace: torque [N m]", [f"{a}/trace/torque"]),
        _plot(f"{n} trace: motor speed [rad/s]", [f"{a}/trace/motor_velocity"]),
        _plot(f"{n} trace: load velocity [m/s]", [f"{a}/trace/table_velocity"]),
        _plot(f"{n} trace: excitation (N m or m/s, by point)", [f"{a}/trace/excitation"]),
        grid_columns=2,
        name=f"{n} trace 8 kHz",
    )


def _servo_move_plots(machine: str, a: str, tab: str, position: str = "mm"
                      ) -> list[MovePlot]:
    """The plots of axis ``a`` on a move tab named ``tab``: setpoint and actual, following
    error against its window, velocity, torque against its limit."""
    unit = DISPLAY_UNITS[position][0]
    n = _label(a)
    return [
        MovePlot(f"{tab}: {n} setpoint and actual [{unit}]",
                 (display_entity(f"{a}/position_demand", position),
                  display_entity(f"{a}/position", position))),
        MovePlot(f"{tab}: {n} following error [µm]",
                 (_um(f"{a}/following_error"), f"{machine}/limits/following_error_window_um"),
                 "RightTop"),
        MovePlot(f"{tab}: {n} velocity [m/s]",
                 (f"{a}/velocity_command", f"{a}/velocity", f"{a}/plant/table_velocity")),
        MovePlot(f"{tab}: {n} torque [N m]",
                 (f"{a}/torque", f"{machine}/limits/torque_limit"), "RightTop"),
    ]


def _servo_moves(machine: str, axes: Sequence[str]) -> tuple[MoveTab, ...]:
    """A move tab per axis, for the step ``move {axis}`` of the torque-axes commissioning
    (:mod:`cosim.commissioning.torque_axes`): ``move`` on a machine of one axis, ``move X``,
    ``move Y``... on one of several."""
    out = []
    for a in axes:
        tab = "move" if len(axes) == 1 else f"move {_label(a)}"
        out.append(MoveTab(f"move {a.rsplit('/', 1)[-1]}", tab,
                           tuple(_servo_move_plots(machine, a, tab))))
    return tuple(out)


def _servo_limits(machine: str, scenario: Scenario) -> list[LimitLine]:
    return [
        _window_um(machine, scenario),
        _symmetric(f"{machine}/limits/torque_limit", scenario.drive.gains.torque_limit_Nm,
                   "torque limit", "N m"),
    ]


def servo_axes_layout(
    scenario: Scenario, axes: Sequence[str], images: Sequence[str]
) -> RecordingLayout:
    """The layout of torque-in servo axes (``ballscrew``, ``torque_axes``).

    Tabs: overview (setpoint and actual in mm, following error in µm against ±0x6065, the
    drive states), for the ``ballscrew`` machine type the ballscrew in 3D
    (:func:`ballscrew_scene`; a machine of another type has no 3D view), per axis (position
    in mm, velocity in m/s, torque in N m against the torque limit, motor speed in rad/s,
    the following error on its own scale), per axis the 8 kHz drive trace (torque, motor
    speed, load velocity, excitation: one view each), the report images, the bus. In the
    final blueprint, after the overview: a move tab per axis (``move``, or ``move X``...
    on a machine of several), its plots limited to the axis's point-to-point move.

    Parameters
    ----------
    scenario : Scenario
        The machine file as the session runs it.
    axes : sequence of str
        Entity of each recorded axis, ``/{machine}/{axis}``.
    images : sequence of str
        Entities of the report images.

    Returns
    -------
    RecordingLayout
    """
    machine = _machine(axes)
    tabs: list[rrb.Container | rrb.View | None] = [_servo_overview(machine, axes)]
    scene = ballscrew_scene(scenario, axes)
    if scene is not None:  # only the ballscrew's job logs its geometry
        tabs.append(scene.view())
    for a in axes:
        tabs += [_servo_axis_tab(machine, a), _trace_tab(machine, a)]
    tabs += [_report_tab(images), _bus_tab(machine)]
    return RecordingLayout(
        tabs=tuple(t for t in tabs if t is not None),
        blueprint=_blueprint(tabs),
        display=tuple(_servo_display(axes)),
        limits=tuple(_servo_limits(machine, scenario)),
        states=_states(axes),
        moves=_servo_moves(machine, axes),
    )


def generic_layout(
    scenario: Scenario, axes: Sequence[str], images: Sequence[str]
) -> RecordingLayout:
    """The layout of a machine type that declares none: :func:`default_blueprint`'s axis
    tabs (the following error in µm), the bus and event logs, the images; the drive states
    are logged (``cia402_state``) but not shown.

    Parameters
    ----------
    scenario : Scenario
        The machine file as the session runs it.
    axes : sequence of str
        Entity of each recorded axis, ``/{machine}/{axis}``.
    images : sequence of str
        Entities of the report images.

    Returns
    -------
    RecordingLayout
    """
    machine = _machine(axes)
    bp = default_blueprint(
        machine.strip("/"),
        [a.rsplit("/", 1)[-1] for a in axes],
        {
            "position": ["position_demand", "position", "position_motor"],
            "following error [µm]": ["following_error_um"],
            "velocity": ["velocity_command", "velocity"],
            "torque": ["torque"],
        },
        images=list(images),
        has_bus=True,
    )
    return RecordingLayout(
        blueprint=bp,
        display=tuple(DisplaySeries(f"{a}/following_error", "um") for a in axes),
        limits=(_window_um(machine, scenario),),
        states=_states(axes),
    )


# ------------------------------------------------------------------------------ rack and pinion


def rackpinion_layout(
    scenario: Scenario, axes: Sequence[str], images: Sequence[str]
) -> RecordingLayout:
    """The layout of the master–slave rack-and-pinion axis.

    Tabs: overview (hold position and scale in µm, following error in µm against ±0x6065,
    the drive states), preload (both motor torques against ±M_T; the torque limit is in the
    axis tab), the shaker at the tool tip at 8 kHz (tool-tip acceleration, shaker force,
    scale and tool-tip position in µm, motor angles), the axis in 3D with the ram's
    deflection magnified (:func:`rackpinion_scene`), the axis (as a servo axis, positions
    in µm), the report images, the bus. In the final blueprint, after the overview: the
    ``shaker test`` tab, its plots limited to the shaker's acquisition (hold position and
    scale, following error, velocity, both motor torques, the shaker force).

    Parameters
    ----------
    scenario : Scenario
        The machine file as the session runs it (the drives' gains and rated torque).
    axes : sequence of str
        Entity of the recorded axis (the master), ``/rackpinion/x``.
    images : sequence of str
        Entities of the report images.

    Returns
    -------
    RecordingLayout
    """
    machine = _machine(axes)
    a = axes[0]
    n = _label(a)
    m_t = scenario.rackpinion.preload_percent / 100.0 * scenario.drive.rated_torque_Nm
    limits = [*_servo_limits(machine, scenario),
              _symmetric(f"{machine}/limits/preload_torque", m_t, "tension torque M_T", "N m")]
    daq = f"{a}/daq"
    tabs: list[rrb.Container | rrb.View | None] = [
        _servo_overview(machine, axes, "um"),
        rrb.Vertical(
            _plot(f"{n} motor torques: master, slave, ±M_T [N m]",
                  [f"{a}/torque", f"{a}/torque_slave", f"{machine}/limits/preload_torque"],
                  "RightTop"),
            name="preload",
        ),
        rrb.Grid(
            _plot("tool-tip acceleration [m/s²]", [f"{daq}/a_tool"]),
            _plot("shaker force [N]", [f"{daq}/F_tool"]),
            _plot("linear scale and tool tip [µm]", [_um(f"{daq}/x_scale"),
                                                     _um(f"{daq}/x_tool")]),
            _plot("motor angles [rad]", [f"{daq}/theta_m1", f"{daq}/theta_m2"]),
            grid_columns=2,
            name="shaker 8 kHz",
        ),
        rackpinion_scene(axes).view(),
        _servo_axis_tab(machine, a, "um"),
        _report_tab(images),
        _bus_tab(machine),
    ]
    tab = "shaker test"
    plots = [
        *_servo_move_plots(machine, a, tab, "um")[:3],  # all but the torque, for both's
        MovePlot(f"{tab}: {n} motor torques: master, slave, ±M_T [N m]",
                 (f"{a}/torque", f"{a}/torque_slave", f"{machine}/limits/preload_torque"),
                 "RightTop"),
        MovePlot(f"{tab}: shaker force [N]", (f"{daq}/F_tool",)),
    ]
    return RecordingLayout(
        tabs=tuple(t for t in tabs if t is not None),
        blueprint=_blueprint(tabs),
        display=tuple(_servo_display(axes, "um")),
        limits=tuple(limits),
        states=_states(axes),
        moves=(MoveTab("shaker test", tab, tuple(plots)),),
    )


# ------------------------------------------------------------------------------ press brake

#: The press brake's plant signals logged in display units beside their SI series
#: (:mod:`cosim.commissioning.pressbrake`): name -> display suffix.
PRESSBRAKE_PLANT_DISPLAY: dict[str, str] = {
    "y1": "mm", "y2": "mm", "heave": "mm", "tilt": "deg",
    "pA1": "bar", "pB1": "bar", "pA2": "bar", "pB2": "bar", "p_supply": "bar",
    "F_bend1": "kN", "F_bend2": "kN", "hy1_force": "kN", "hy2_force": "kN",
}


def pressbrake_layout(
    scenario: Scenario, axes: Sequence[str], images: Sequence[str], *, supply_Pa: float,
    supply_band: float,
) -> RecordingLayout:
    """The layout of the electrohydraulic press brake (two cylinders Y1, Y2).

    Tabs: overview (Y1 and Y2 stroke against their targets and depths in mm, the
    parallelism deviation in µm against ``pressbrake.deviation_limit_m``, both following
    errors in µm against ±0x6065, the drive states), hydraulics (pA/pB of both cylinders
    and the supply in bar against its ±10 % band, cylinder and bending forces in kN against
    the force limit, the ram tilt in degrees, the ram in 3D), per cylinder (stroke in mm,
    velocity in mm/s, force in kN, following error in µm), the report images, the bus. In
    the final blueprint, after the overview: the ``bending cycle`` tab, its plots limited to
    the cycle (both strokes against their targets and depths, both following errors, the
    cylinder velocities and forces, the parallelism deviation).

    Parameters
    ----------
    scenario : Scenario
        The machine file as the session runs it (``[pressbrake]``, ``[drive]``).
    axes : sequence of str
        Entities of the two cylinders, ``/pressbrake/y1`` and ``/pressbrake/y2``.
    images : sequence of str
        Entities of the report images.
    supply_Pa : float
        The supply pressure setting (the plant's ``p_s``), Pa.
    supply_band : float
        The supply's tolerated deviation as a fraction of it (0.1: ±10 %).

    Returns
    -------
    RecordingLayout
    """
    machine = _machine(axes)
    pb = scenario.pressbrake
    plant = f"{machine}/plant"
    lim = f"{machine}/limits"
    p_s_bar = supply_Pa * DISPLAY_UNITS["bar"][1]
    force_kN = pb.force_limit_N * DISPLAY_UNITS["kN"][1]
    depths = (pb.depth_Y1_m, pb.depth_Y2_m)
    parallelism = f"{machine}/parallelism_deviation"
    limits = [
        LimitLine(f"{lim}/depth_mm", tuple(d * 1e3 for d in depths[: len(axes)]),
                  tuple(f"{_label(a)} depth" for a in axes), "mm", _TARGET_COLOR),
        _symmetric(f"{lim}/parallelism_tolerance_um", pb.deviation_limit_m * 1e6,
                   "parallelism tolerance", "µm"),
        _window_um(machine, scenario),
        LimitLine(f"{lim}/force_limit_kN", (force_kN,), ("force limit 0x6072",), "kN"),
        LimitLine(f"{lim}/supply_band_bar", ((1 - supply_band) * p_s_bar,
                                             (1 + supply_band) * p_s_bar),
                  ("supply −10 %", "supply +10 %"), "bar"),
    ]
    display: list[DisplaySeries] = [DisplaySeries(parallelism, "um", "Y2 − Y1 − offset")]
    units: dict[str, str] = {}
    for a in axes:
        n = _label(a)
        display += [
            DisplaySeries(f"{a}/position_demand", "mm", f"{n} target"),
            DisplaySeries(f"{a}/position", "mm", f"{n} stroke (encoder)"),
            DisplaySeries(f"{a}/following_error", "um", f"{n} following error"),
            DisplaySeries(f"{a}/torque", "kN", f"{n} cylinder force (0x6077)"),
            DisplaySeries(f"{a}/plant/table_velocity", "mm_s", f"{n} cylinder velocity"),
        ]
        # a hydraulic drive reports its cylinder force as "torque", its speed in m/s
        units.update({f"{a}/torque": "N", f"{a}/plant/motor_velocity": "m/s"})
    hydraulics = rrb.Vertical(
        rrb.Horizontal(
            _plot("cylinder pressures and supply [bar]",
                  [_bar(f"{plant}/{p}") for p in ("pA1", "pB1", "pA2", "pB2", "p_supply")]
                  + [f"{lim}/supply_band_bar"]),
            _plot("forces [kN]",
                  [_kn(f"{plant}/{f}") for f in ("hy1_force", "hy2_force", "F_bend1",
                                                  "F_bend2")]
                  + [f"{lim}/force_limit_kN"]),
        ),
        rrb.Horizontal(
            _plot("ram tilt [°]", [display_entity(f"{plant}/tilt", "deg")]),
            rrb.Spatial3DView(
                origin=machine, contents=[f"{machine}/ram"], name="ram (3D)",
                eye_controls=rrb.EyeControls3D(position=(0.0, -6.0, 1.0),
                                               look_target=(0.0, 0.0, -0.1),
                                               eye_up=(0.0, 0.0, 1.0)),
            ),
        ),
        name="hydraulics",
    )
    tabs: list[rrb.Container | rrb.View | None] = [
        rrb.Vertical(
            _plot("Y1 and Y2 stroke, targets and depths [mm]",
                  [e for a in axes for e in (_mm(f"{a}/position_demand"),
                                             _mm(f"{a}/position"))]
                  + [f"{lim}/depth_mm"]),
            rrb.Horizontal(
                _plot("parallelism deviation [µm]",
                      [_um(parallelism), f"{lim}/parallelism_tolerance_um"], "RightTop"),
                _plot("following error [µm]",
                      [_um(f"{a}/following_error") for a in axes]
                      + [f"{lim}/following_error_window_um"], "RightTop"),
            ),
            _states_view(axes),
            row_shares=[3, 3, _states_share(axes)],
            name="overview",
        ),
        hydraulics,
    ]
    for a in axes:
        n = _label(a)
        tabs.append(rrb.Grid(
            _plot(f"{n} stroke and target [mm]",
                  [_mm(f"{a}/position_demand"), _mm(f"{a}/position"), f"{lim}/depth_mm"]),
            _plot(f"{n} cylinder velocity [mm/s]",
                  [display_entity(f"{a}/plant/table_velocity", "mm_s")]),
            _plot(f"{n} cylinder force [kN]",
                  [_kn(f"{a}/torque"), f"{lim}/force_limit_kN"]),
            _plot(f"{n} following error [µm]",
                  [_um(f"{a}/following_error"), f"{lim}/following_error_window_um"],
                  "RightTop"),
            grid_columns=2,
            name=n,
        ))
    tabs += [_report_tab(images), _bus_tab(machine)]
    tab = "bending cycle"
    names = " and ".join(_label(a) for a in axes)
    move = MoveTab("bending cycle", tab, (
        MovePlot(f"{tab}: {names} stroke and target [mm]",
                 (*(e for a in axes for e in (_mm(f"{a}/position_demand"),
                                              _mm(f"{a}/position"))), f"{lim}/depth_mm")),
        MovePlot(f"{tab}: following error [µm]",
                 (*(_um(f"{a}/following_error") for a in axes),
                  f"{lim}/following_error_window_um"), "RightTop"),
        MovePlot(f"{tab}: cylinder velocity [mm/s]",
                 tuple(display_entity(f"{a}/plant/table_velocity", "mm_s") for a in axes)),
        MovePlot(f"{tab}: cylinder force [kN]",
                 (*(_kn(f"{a}/torque") for a in axes), f"{lim}/force_limit_kN")),
        MovePlot(f"{tab}: parallelism deviation [µm]",
                 (_um(parallelism), f"{lim}/parallelism_tolerance_um"), "RightTop"),
    ))
    return RecordingLayout(
        tabs=tuple(t for t in tabs if t is not None),
        blueprint=_blueprint(tabs),
        display=tuple(display),
        limits=tuple(limits),
        states=_states(axes),
        units=units,
        moves=(move,),
    )


def _bar(entity: str) -> str:
    return display_entity(entity, "bar")


def _kn(entity: str) -> str:
    return display_entity(entity, "kN")


# ------------------------------------------------------------------------------ 3D scenes

Vec3 = tuple[float, float, float]

_BED_COLOR: Color = (110, 115, 125)
_STEEL_COLOR: Color = (185, 185, 195)
_MOTOR_COLOR: Color = (60, 90, 160)
_MOVING_COLOR: Color = (235, 150, 40)
_RAM_COLOR: Color = (200, 70, 70)


@dataclass(frozen=True)
class StaticBoxes:
    """Fixed parts of a machine drawn as boxes in one entity (:meth:`RerunRecorder.boxes_3d`).

    Attributes
    ----------
    entity : str
        Entity path.
    half_sizes_m : tuple of Vec3
        Half extent of each box along x, y, z, m.
    centers_m : tuple of Vec3
        Centre of each box, m.
    color : Color
        Colour of every box.
    """

    entity: str
    half_sizes_m: tuple[Vec3, ...]
    centers_m: tuple[Vec3, ...]
    color: Color = _BED_COLOR


@dataclass(frozen=True)
class MovingBox:
    """A box whose pose is logged over ``sim_time`` (:meth:`RerunRecorder.ram_3d`).

    Attributes
    ----------
    entity : str
        Entity path; a child of another moving box moves with it.
    half_size_m : Vec3
        Half extent along x, y, z, m.
    center_m : Vec3
        Box centre in the entity frame, m (the frame's origin is the pivot of a rotation).
    color : Color
        Box colour.
    """

    entity: str
    half_size_m: Vec3
    center_m: Vec3 = (0.0, 0.0, 0.0)
    color: Color = _MOVING_COLOR


@dataclass(frozen=True)
class Scene3D:
    """A machine in 3D: its fixed parts, its moving boxes, a label and a fixed camera.

    x runs along the axis, z up. The job logs the fixed parts and the boxes before the run
    (:meth:`log_static`), so the view is never empty, and the poses after it, from the
    recorded signals.

    Attributes
    ----------
    name : str
        Name of the 3D view.
    origin : str
        The view's space origin; every entity is below it.
    static : tuple of StaticBoxes
        The fixed parts.
    moving : tuple of MovingBox
        The boxes whose poses are logged.
    label_entity : str
        Entity of the text label (what is drawn, and how magnified).
    label_position_m : Vec3
        Where the label sits, m.
    eye_position_m, look_target_m, eye_up : Vec3
        The fixed camera (``rrb.EyeControls3D``): eye position and the point it looks at,
        m, and the up direction.
    """

    name: str
    origin: str
    static: tuple[StaticBoxes, ...]
    moving: tuple[MovingBox, ...]
    label_entity: str
    label_position_m: Vec3
    eye_position_m: Vec3
    look_target_m: Vec3
    eye_up: Vec3 = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        for e in self.entities:
            _check_entity(e)
            if not e.startswith(self.origin.rstrip("/") + "/"):
                raise RecordingInputError(f"scene {self.name!r}: {e} is not below "
                                          f"{self.origin}")

    @property
    def entities(self) -> tuple[str, ...]:
        """Every entity the scene logs, fixed parts first."""
        return (*(s.entity for s in self.static), *(m.entity for m in self.moving),
                self.label_entity)

    def box(self, entity: str) -> MovingBox:
        """The moving box at ``entity``."""
        for m in self.moving:
            if m.entity == entity:
                return m
        raise RecordingInputError(f"scene {self.name!r} has no moving box {entity}")

    def view(self) -> rrb.Spatial3DView:
        """The 3D view of exactly the scene's entities, its camera fixed."""
        return rrb.Spatial3DView(
            origin=self.origin, contents=list(self.entities), name=self.name,
            eye_controls=rrb.EyeControls3D(position=self.eye_position_m,
                                           look_target=self.look_target_m,
                                           eye_up=self.eye_up),
        )

    def log_static(self, recorder: TypedLoggers, label: str) -> None:
        """Log the fixed parts, the moving boxes (no pose yet) and the label ``label``.

        Parameters
        ----------
        recorder : TypedLoggers
            The open recording (a :class:`~cosim.rerun_recorder.RerunRecorder`).
        label : str
            The label's text (logged again, e.g. with the magnification, by
            :meth:`TypedLoggers.label_3d`).
        """
        for s in self.static:
            recorder.boxes_3d(s.entity, np.asarray(s.half_sizes_m), np.asarray(s.centers_m),
                              color=s.color)
        empty = np.zeros(0, dtype=np.int64)
        for m in self.moving:
            recorder.ram_3d(m.entity, empty, np.zeros((0, 3)), half_size_m=m.half_size_m,
                            center_m=m.center_m, color=m.color)
        recorder.label_3d(self.label_entity, self.label_position_m, label)


def pose_samples(t_ns: np.ndarray, rate_Hz: float) -> np.ndarray:
    """Indices of the samples kept when poses are logged at ``rate_Hz``: the first sample of
    each period ``1/rate_Hz`` (all of them for a slower signal).

    Parameters
    ----------
    t_ns : numpy.ndarray
        Sample times, integer ns, strictly increasing.
    rate_Hz : float
        Pose rate, Hz, > 0.

    Returns
    -------
    numpy.ndarray
        int64 indices into ``t_ns``, increasing.
    """
    if not rate_Hz > 0:
        raise RecordingInputError(f"pose rate {rate_Hz!r} Hz must be > 0")
    t = np.asarray(t_ns, dtype=np.int64)
    if t.size == 0:
        return np.zeros(0, dtype=np.int64)
    period = max(1, round(1e9 / rate_Hz))
    bins = np.floor_divide(t, period)
    keep = np.ones(t.size, dtype=bool)
    keep[1:] = bins[1:] != bins[:-1]
    return np.flatnonzero(keep).astype(np.int64)


def magnification(peak_m: float, shown_m: float) -> float:
    """A round factor (1, 2 or 5 times a power of ten, at least 1) that draws a peak
    displacement ``peak_m`` at most ``shown_m`` long.

    Parameters
    ----------
    peak_m : float
        Largest displacement, m (0 or not finite: factor 1).
    shown_m : float
        Its largest drawn length, m, > 0.

    Returns
    -------
    float
    """
    if not (np.isfinite(peak_m) and peak_m > 0) or shown_m <= peak_m:
        return 1.0
    ratio = shown_m / peak_m
    decade = 10.0 ** np.floor(np.log10(ratio))
    return float(max(f * decade for f in (1.0, 2.0, 5.0) if f * decade <= ratio))


def _ballscrew_plant(scenario: Scenario, name: str) -> float:
    """A ballscrew FMU parameter: the machine file's ``[plant]`` value or the FMU default."""
    if name in scenario.plant:
        return float(scenario.plant[name])
    from fmus.build import FMUS_DIR
    from fmus.variables import load_table

    start = load_table(FMUS_DIR / "ballscrew" / "variables.toml").by_name()[name].start
    if not isinstance(start, (int, float)):
        raise RecordingInputError(f"plant.{name} has no numeric default in the ballscrew FMU")
    return float(start)


#: Pose rate of the ballscrew's table and the rack-and-pinion's carriage, Hz.
SCENE_POSE_RATE_HZ = 100.0


def ballscrew_scene(scenario: Scenario, axes: Sequence[str]) -> Scene3D | None:
    """The ballscrew in 3D, for the ``ballscrew`` machine type (None for any other: the
    geometry is the ballscrew FMU's).

    Along x: the motor and coupling left of the screw, the screw (``plant.L_screw`` between
    its bearings) on the bed between two guide rails, and the table (entity ``…/table``, its
    origin at the nut) whose translation along x is the table position
    ``/{machine}/{axis}/plant/table_position`` of the first axis, not magnified: table
    position 0 puts the nut ``plant.x_nut0`` from the motor-side bearing. The camera looks
    at the whole screw from the front, above.

    Parameters
    ----------
    scenario : Scenario
        The machine file.
    axes : sequence of str
        Entity of each recorded axis, ``/{machine}/{axis}``.

    Returns
    -------
    Scene3D or None
    """
    if scenario.machine.type != "ballscrew" or not axes or not scenario.axes[0].ports.x_load:
        return None
    origin = f"{_machine(axes)}/scene"
    length = _ballscrew_plant(scenario, "L_screw")
    nut0 = _ballscrew_plant(scenario, "x_nut0")
    if not (length > 0 and 0 <= nut0 <= length):
        return None
    left, right = -nut0, length - nut0  # the bearings, in table-position coordinates
    x0, x1 = left - 0.3, right + 0.08
    bed_cx, bed_hx = 0.5 * (x0 + x1), 0.5 * (x1 - x0)
    mid = 0.5 * (left + right)
    return Scene3D(
        name="ballscrew (3D)",
        origin=origin,
        static=(
            StaticBoxes(f"{origin}/bed",
                        ((bed_hx, 0.2, 0.03), (0.5 * length + 0.05, 0.015, 0.015),
                         (0.5 * length + 0.05, 0.015, 0.015), (0.02, 0.05, 0.04),
                         (0.02, 0.05, 0.04)),
                        ((bed_cx, 0.0, -0.11), (mid, 0.13, -0.065), (mid, -0.13, -0.065),
                         (left - 0.02, 0.0, -0.04), (right + 0.02, 0.0, -0.04))),
            StaticBoxes(f"{origin}/screw", ((0.5 * length, 0.012, 0.012),),
                        ((mid, 0.0, 0.0),), _STEEL_COLOR),
            StaticBoxes(f"{origin}/motor", ((0.08, 0.065, 0.065), (0.03, 0.025, 0.025)),
                        ((left - 0.2, 0.0, 0.0), (left - 0.07, 0.0, 0.0)), _MOTOR_COLOR),
        ),
        moving=(MovingBox(f"{origin}/table", (0.12, 0.16, 0.03), (0.0, 0.0, 0.03)),),
        label_entity=f"{origin}/label",
        label_position_m=(mid, 0.0, 0.2),
        eye_position_m=(bed_cx, -2.0 * bed_hx, 0.9 * bed_hx),
        look_target_m=(bed_cx, 0.0, -0.05),
    )


#: The rack and pinion's drawn ram length (carriage to tool tip), m, and the longest its
#: magnified tool-tip deflection is drawn, m.
RAM_LENGTH_M = 1.2
RAM_DEFLECTION_SHOWN_M = 0.12
#: Pose rate of the ram during the shaker test, Hz: ≥ 10 poses per period up to 100 Hz.
RAM_POSE_RATE_HZ = 1000.0


def rackpinion_scene(axes: Sequence[str]) -> Scene3D:
    """The rack-and-pinion axis in 3D.

    Along x: the cross rail with the rack, the carriage (entity ``…/carriage``) whose
    translation along x is the carriage position ``{axis}/plant/table_position``, not
    magnified, and below it the ram (``…/carriage/ram``, a child of the carriage: it moves
    with it), :data:`RAM_LENGTH_M` long, tilted about its top so that its tip is displaced
    by the tool-tip deflection ``x_tool − x_scale`` of the shaker test, magnified (the
    label says by how much). The camera looks at the ram from the front.

    Parameters
    ----------
    axes : sequence of str
        Entity of the recorded axis (the master), ``/rackpinion/x``.

    Returns
    -------
    Scene3D
    """
    origin = f"{_machine(axes)}/scene"
    carriage = f"{origin}/carriage"
    return Scene3D(
        name="rack and pinion (3D)",
        origin=origin,
        static=(
            StaticBoxes(f"{origin}/rail", ((1.0, 0.15, 0.15), (0.95, 0.02, 0.03)),
                        ((0.0, 0.3, 0.0), (0.0, 0.13, 0.1))),
        ),
        moving=(
            MovingBox(carriage, (0.25, 0.1, 0.2)),
            MovingBox(f"{carriage}/ram", (0.09, 0.09, 0.5 * RAM_LENGTH_M),
                      (0.0, 0.0, -0.5 * RAM_LENGTH_M), _RAM_COLOR),
        ),
        label_entity=f"{origin}/label",
        label_position_m=(0.35, 0.0, -0.5 * RAM_LENGTH_M),
        eye_position_m=(0.5, -2.5, -0.2),
        look_target_m=(0.0, 0.0, -0.55),
    )
