"""Blueprints stored in a recording: the default layout of a machine's recording.

:func:`default_blueprint` builds the layout of one machine (axis tabs of time series, the
bus and event logs, FRF plots, a 3D view); :func:`_generic_blueprint` is the one a
:class:`cosim.rerun_recorder.RerunRecorder` stores when its caller gives none. The layouts
machine types declare for their commissioning recordings are in :mod:`cosim.rerun_layouts`.
"""

from __future__ import annotations

from collections.abc import Mapping

import rerun.blueprint as rrb

from cosim.rerun_conventions import (
    BUS_FRAMES_ENTITY,
    TIMELINE,
    RecordingInputError,
    _check_entity,
)


def _generic_blueprint() -> rrb.Blueprint:
    """The blueprint stored when the caller gives none: every series, the bus, sim_time."""
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.TimeSeriesView(origin="/", name="signals"),
            rrb.TextLogView(origin=BUS_FRAMES_ENTITY, name="bus frames"),
            row_shares=[3, 1],
        ),
        rrb.TimePanel(state="expanded", timeline=TIMELINE),
    )


def default_blueprint(
    machine: str,
    axes: list[str],
    signals: Mapping[str, list[str]],
    *,
    images: list[str],
    has_bus: bool,
    has_3d: bool = False,
) -> rrb.Blueprint:
    """The default layout of a machine's recording.

    Left: one tab per axis, holding one ``TimeSeriesView`` per signal group. Right: the
    bus frame log (if any), the machine's event log, one image view per FRF plot in tabs,
    and a 3D view (if any). Below: the time panel on ``sim_time``.

    Parameters
    ----------
    machine : str
        Machine name, the first entity path part.
    axes : list of str
        Axis names; each gets a tab.
    signals : mapping of str to list of str
        Signal groups: each key names one plot, its list the signals drawn in it, e.g.
        ``{"velocity": ["velocity_cmd", "velocity"], "torque": ["torque"]}``. Each axis
        gets every group, with entities ``/{machine}/{axis}/{signal}``.
    images : list of str
        Entity paths of logged PNG plots (FRF, Bode).
    has_bus : bool
        Add a text-log view of :data:`BUS_FRAMES_ENTITY`.
    has_3d : bool
        Add a 3D view of ``/{machine}`` (the press-brake ram).

    Returns
    -------
    rerun.blueprint.Blueprint
        Pass it to :class:`RerunRecorder`.

    Raises
    ------
    RecordingInputError
        If a name would make an invalid entity path, or a group lists no signals.
    """
    _check_entity(f"/{machine}")
    if not axes and not images and not has_bus and not has_3d:
        raise RecordingInputError(f"blueprint for {machine!r}: no axes, images, bus or 3D to show")
    axis_tabs: list[rrb.Container | rrb.View] = []
    for axis in axes:
        _check_entity(f"/{machine}/{axis}")
        views: list[rrb.Container | rrb.View] = []
        for group, names in signals.items():
            if not names:
                raise RecordingInputError(
                    f"blueprint for {machine!r}: group {group!r} lists no signals"
                )
            for s in names:
                _check_entity(f"/{machine}/{axis}/{s}")
            views.append(
                rrb.TimeSeriesView(
                    origin=f"/{machine}/{axis}",
                    contents=[f"$origin/{s}" for s in names],
                    name=f"{axis}: {group}",
                )
            )
        if not views:
            views.append(rrb.TimeSeriesView(origin=f"/{machine}/{axis}", name=axis))
        axis_tabs.append(rrb.Vertical(contents=views, name=axis))
    side: list[rrb.Container | rrb.View] = []
    if has_bus:
        side.append(rrb.TextLogView(origin=BUS_FRAMES_ENTITY, name="bus frames"))
    side.append(rrb.TextLogView(origin=f"/{machine}/events", name=f"{machine} events"))
    if images:
        for img in images:
            _check_entity(img)
        side.append(
            rrb.Tabs(
                contents=[
                    rrb.Spatial2DView(origin=img, name=img.rsplit("/", 1)[-1]) for img in images
                ],
                name="plots",
            )
        )
    if has_3d:
        side.append(rrb.Spatial3DView(origin=f"/{machine}", name=f"{machine} 3D"))
    right = rrb.Vertical(contents=side, name="logs and plots")
    if axis_tabs:
        root: rrb.Container = rrb.Horizontal(
            rrb.Tabs(contents=axis_tabs, name="axes"), right, column_shares=[2, 1]
        )
    else:
        root = right
    return rrb.Blueprint(
        root,
        rrb.TimePanel(state="expanded", timeline=TIMELINE),
        collapse_panels=False,
    )

