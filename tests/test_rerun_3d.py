"""The machine in 3D: the ballscrew and the rack and pinion, checked on real recordings.

Short versions of the shipped runs (ballscrew: 1 s chirps, one repeat, no report; rack and
pinion: one 1 s shaker sweep), ≈ 5-10 s each, and a user's own single-axis machine (the
ballscrew FMU as a ``torque_axes`` machine) are commissioned once each; their
``recording.rrd`` is read back with :mod:`cosim.rerun_read`. Checked: the scene's entities
exist; the ballscrew table's translation is the recorded table position at 100 Hz; the
rack-and-pinion carriage's translation is the carriage position and the ram's tilt is the
recorded tool-tip deflection magnified by the factor its label gives; each 3D view fixes
its camera, which sees every drawn part over the whole travel; every entity of a 3D view
exists; a machine of another type gets no 3D view and no scene.
"""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import numpy as np
import pytest

from cosim.commissioning.rackpinion import ram_tilt_quaternions
from cosim.commissioning.result import CommissioningResult
from cosim.machines import run_commissioning
from cosim.rerun_layouts import (
    RAM_DEFLECTION_SHOWN_M,
    RAM_LENGTH_M,
    RAM_POSE_RATE_HZ,
    SCENE_POSE_RATE_HZ,
    Scene3D,
    ballscrew_scene,
    magnification,
    pose_samples,
    rackpinion_scene,
    recording_layout,
)
from cosim.rerun_read import (
    Transform3DData,
    list_entities,
    read_blueprint_views,
    read_boxes_3d,
    read_eye_controls_3d,
    read_labels_3d,
    read_recording,
    read_transform_3d,
)
from cosim.scenario import Scenario, load_scenario

#: The ballscrew's FRFs shortened to one 1 s chirp each; no report, no bus log.
SHORT_BALLSCREW = ["experiments.mechanics.duration_s=1", "experiments.mechanics.repeats=1",
                   "experiments.velocity_loop.duration_s=1",
                   "experiments.velocity_loop.repeats=1",
                   "output.report=false", "output.bus_log=false"]
#: The rack-and-pinion's shaker test shortened to one 1 s sweep; no report, no bus log.
SHORT_SHAKER = ["experiments.shaker.duration_s=1", "experiments.shaker.repeats=1",
                "experiments.shaker.settle_s=0.2", "output.report=false",
                "output.bus_log=false"]
#: A user's own single-axis torque-in machine (the ballscrew FMU, another machine type).
OWN_MACHINE = ['machine.type="torque_axes"', 'machine.name="my_axis"']
#: Half the field of view the camera must hold every drawn part in, degrees (rerun's
#: default vertical field of view is 55°; a view wider than high sees more across).
HALF_FOV_DEG = {"across": 30.0, "up": 26.0}


def _run(tmp_path_factory: pytest.TempPathFactory, name: str, machine: str,
         overrides: list[str]) -> tuple[Scenario, CommissioningResult]:
    sc = load_scenario(machine, overrides)
    return sc, run_commissioning(sc, tmp_path_factory.mktemp(name), progress=False)


@pytest.fixture(scope="module")
def ballscrew(tmp_path_factory: pytest.TempPathFactory
              ) -> tuple[Scenario, CommissioningResult]:
    return _run(tmp_path_factory, "ballscrew", "ballscrew", SHORT_BALLSCREW)


@pytest.fixture(scope="module")
def rackpinion(tmp_path_factory: pytest.TempPathFactory
               ) -> tuple[Scenario, CommissioningResult]:
    return _run(tmp_path_factory, "rackpinion", "rackpinion", SHORT_SHAKER)


@pytest.fixture(scope="module")
def own_machine(tmp_path_factory: pytest.TempPathFactory
                ) -> tuple[Scenario, CommissioningResult]:
    return _run(tmp_path_factory, "own", "ballscrew", SHORT_BALLSCREW + OWN_MACHINE)


def _rrd(result: CommissioningResult) -> Path:
    return result.out_dir / "recording.rrd"


def _scene(job: str, sc: Scenario) -> Scene3D:
    if job == "ballscrew":
        scene = ballscrew_scene(sc, ["/ballscrew/x"])
        assert scene is not None
        return scene
    return rackpinion_scene(["/rackpinion/x"])


def _half_float32_ulp(x: np.ndarray) -> np.ndarray:
    """Half the float32 spacing at ``x``: how far rerun's float32 storage may move it."""
    return 0.5 * np.spacing(np.abs(x).astype(np.float32)).astype(np.float64)


def _check_translation_is_signal(poses: Transform3DData, t: np.ndarray, x: np.ndarray,
                                 rate_Hz: float) -> None:
    """The poses are the signal ``(t, x)`` at ``rate_Hz`` (its first sample each period),
    translated along x only, not rotated."""
    keep = pose_samples(t, rate_Hz)
    np.testing.assert_array_equal(poses.t_ns, t[keep])
    # a 1 kHz signal without gaps: one pose per period after the first (partial) one
    assert np.all(np.diff(poses.t_ns)[1:] == round(1e9 / rate_Hz))
    shown = poses.translation_m.astype(np.float64)
    # exact up to the float32 rounding of the stored vector (< 1e-9 m below 16 mm), and
    # within 1e-9 m of the signal rounded to float32 as rerun stores it
    assert np.all(np.abs(shown[:, 0] - x[keep]) <= np.maximum(1e-9, _half_float32_ulp(x[keep])))
    assert np.max(np.abs(shown[:, 0] - x[keep].astype(np.float32))) <= 1e-9
    assert np.all(shown[:, 1:] == 0.0)
    np.testing.assert_array_equal(poses.quaternion_xyzw,
                                  np.tile(np.array([0, 0, 0, 1], dtype=np.float32), (t[keep].size, 1)))


# --------------------------------------------------------------------------- ballscrew


def test_ballscrew_scene_entities_exist_with_the_screw_of_the_plant(
        ballscrew: tuple[Scenario, CommissioningResult]) -> None:
    sc, result = ballscrew
    scene = _scene("ballscrew", sc)
    entities = list_entities(_rrd(result))
    assert set(scene.entities) == {e for e in entities if e.startswith("/ballscrew/scene/")}
    assert "Transform3D:translation" in entities["/ballscrew/scene/table"]
    for e in ("/ballscrew/scene/bed", "/ballscrew/scene/screw", "/ballscrew/scene/motor"):
        assert "Boxes3D:half_sizes" in entities[e], e
        assert "Transform3D:translation" not in entities[e], f"{e} is fixed"
    screw = read_boxes_3d(_rrd(result), "/ballscrew/scene/screw")
    # the FMU's L_screw = 0.82 m between the bearings, table position 0 at x_nut0 = 0.41 m
    np.testing.assert_allclose(2 * screw.half_sizes_m[0, 0], 0.82, rtol=1e-6)
    np.testing.assert_allclose(screw.centers_m[0, 0] - screw.half_sizes_m[0, 0], -0.41,
                               atol=1e-6)
    assert read_labels_3d(_rrd(result), "/ballscrew/scene/label") == [
        "table at its position (true scale)"]


def test_ballscrew_table_pose_is_the_recorded_table_position_at_100_hz(
        ballscrew: tuple[Scenario, CommissioningResult]) -> None:
    _, result = ballscrew
    path = _rrd(result)
    t, x = read_recording(path, "/ballscrew/x/plant/table_position")[
        "/ballscrew/x/plant/table_position"]
    poses = read_transform_3d(path, "/ballscrew/scene/table")
    assert SCENE_POSE_RATE_HZ == 100.0
    _check_translation_is_signal(poses, t, x, SCENE_POSE_RATE_HZ)
    assert poses.t_ns.size == pytest.approx(t.size / 10, abs=1)  # 100 of 1000 per second
    # the travel is seen at true scale: the 50 mm move at least, on a 0.82 m screw
    travel = float(np.ptp(poses.translation_m[:, 0]))
    assert travel >= 0.05 - 1e-5


# --------------------------------------------------------------------------- rack and pinion


def test_rackpinion_carriage_and_ram_follow_the_recorded_signals(
        rackpinion: tuple[Scenario, CommissioningResult]) -> None:
    sc, result = rackpinion
    path = _rrd(result)
    scene = _scene("rackpinion", sc)
    entities = list_entities(path)
    assert set(scene.entities) == {e for e in entities if e.startswith("/rackpinion/scene/")}
    series = read_recording(path, "/rackpinion/x/**")
    t, x = series["/rackpinion/x/plant/table_position"]
    carriage = read_transform_3d(path, "/rackpinion/scene/carriage")
    _check_translation_is_signal(carriage, t, x, SCENE_POSE_RATE_HZ)

    ram = read_transform_3d(path, "/rackpinion/scene/carriage/ram")
    t_daq, x_tool = series["/rackpinion/x/daq/x_tool"]
    t_scale, x_scale = series["/rackpinion/x/daq/x_scale"]
    np.testing.assert_array_equal(t_daq, t_scale)
    deflection = x_tool - x_scale
    keep = pose_samples(t_daq, RAM_POSE_RATE_HZ)
    # straight at the first recorded sample, then the shaker's deflection at 1 kHz
    np.testing.assert_array_equal(ram.t_ns, np.concatenate([t[:1], t_daq[keep]]))
    assert ram.t_ns.size > 900  # a 1 s sweep
    np.testing.assert_array_equal(ram.quaternion_xyzw[0], np.array([0, 0, 0, 1], dtype=np.float32))
    # hung from the carriage's underside
    np.testing.assert_allclose(ram.translation_m, np.tile([0.0, 0.0, -0.2], (ram.t_ns.size, 1)),
                               atol=1e-7)
    (label,) = read_labels_3d(path, "/rackpinion/scene/label")
    match = re.fullmatch(r"ram deflection \(tool tip − scale\) × (\d+)", label)
    assert match, label
    factor = float(match.group(1))
    peak = float(np.max(np.abs(deflection[keep])))
    assert factor == magnification(peak, RAM_DEFLECTION_SHOWN_M) and factor >= 100
    assert RAM_DEFLECTION_SHOWN_M / 5 <= factor * peak <= RAM_DEFLECTION_SHOWN_M  # visible
    # the tilt gives back the deflection: tip displacement / factor, within 1e-9 m
    q = ram.quaternion_xyzw[1:].astype(np.float64)
    assert np.all(q[:, [0, 2]] == 0.0)
    tilt = 2.0 * np.arctan2(q[:, 1], q[:, 3])
    drawn = -RAM_LENGTH_M * np.sin(tilt) / factor
    assert np.max(np.abs(drawn - deflection[keep])) <= 1e-9
    np.testing.assert_allclose(q, ram_tilt_quaternions(deflection[keep], factor, RAM_LENGTH_M),
                               atol=1e-7)
    assert np.ptp(drawn) > 0.5 * np.ptp(deflection)  # it does swing


# --------------------------------------------------------------------------- the 3D views


def _corners(half: np.ndarray, center: np.ndarray) -> np.ndarray:
    return np.array([center + np.multiply(s, half)
                     for s in itertools.product((-1.0, 1.0), repeat=3)])


def _drawn_points(path: Path, scene: Scene3D) -> np.ndarray:
    """Every corner of every drawn box, the moving ones at each logged pose (a child of a
    moving box under its parent's poses at the same index or the latest before)."""
    pts = [_corners(b.half_sizes_m[i], b.centers_m[i])
           for s in scene.static for b in [read_boxes_3d(path, s.entity)]
           for i in range(b.half_sizes_m.shape[0])]
    poses = {m.entity: read_transform_3d(path, m.entity) for m in scene.moving}

    def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        u, w = q[:3].astype(np.float64), float(q[3])
        return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)

    for m in scene.moving:
        p = poses[m.entity]
        local = _corners(p.half_size_m, p.center_m)
        parent = poses.get(m.entity.rsplit("/", 1)[0])
        for k in range(p.t_ns.size):
            world = np.array([rotate(p.quaternion_xyzw[k], c) for c in local]) \
                + p.translation_m[k]
            if parent is not None:
                j = max(0, int(np.searchsorted(parent.t_ns, p.t_ns[k], side="right")) - 1)
                world = np.array([rotate(parent.quaternion_xyzw[j], c) for c in world]) \
                    + parent.translation_m[j]
            pts.append(world)
    return np.concatenate(pts)


@pytest.mark.parametrize("job", ["ballscrew", "rackpinion"])
def test_3d_view_has_a_fixed_camera_seeing_every_part_over_the_run(
        job: str, request: pytest.FixtureRequest) -> None:
    sc, result = request.getfixturevalue(job)
    path = _rrd(result)
    scene = _scene(job, sc)
    entities = list_entities(path)
    views = [v for v in read_blueprint_views(path) if v.kind == "3D"]
    assert [v.name for v in views] == [scene.name]
    view = views[0]
    assert view.origin == scene.origin
    assert view.contents == scene.entities
    for e in view.contents:  # every entity of the view exists, and the view shows it
        assert e in entities, f"{view.name}: {e} was never logged"
        assert view.shows(e)
    (eye,) = read_eye_controls_3d(path)
    assert eye.view == view
    assert eye.position is not None and eye.look_target is not None and eye.eye_up is not None
    np.testing.assert_allclose(eye.position, scene.eye_position_m, rtol=1e-6)
    np.testing.assert_allclose(eye.look_target, scene.look_target_m, rtol=1e-6)
    np.testing.assert_allclose(eye.eye_up, (0.0, 0.0, 1.0))
    # the fixed camera holds every drawn part at every logged pose
    axis = (eye.look_target - eye.position).astype(np.float64)
    axis /= np.linalg.norm(axis)
    across = np.cross(axis, eye.eye_up.astype(np.float64))
    across /= np.linalg.norm(across)
    up = np.cross(across, axis)
    rel = _drawn_points(path, scene) - eye.position.astype(np.float64)
    depth = rel @ axis
    assert np.all(depth > 0.3), "everything is in front of the camera"
    assert np.degrees(np.max(np.arctan(np.abs(rel @ across) / depth))) < HALF_FOV_DEG["across"]
    assert np.degrees(np.max(np.arctan(np.abs(rel @ up) / depth))) < HALF_FOV_DEG["up"]


def test_an_own_single_axis_machine_gets_no_3d_view(
        own_machine: tuple[Scenario, CommissioningResult]) -> None:
    sc, result = own_machine
    assert sc.machine.type == "torque_axes" and len(sc.axes) == 1
    assert ballscrew_scene(sc, ["/my_axis/x"]) is None
    path = _rrd(result)
    views = read_blueprint_views(path)
    assert views and not [v for v in views if v.kind == "3D"]
    assert read_eye_controls_3d(path) == []
    entities = list_entities(path)
    assert "/my_axis/x/plant/table_position" in entities  # the signal is there, no scene
    assert not [e for e in entities if "/scene" in e or any("3D" in c for c in entities[e])]


@pytest.mark.parametrize(("machine", "overrides", "n_3d"), [
    ("ballscrew", [], 1), ("ballscrew", OWN_MACHINE, 0), ("xy_table", [], 0),
    ("rackpinion", [], 1)])
def test_only_the_machine_types_with_a_scene_have_a_3d_view(
        machine: str, overrides: list[str], n_3d: int) -> None:
    sc = load_scenario(machine, overrides)
    axes = [f"/{sc.machine.name}/{a.name}" for a in sc.axes]
    layout = recording_layout(sc, axes, [])
    found = [v for v in _walk(layout.blueprint) if type(v).__name__ == "Spatial3DView"]
    assert len(found) == n_3d


def _walk(node: object) -> list[object]:
    """Every container and view below a blueprint (its root container first)."""
    out: list[object] = []
    children = getattr(node, "root_container", None)
    stack = [children] if children is not None else list(getattr(node, "contents", []))
    while stack:
        n = stack.pop()
        out.append(n)
        stack.extend(getattr(n, "contents", None) or [])
    return out
