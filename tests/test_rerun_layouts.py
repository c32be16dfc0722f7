"""The recording layout of each machine type, checked on real commissioning recordings.

The ballscrew, the press-brake and (with a 1 s shaker sweep) the rack-and-pinion
commissionings run once each (module fixtures, ≈ 10 s, 6 s and 5 s); their
``recording.rrd`` is read back with :mod:`cosim.rerun_read`, blueprint included. Checked: every view of the stored blueprint shows entities that exist and hold
finite data; every series' legend carries the unit of its quantity (the SI series and the
display series in µm, mm, bar, kN beside them); the display series are the SI ones scaled;
the limit lines hold the machine file's values; the decoded CiA 402 states; the side panels
collapsed and the time panel paused. The final blueprint, written when the run completed:
one blueprint store, a move tab after the overview (the ballscrew's move, the press brake's
bending cycle, the rack and pinion's shaker test) whose plots show only the move's span of
``sim_time``, the span of ``summary.json`` within a cycle, every entity in them with finite
data inside it; that tab active, the time panel paused with the move selected. A press-brake
run with a following-error window too tight faults a drive: its EMCY is in the recording as
an ERROR entry, its state as FAULT. The rack and pinion's identification (≈ 2 s) and a
``cosim cnc`` run (≈ 4 s) get the views of the machine's layout they fill, the
identification's 3D view included; a ``cosim cnc`` run of the X–Y table records both axes
under their names, with a finite velocity, and the bus frames.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rerun as rr

from cosim.commissioning.result import CommissioningResult
from cosim.errors import CommissioningError
from cosim.machines import run_commissioning
from cosim.rerun_conventions import DISPLAY_UNITS, EMCY_ENTITY
from cosim.rerun_layouts import generic_layout, recording_layout
from cosim.rerun_observer import emcy_text, state_name
from cosim.rerun_read import (
    BlueprintView,
    list_entities,
    read_blueprint_tabs,
    read_blueprint_views,
    read_images,
    read_recording,
    read_series_names,
    read_states,
    read_text_log,
    read_time_panel,
    read_transform_3d,
)
from cosim.rerun_recorder import RerunRecorder
from cosim.scenario import load_scenario

# --------------------------------------------------------------------------- fixtures

#: The rack-and-pinion's shaker test shortened to one 1 s sweep (≈ 5 s in all).
SHORT_SHAKER = ["experiments.shaker.duration_s=1", "experiments.shaker.repeats=1",
                "experiments.shaker.settle_s=0.2"]


@pytest.fixture(scope="module")
def ballscrew(tmp_path_factory: pytest.TempPathFactory) -> CommissioningResult:
    out = tmp_path_factory.mktemp("ballscrew")
    return run_commissioning(load_scenario("ballscrew"), out, progress=False)


@pytest.fixture(scope="module")
def rackpinion(tmp_path_factory: pytest.TempPathFactory) -> CommissioningResult:
    out = tmp_path_factory.mktemp("rackpinion")
    sc = load_scenario("rackpinion", SHORT_SHAKER)
    return run_commissioning(sc, out, progress=False)


@pytest.fixture(scope="module")
def pressbrake(tmp_path_factory: pytest.TempPathFactory) -> CommissioningResult:
    out = tmp_path_factory.mktemp("pressbrake")
    return run_commissioning(load_scenario("pressbrake"), out, progress=False)


def _rrd(result: CommissioningResult) -> Path:
    return result.out_dir / "recording.rrd"


def _summary(result: CommissioningResult) -> dict[str, Any]:
    return json.loads((result.out_dir / "summary.json").read_text())


def _views(result: CommissioningResult) -> dict[str, BlueprintView]:
    views = read_blueprint_views(_rrd(result))
    by_name = {v.name: v for v in views if v.name is not None}
    assert len(by_name) == len(views), "every view has a name of its own"
    return by_name


def _unit_of_title(title: str) -> str | None:
    """``"X position [mm]"`` -> ``"mm"``."""
    if title.endswith("]") and "[" in title:
        return title[title.rindex("[") + 1: -1]
    return None


# --------------------------------------------------------------------------- every view


def assert_every_view_has_data(path: Path) -> None:
    """Every view of the recording's stored blueprint shows entities that exist, with finite
    data of the view's kind (series in the view's unit, states, texts, images, 3D poses)."""
    entities = list_entities(path)
    series = read_recording(path)
    names = read_series_names(path)
    for view in read_blueprint_views(path):
        shown = [e for e in entities if view.shows(e)]
        assert shown, f"view {view.name!r} ({view.kind}) shows nothing: {view.contents}"
        for rule in view.contents:  # every entity named explicitly exists (EMCY: on a fault)
            if "*" not in rule and "$origin" not in rule and rule != EMCY_ENTITY:
                assert rule in entities, f"view {view.name!r}: {rule} was never logged"
        if view.kind == "TimeSeries":
            unit = _unit_of_title(view.name or "")
            for e in shown:
                t, v = series[e]
                assert t.size >= 2 and np.isfinite(v).any(), f"{view.name!r}: {e} has no data"
                if unit is not None:  # the view's unit is every series' unit
                    assert all(n.endswith(f"[{unit}]") for n in names[e]), (view.name, e,
                                                                            names[e])
        elif view.kind == "StateTimeline":
            for e in shown:
                states = read_states(path, e)
                assert "OPERATION_ENABLED" in states.states, (e, states.states)
        elif view.kind == "TextLog":
            assert any(read_text_log(path, e).texts for e in shown), view.name
        elif view.kind == "2D":
            assert all(read_images(path, e) for e in shown), view.name
        elif view.kind == "3D":  # its moving boxes have poses, its fixed parts none
            moving = [e for e in shown if "Transform3D:translation" in entities[e]]
            assert moving, f"view {view.name!r}: nothing moves"
            for e in moving:
                assert read_transform_3d(path, e).t_ns.size > 100, (view.name, e)
        else:
            pytest.fail(f"unexpected view kind {view.kind}")


@pytest.mark.parametrize("job", ["ballscrew", "pressbrake", "rackpinion"])
def test_every_view_shows_existing_entities_with_finite_data(
        job: str, request: pytest.FixtureRequest) -> None:
    result: CommissioningResult = request.getfixturevalue(job)
    assert_every_view_has_data(_rrd(result))


def test_the_identification_recording_fills_every_view_of_its_layout(tmp_path: Path) -> None:
    """The rack and pinion's low-gain identification (one 1 s shaker sweep and torque chirp
    per drive) records under the machine's layout, less the shaker tab (its 8 kHz
    acquisitions are not logged): the 3D view is filled (the scene and its poses are
    logged), so are the following error and the slave torque; P is identified."""
    from cosim.commissioning.identification import run_identification

    P = run_identification(load_scenario("rackpinion", SHORT_SHAKER), tmp_path)
    assert (tmp_path / "P_identified.uff").is_file() and P is not None
    path = tmp_path / "recording.rrd"
    views = read_blueprint_views(path)
    assert {v.kind for v in views} >= {"3D", "TimeSeries", "StateTimeline", "TextLog"}
    assert not [v.name for v in views if "/daq/" in " ".join(v.contents)]
    assert_every_view_has_data(path)
    ram = read_transform_3d(path, "/rackpinion/scene/carriage/ram")
    assert np.any(ram.quaternion_xyzw[:, 1] != 0), "the ram never tilts"


@pytest.mark.parametrize("machine", ["ballscrew", "rackpinion"])
def test_a_cnc_recording_gets_the_views_of_the_machine_layout_it_fills(
        machine: str, tmp_path: Path) -> None:
    """``cosim cnc`` (one move forward and back, in process): the machine type's layout,
    less the views of what the job does not record (plant signals, acquisitions, the 3D
    scene), plus the other drives of a master-slave axis; every view filled, the bus frames
    included (a lockstep run)."""
    import time

    from cosim.machines import load_machine, run_cnc

    sc = load_machine(machine, [f'bus.spec="virtual:layout-{time.monotonic_ns()}"',
                                "output.bus_log=false"])
    result = run_cnc(sc, tmp_path, in_process=True, moves=1)
    assert result.ok, result.summary["error"]
    path = tmp_path / "recording.rrd"
    assert_every_view_has_data(path)
    views = {v.name: v for v in read_blueprint_views(path)}
    entity = f"/{machine}/x"

    def names(node: object) -> set[str]:
        if isinstance(node, rr.blueprint.View):
            return {str(node.name)}
        return set().union(*(names(c) for c in getattr(node, "contents", ())))

    full = names(rr.blueprint.Tabs(*recording_layout(sc, [entity], []).tabs))
    assert set(views) - {"position, every drive", "torque, every drive"} <= full
    assert len(full) > len(views) + 3  # plant, trace (acquisitions), 3D
    assert {"drive states (CiA 402)", "X following error [µm]", "events and EMCY",
            "bus frames"} <= set(views)
    assert not any(v.kind == "3D" for v in views.values())
    assert len(rr.chunk.RrdReader(path).blueprints()) == 1  # the start one: no move tab
    assert read_blueprint_tabs(path).names[0] == "overview"
    assert not any(v.time_range for v in views.values())
    assert views["X following error [µm]"].contents == (
        f"{entity}/following_error_um", f"/{machine}/limits/following_error_window_um")
    assert ("torque, every drive" in views) == (machine == "rackpinion")
    states = read_states(path, f"{entity}/cia402_state")
    assert "OPERATION_ENABLED" in states.states


def test_a_cnc_recording_of_the_xy_table_names_every_axis(tmp_path: Path) -> None:
    """``cosim cnc xy_table`` (in process): each axis under its machine-file name (not the
    Y drive as ``/xy_table/x/position_node2``), its velocity finite although the drives do
    not send 0x606C (the slope of the actual positions, named so), its states decoded; the
    bus frames and the views of both axes filled. The signals file keeps its columns, and
    the recording's X signals are the file's, bit for bit, but the velocity."""
    import time

    from cosim.cnc.job import SIGNALS
    from cosim.machines import load_machine, run_cnc

    sc = load_machine("xy_table", [f'bus.spec="virtual:xy-{time.monotonic_ns()}"',
                                   "output.bus_log=false"])
    result = run_cnc(sc, tmp_path, in_process=True, moves=1)
    assert result.ok, result.summary["error"]
    path = tmp_path / "recording.rrd"
    series = read_recording(path)
    assert not [e for e in series if "_node" in e]
    cycles = result.summary["cycles"]
    v_max = sc.experiments.move.v_max_m_s
    for axis in ("x", "y"):
        for q in ("position", "position_motor", "velocity_command", "velocity", "torque",
                  "statusword"):
            t, v = series[f"/xy_table/{axis}/{q}"]
            assert t.size == cycles and np.count_nonzero(~np.isfinite(v)) <= 1, (axis, q)
        # the moves' top speed, from the positions (±2 %: one cycle's position step)
        assert np.nanmax(np.abs(series[f"/xy_table/{axis}/velocity"][1])) == pytest.approx(
            v_max, rel=0.02)
        assert read_series_names(path)[f"/xy_table/{axis}/velocity"] == [
            "velocity (Δ actual position / Δt) [m/s]"]
        assert "OPERATION_ENABLED" in read_states(path, f"/xy_table/{axis}/cia402_state").states
    # the demand and the following error are the moving axis's only
    assert "/xy_table/x/following_error_um" in series
    assert "/xy_table/y/following_error" not in series
    assert_every_view_has_data(path)
    views = {v.name for v in read_blueprint_views(path)}
    assert {"Y position [mm]", "Y velocity [m/s]", "Y torque [N m]", "bus frames"} <= views
    assert len(read_text_log(path, "/bus/frames").texts) == result.summary["bus_frames"]
    # the signals file: as before, the further drive as position_node2 and torque_node2
    assert list(result.signals) == [q for q, _ in SIGNALS] + ["position_node2", "torque_node2"]
    for q, values in result.signals.items():
        if "_node" not in q and q != "velocity":
            t, v = series[f"/xy_table/x/{q}"]
            assert np.array_equal(t, result.t_ns), q
            assert np.array_equal(v.view(np.uint64), values.view(np.uint64)), q
    assert np.isnan(result.signals["velocity"]).all()  # not on the bus
    np.testing.assert_array_equal(series["/xy_table/y/position_motor"][1],
                                  result.signals["position_node2"])


@pytest.mark.parametrize("job", ["ballscrew", "pressbrake", "rackpinion"])
def test_every_series_is_labelled_with_the_unit_of_its_quantity(
        job: str, request: pytest.FixtureRequest) -> None:
    result: CommissioningResult = request.getfixturevalue(job)
    hydraulic = job == "pressbrake"
    si = {"position": "m", "position_demand": "m", "position_motor": "m",
          "following_error": "m", "table_position": "m", "parallelism_deviation": "m",
          "velocity": "m/s", "velocity_command": "m/s", "table_velocity": "m/s",
          # a hydraulic drive's "torque" is its cylinder force, its "motor" the cylinder
          "torque": "N" if hydraulic else "N m",
          "motor_velocity": "m/s" if hydraulic else "rad/s",
          "pA1": "Pa", "pB1": "Pa", "pA2": "Pa", "pB2": "Pa", "p_supply": "Pa",
          "F_bend1": "N", "F_bend2": "N", "hy1_force": "N", "hy2_force": "N",
          "tilt": "rad", "y1": "m", "y2": "m", "heave": "m",
          # the rack and pinion's slave torque and its 8 kHz acquisition
          "torque_slave": "N m", "F_tool": "N", "a_tool": "m/s²", "x_tool": "m",
          "x_scale": "m", "theta_m1": "rad", "theta_m2": "rad"}
    names = read_series_names(_rrd(result))
    checked = 0
    for entity, legend in names.items():
        last = entity.rsplit("/", 1)[-1]
        display = [s for s in DISPLAY_UNITS if last.endswith(f"_{s}")]
        if display:
            unit = DISPLAY_UNITS[max(display, key=len)][0]
        elif entity.rsplit("/", 2)[-2] == "trace":
            unit = {"torque": "N m", "motor_velocity": "rad/s", "table_velocity": "m/s",
                    "excitation": None}[last]
        elif last == "statusword":
            unit = None
        elif last in ("torque_limit", "preload_torque"):
            unit = "N m"
        else:
            unit = si[last]
        if unit is None:
            assert not any(n.endswith("]") for n in legend), (entity, legend)
        else:
            assert all(n.endswith(f" [{unit}]") for n in legend), (entity, legend, unit)
        checked += 1
    assert checked == len(names) > 20


@pytest.mark.parametrize("job", ["ballscrew", "pressbrake", "rackpinion"])
def test_panels_collapsed_and_time_paused_on_sim_time(
        job: str, request: pytest.FixtureRequest) -> None:
    reader = rr.chunk.RrdReader(_rrd(request.getfixturevalue(job)))
    (entry,) = reader.blueprints()
    found: dict[tuple[str, str], Any] = {}
    for chunk in reader.stream(store=entry).to_chunks():
        rb = chunk.to_record_batch()
        for c in rb.schema.names:
            if "Panel" in c:
                found[(chunk.entity_path, c)] = rb.column(c).to_pylist()[-1][0]
    collapsed, paused = 2, 1  # rrb.PanelState.Collapsed, rrb.PlayState.Paused
    assert found[("/blueprint_panel", "PanelBlueprint:state")] == collapsed
    assert found[("/selection_panel", "PanelBlueprint:state")] == collapsed
    assert found[("/time_panel", "TimePanelBlueprint:state")] == collapsed
    assert found[("/time_panel", "TimePanelBlueprint:timeline")] == "sim_time"
    assert found[("/time_panel", "TimePanelBlueprint:play_state")] == paused


# --------------------------------------------------------------------------- the move tab

#: Per job: the move tab, the event that starts its segment.
MOVE_TABS = {"ballscrew": ("move", "move 0.05 m from"),
             "pressbrake": ("bending cycle", "bending cycle started"),
             "rackpinion": ("shaker test", "shaker ")}


def _move_from_summary(job: str, result: CommissioningResult) -> tuple[float, float]:
    """The move's start and end, s, from ``summary.json``: each job's move is its last
    experiment, so it ends with the simulated time; it lasts the profile and the dwell (the
    ballscrew), the shaker's sweeps (the rack and pinion)."""
    s = _summary(result)
    end = s["simulated_time_s"]
    if job == "ballscrew":
        return end - s["move"]["profile_duration_s"] - s["move"]["dwell_s"], end
    if job == "rackpinion":
        sh = load_scenario("rackpinion", SHORT_SHAKER).experiments.shaker
        return end - sh.duration_s * sh.repeats, end
    return math.nan, end  # the press brake's summary has no start of its cycle


@pytest.mark.parametrize("job", ["ballscrew", "pressbrake", "rackpinion"])
def test_the_final_blueprint_has_the_move_tab_active_on_the_moves_span(
        job: str, request: pytest.FixtureRequest) -> None:
    result: CommissioningResult = request.getfixturevalue(job)
    path = _rrd(result)
    tab, starts_with = MOVE_TABS[job]
    cycle_ns = 1_000_000
    assert len(rr.chunk.RrdReader(path).blueprints()) == 1  # the final one only
    tabs = read_blueprint_tabs(path)
    assert tabs.names[:2] == ("overview", tab) and tabs.active == tab
    # the move tab's plots, and only they, show a span of sim_time: the move's
    views = _views(result)
    moving = {n: v for n, v in views.items() if v.time_range is not None}
    assert len(moving) >= 4 and all(n.startswith(f"{tab}: ") for n in moving), moving
    assert all(v.kind == "TimeSeries" for v in moving.values())
    ((start_ns, end_ns),) = {v.time_range for v in moving.values()}
    events = read_text_log(path, f"/{job}/events")
    (t_event,) = [t for t, text in zip(events.t_ns, events.texts, strict=True)
                  if text.startswith(starts_with)]
    assert start_ns == t_event  # the segment starts with the event that starts it
    start_s, end_s = _move_from_summary(job, result)
    assert abs(end_ns - end_s * 1e9) <= cycle_ns
    if not math.isnan(start_s):
        assert abs(start_ns - start_s * 1e9) <= cycle_ns, (start_ns, start_s)
    # inside the span, every entity of every plot holds finite data (limit lines included)
    series = read_recording(path)
    for name, view in moving.items():
        for e in view.contents:
            t, v = series[e]
            inside = (t >= start_ns) & (t <= end_ns)
            finite = np.isfinite(v[inside]) if v.ndim == 1 else np.isfinite(v[inside]).all(1)
            assert np.count_nonzero(finite) >= 2, (name, e)
    # the actual position is in one of them, and it moves there
    actual = next(e for v in moving.values() for e in v.contents
                  if e.endswith(("/position_mm", "/position_um")))
    t, x = series[actual]
    inside = (t >= start_ns) & (t <= end_ns)
    assert np.ptp(x[inside]) > 0
    # the time panel: paused on sim_time, collapsed, the move selected and looped on
    panel = read_time_panel(path)
    assert (panel.state, panel.timeline, panel.play_state, panel.loop_mode) == (
        "Collapsed", "sim_time", "Paused", "Selection")
    assert panel.time_selection_ns == (start_ns, end_ns)


def test_the_move_tabs_of_a_machine_of_several_axes_are_one_per_axis() -> None:
    """The X–Y table's layout: a move tab per axis, each for the step of its own move; the
    final blueprint puts them after the overview, the first active, both moves selected."""
    from cosim.rerun_layouts import final_blueprint

    sc = load_scenario("xy_table")
    layout = recording_layout(sc, ["/xy_table/x", "/xy_table/y"], [])
    assert [(m.step, m.name) for m in layout.moves] == [("move x", "move X"),
                                                         ("move y", "move Y")]
    assert final_blueprint(layout, {"mechanics FRF x": (0, 5)}) is None  # no move ran
    bp = final_blueprint(layout, {"move x": (10, 20), "move y": (25, 40)})
    assert bp is not None
    root = bp.root_container
    names = [getattr(c, "name", None) for c in root.contents]
    assert names[:3] == ["overview", "move X", "move Y"] and root.active_tab == 1
    assert bp.time_panel.time_selection.min.value == 10
    assert bp.time_panel.time_selection.max.value == 40


# --------------------------------------------------------------------------- ballscrew


def test_ballscrew_following_error_in_um_against_its_window(
        ballscrew: CommissioningResult) -> None:
    path = _rrd(ballscrew)
    summary = _summary(ballscrew)
    data = read_recording(path, "/ballscrew/**")
    t_m, fe_m = data["/ballscrew/x/following_error"]
    t_um, fe_um = data["/ballscrew/x/following_error_um"]
    np.testing.assert_array_equal(t_um, t_m)
    np.testing.assert_allclose(fe_um, fe_m * 1e6, rtol=1e-15, equal_nan=True)
    # the peak in the recording is the summary's (which stays in m)
    peak_um = float(np.nanmax(np.abs(fe_um)))
    assert peak_um == pytest.approx(summary["move"]["max_following_error_m"] * 1e6, rel=1e-12)
    assert 1.0 < peak_um < 20.0
    t_window, window = data["/ballscrew/limits/following_error_window_um"]
    w_um = load_scenario("ballscrew").drive.following_error_window_m * 1e6
    # constant lines from the first to the last sample, a point also where the move starts
    np.testing.assert_array_equal(window, [[w_um, -w_um]] * 3)
    assert [t_window[0], t_window[-1]] == [t_m[0], t_m[-1]]
    _, torque_limit = data["/ballscrew/limits/torque_limit"]
    assert torque_limit[0, 0] == load_scenario("ballscrew").drive.gains.torque_limit_Nm
    # both in the overview's following-error view; positions in mm there
    views = _views(ballscrew)
    fe_view = views["X following error [µm]"]
    assert fe_view.shows("/ballscrew/x/following_error_um")
    assert fe_view.shows("/ballscrew/limits/following_error_window_um")
    assert not fe_view.shows("/ballscrew/x/following_error")  # no plot in metres
    _, pos_mm = data["/ballscrew/x/position_mm"]
    _, pos_m = data["/ballscrew/x/position"]
    np.testing.assert_allclose(pos_mm, pos_m * 1e3, rtol=1e-15)


def test_ballscrew_trace_split_by_unit(ballscrew: CommissioningResult) -> None:
    views = _views(ballscrew)
    for signal, title in (("torque", "X trace: torque [N m]"),
                          ("motor_velocity", "X trace: motor speed [rad/s]"),
                          ("table_velocity", "X trace: load velocity [m/s]"),
                          ("excitation", "X trace: excitation (N m or m/s, by point)")):
        shown = [e for e in list_entities(_rrd(ballscrew)) if views[title].shows(e)]
        assert shown == [f"/ballscrew/x/trace/{signal}"]


def test_ballscrew_states_follow_the_statusword(ballscrew: CommissioningResult) -> None:
    path = _rrd(ballscrew)
    t_sw, sw = read_recording(path, "/ballscrew/x/statusword")["/ballscrew/x/statusword"]
    states = read_states(path, "/ballscrew/x/cia402_state")
    # the decoded state at every change equals the statusword's, and only changes are kept
    for t, s in zip(states.t_ns, states.states, strict=True):
        assert state_name(float(sw[np.searchsorted(t_sw, t)])) == s
    assert all(a != b for a, b in itertools.pairwise(states.states))
    names = [state_name(float(w)) for w in sw]
    changes = sum(a != b for a, b in itertools.pairwise(names)) + 1
    assert len(states.states) == changes
    assert states.states[-1] == "OPERATION_ENABLED"


# --------------------------------------------------------------------------- press brake


def test_pressbrake_views_hold_y2_pressures_in_bar_and_forces_in_kn(
        pressbrake: CommissioningResult) -> None:
    path = _rrd(pressbrake)
    views = _views(pressbrake)
    overview = views["Y1 and Y2 stroke, targets and depths [mm]"]
    for e in ("/pressbrake/y1/position_mm", "/pressbrake/y2/position_mm",
              "/pressbrake/y1/position_demand_mm", "/pressbrake/y2/position_demand_mm",
              "/pressbrake/limits/depth_mm"):
        assert overview.shows(e), e
    assert views["Y2 cylinder force [kN]"].shows("/pressbrake/y2/torque_kN")
    pressures = views["cylinder pressures and supply [bar]"]
    data = read_recording(path, "/pressbrake/**")
    for p in ("pA1", "pB1", "pA2", "pB2", "p_supply"):
        assert pressures.shows(f"/pressbrake/plant/{p}_bar")
        assert not pressures.shows(f"/pressbrake/plant/{p}")
        np.testing.assert_allclose(data[f"/pressbrake/plant/{p}_bar"][1],
                                   data[f"/pressbrake/plant/{p}"][1] * 1e-5, rtol=1e-15)
    summary = _summary(pressbrake)
    # the supply in bar: about the 210 bar setting, its min/max the summary's (in Pa)
    supply = data["/pressbrake/plant/p_supply_bar"][1]
    assert float(supply.min()) == pytest.approx(summary["supply_pressure"]["min_Pa"] * 1e-5)
    assert float(supply.max()) == pytest.approx(summary["supply_pressure"]["max_Pa"] * 1e-5)
    assert 180.0 < supply.min() <= supply.max() < 215.0
    forces = views["forces [kN]"]
    assert forces.shows("/pressbrake/plant/F_bend2_kN")
    assert forces.shows("/pressbrake/limits/force_limit_kN")
    f2 = float(np.max(data["/pressbrake/plant/F_bend2_kN"][1]))
    assert f2 == pytest.approx(summary["bend"]["bend_force_max_N"][1] * 1e-3, rel=1e-12)
    _, band = data["/pressbrake/limits/supply_band_bar"]
    np.testing.assert_allclose(band[0], [189.0, 231.0])
    # the ram's box is in a 3D view
    assert views["ram (3D)"].kind == "3D" and views["ram (3D)"].shows("/pressbrake/ram")


def test_pressbrake_parallelism_peak_in_um_is_the_summarys(
        pressbrake: CommissioningResult) -> None:
    path = _rrd(pressbrake)
    summary = _summary(pressbrake)
    data = read_recording(path, "/pressbrake/**")
    _, dev_um = data["/pressbrake/parallelism_deviation_um"]
    peak_um = float(np.nanmax(np.abs(dev_um)))
    assert peak_um == pytest.approx(summary["bend"]["parallelism_max_m"] * 1e6, rel=1e-12)
    _, tol = data["/pressbrake/limits/parallelism_tolerance_um"]
    limit_um = load_scenario("pressbrake").pressbrake.deviation_limit_m * 1e6
    np.testing.assert_array_equal(tol[0], [limit_um, -limit_um])
    assert 0.0 < peak_um < limit_um
    view = _views(pressbrake)["parallelism deviation [µm]"]
    assert view.shows("/pressbrake/parallelism_deviation_um")
    assert view.shows("/pressbrake/limits/parallelism_tolerance_um")
    # the depth targets and the following errors of both cylinders, in µm
    _, depth = data["/pressbrake/limits/depth_mm"]
    pb = load_scenario("pressbrake").pressbrake
    np.testing.assert_allclose(depth[0], [pb.depth_Y1_m * 1e3, pb.depth_Y2_m * 1e3])
    for i, axis in enumerate(("y1", "y2")):
        fe = data[f"/pressbrake/{axis}/following_error_um"][1]
        assert float(np.nanmax(np.abs(fe))) == pytest.approx(
            summary["bend"]["following_error_max_m"][i] * 1e6, rel=1e-12)


def test_pressbrake_force_is_not_a_torque(pressbrake: CommissioningResult) -> None:
    path = _rrd(pressbrake)
    names = read_series_names(path)
    assert names["/pressbrake/y1/torque"] == ["torque [N]"]
    assert names["/pressbrake/y1/plant/motor_velocity"] == ["motor_velocity [m/s]"]
    data = read_recording(path, "/pressbrake/**")
    np.testing.assert_allclose(data["/pressbrake/y2/torque_kN"][1],
                               data["/pressbrake/y2/torque"][1] * 1e-3, rtol=1e-15)
    # the NaN-only signals of a hydraulic drive (no velocity in its TPDO) are in no view
    for view in read_blueprint_views(path):
        assert not view.shows("/pressbrake/y1/velocity"), view.name
        assert not view.shows("/pressbrake/y1/velocity_command"), view.name


# --------------------------------------------------------------------------- rack and pinion


def test_rackpinion_both_motor_torques_against_the_preload(
        rackpinion: CommissioningResult) -> None:
    path = _rrd(rackpinion)
    data = read_recording(path, "/rackpinion/**")
    sc = load_scenario("rackpinion", SHORT_SHAKER)
    m_t = sc.rackpinion.preload_percent / 100.0 * sc.drive.rated_torque_Nm
    _, preload = data["/rackpinion/limits/preload_torque"]
    np.testing.assert_allclose(preload[0], [m_t, -m_t])
    # held still with the tension torque: master and slave pull against each other by M_T
    _, master = data["/rackpinion/x/torque"]
    _, slave = data["/rackpinion/x/torque_slave"]
    assert master[-1] == pytest.approx(m_t, rel=0.2)
    assert slave[-1] == pytest.approx(-m_t, rel=0.2)
    static = _summary(rackpinion)["preload"]
    assert static["M_T_Nm"] == pytest.approx(m_t)
    assert np.sign(static["torque_master_Nm"]) == np.sign(master[-1])
    assert np.sign(static["torque_slave_Nm"]) == np.sign(slave[-1])
    views = _views(rackpinion)
    torques = views["X motor torques: master, slave, ±M_T [N m]"]
    for e in ("/rackpinion/x/torque", "/rackpinion/x/torque_slave",
              "/rackpinion/limits/preload_torque"):
        assert torques.shows(e), e
    # the scale and the tool tip in µm, the tool-tip acceleration in m/s²
    for name in ("x_scale", "x_tool"):
        np.testing.assert_allclose(data[f"/rackpinion/x/daq/{name}_um"][1],
                                   data[f"/rackpinion/x/daq/{name}"][1] * 1e6, rtol=1e-15)
    assert views["linear scale and tool tip [µm]"].shows("/rackpinion/x/daq/x_scale_um")
    assert views["tool-tip acceleration [m/s²]"].shows("/rackpinion/x/daq/a_tool")


# --------------------------------------------------------------------------- faults


def test_a_drive_fault_is_an_emcy_error_and_a_fault_state(tmp_path: Path) -> None:
    sc = load_scenario("pressbrake", ["drive.following_error_window_m=2e-4"])
    with pytest.raises(CommissioningError, match="EMCY 0x8611"):
        run_commissioning(sc, tmp_path, progress=False)
    path = tmp_path / "recording.rrd"
    emcy = read_text_log(path, EMCY_ENTITY)
    assert emcy.levels == ["ERROR"]
    assert emcy.texts[0].startswith("node 2: EMCY 0x8611 following error")
    frames = read_text_log(path, "/bus/frames")
    errors = [t for t, lv in zip(frames.texts, frames.levels, strict=True) if lv == "ERROR"]
    assert errors == [t for t in frames.texts if t.startswith("082#1186")]
    states = read_states(path, "/pressbrake/y2/cia402_state")
    assert states.states[-2:] == ["FAULT_REACTION_ACTIVE", "FAULT"]
    assert states.t_ns[-2] >= emcy.t_ns[0]
    # the events view shows the EMCY entity beside the events
    (view,) = [v for v in read_blueprint_views(path) if v.name == "events and EMCY"]
    assert view.shows(EMCY_ENTITY) and view.shows("/pressbrake/events")
    # the limits are drawn also when the run stopped on the fault
    _, window = read_recording(path, "/pressbrake/limits/**")[
        "/pressbrake/limits/following_error_window_um"]
    np.testing.assert_allclose(window[0], [200.0, -200.0])


def test_emcy_and_state_texts() -> None:
    assert emcy_text(0x081, bytes.fromhex("1186210000000000")) == (
        "node 1: EMCY 0x8611 following error, error register 0x21", "ERROR")
    assert emcy_text(0x082, bytes(8)) == ("node 2: EMCY 0x0000 error reset", "INFO")
    assert emcy_text(0x181, bytes(8)) is None  # a TPDO
    assert emcy_text(0x080, bytes(8)) is None  # SYNC
    assert state_name(0.0) == ""
    assert state_name(0x0237) == "OPERATION_ENABLED"
    assert state_name(0x0208) == "FAULT"


# --------------------------------------------------------------------------- generic


def test_machine_types_declare_their_layout_and_the_generic_one_is_stored(
        tmp_path: Path) -> None:
    from cosim.machines import machine_type

    for name in ("ballscrew", "torque_axes", "rackpinion", "pressbrake"):
        assert machine_type(name).layout is not None, name
    sc = load_scenario("ballscrew")
    assert recording_layout(sc, ["/ballscrew/x"], []).limits  # the machine type's own
    layout = generic_layout(sc, ["/ballscrew/x"], ["/ballscrew/x/plots/move"])
    path = tmp_path / "generic.rrd"
    with RerunRecorder(path, blueprint=layout.blueprint) as rec:
        rec.series("/ballscrew/x/following_error_um", np.array([0, 1000]), [0.0, 1.0])
    views = {v.name: v for v in read_blueprint_views(path)}
    assert views["x: following error [µm]"].shows("/ballscrew/x/following_error_um")
    assert [d.entity for d in layout.display] == ["/ballscrew/x/following_error_um"]
    assert dict(layout.states) == {"/ballscrew/x/statusword": "/ballscrew/x/cia402_state"}
