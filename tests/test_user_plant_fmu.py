"""The user plant FMUs of tests/user_plant_fmu.py (a foreign exporter), checked on their own.

Tolerances, and why:

* against the exact linear solution (matrix exponential, zero-order hold, per communication
  step): max error / max |signal| <= 1e-6 per output and for the twist.  RK4 at <= 10 us on a
  1554 rad/s mode has a local error ~(w h)^5 / 120 ~ 1e-11, so the observed error is ~1e-9;
  1e-6 is the bound, comfortably above it;
* free-free mode frequency sqrt(k (1/J_m + 1/J_L)): within 0.5 % from the simulated twist, both
  by a non-parametric FFT peak (zero-padded, resolution ~0.25 %, which sees the damped
  frequency, 0.03 % below the undamped one for zeta = 0.023) and by an AR(2) fit of the sampled
  free vibration (exact for a sampled damped sinusoid); the damping ratio of the fit within 1 %;
* XY table: the axes are independent, so the unexcited axis stays exactly at 0.0.
"""

from __future__ import annotations

import math
import zipfile
from types import SimpleNamespace

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.simulation import instantiate_fmu
from fmpy.validation import validate_fmu
from scipy.linalg import expm
from user_plant_fmu import (
    SINGLE_AXIS_MODEL_IDENTIFIER,
    SINGLE_AXIS_PARAMETERS,
    X_AXIS_PARAMETERS,
    XY_MODEL_IDENTIFIER,
    XY_PARAMETERS,
    Y_AXIS_PARAMETERS,
    CompilerNotFoundError,
    build_user_fmu,
    free_free_frequency,
    make_bad_fmus,
    state_space,
    value_references,
    variable_names,
)

TS = 125e-6  # the drive's current-loop period: the usual communication step
OUTPUTS = ("motor.phi", "motor.w", "table.s", "table.v", "table.a")
AXIS_NAMES = ("motor.tau", "table.F", *OUTPUTS, *SINGLE_AXIS_PARAMETERS)


@pytest.fixture(scope="session")
def user_fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("user_plant")
    try:
        single = build_user_fmu(out)
        xy = build_user_fmu(out, two_axis=True)
    except CompilerNotFoundError as exc:
        pytest.skip(str(exc))
    bad = make_bad_fmus(out / "bad")
    return SimpleNamespace(
        single=single,
        xy=xy,
        bad=bad,
        single_dir=extract(str(single), str(out / "single_unzipped")),
        xy_dir=extract(str(xy), str(out / "xy_unzipped")),
    )


class Plant:
    """A started FMU2Slave with access by variable name (time, steps and inputs by the caller)."""

    def __init__(self, unzipdir, start_values: dict[str, float] | None = None):
        self.md = read_model_description(unzipdir)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = instantiate_fmu(unzipdir, self.md)
        self.fmu.setupExperiment(startTime=0.0)
        for name, value in (start_values or {}).items():
            self.fmu.setReal([self.vr[name]], [value])
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.t = 0.0

    def set(self, **values: float) -> None:
        self.fmu.setReal([self.vr[n] for n in values], list(values.values()))

    def set_names(self, values: dict[str, float]) -> None:
        self.fmu.setReal([self.vr[n] for n in values], list(values.values()))

    def get(self, names) -> np.ndarray:
        return np.array(self.fmu.getReal([self.vr[n] for n in names]))

    def step(self, h: float) -> None:
        self.fmu.doStep(self.t, h)
        self.t += h

    def sub_steps(self) -> int:
        return self.fmu.getInteger([self.vr["solver.nSubSteps"]])[0]

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def exact_response(parameters, steps, inputs):
    """Outputs (motor.phi, motor.w, table.s, table.v, table.a) at the end of each step of the
    exact linear model with the inputs (tau, F) held over each step (zero-order hold)."""
    a, b, c, d = state_space(parameters)
    discretized = {}
    x = np.zeros(4)
    ys = []
    for h, u in zip(steps, inputs):
        if h not in discretized:
            m = np.zeros((6, 6))
            m[:4, :4], m[:4, 4:] = a * h, b * h
            e = expm(m)
            discretized[h] = (e[:4, :4], e[:4, 4:])
        ad, bd = discretized[h]
        x = ad @ x + bd @ u
        ys.append(c @ x + d @ u)
    return np.array(ys)


def twist(y, parameters):
    """motor.phi - phi_L from outputs (..., motor.phi, ., table.s, ...)."""
    return y[:, 0] - y[:, 2] * 2.0 * math.pi / parameters["lead"]


def free_vibration_twist(unzipdir, prefix="", steps=800, parameters=None):
    """Twist after a one-step torque pulse of 1 N.m on axis `prefix`, sampled every TS."""
    plant = Plant(unzipdir, parameters)
    names = [prefix + n for n in OUTPUTS]
    plant.set_names({prefix + "motor.tau": 1.0})
    plant.step(TS)
    plant.set_names({prefix + "motor.tau": 0.0})
    ys = []
    for _ in range(steps):
        plant.step(TS)
        ys.append(plant.get(names))
    plant.close()
    return np.array(ys)


def ar2_mode(x, dt):
    """Undamped frequency and damping ratio of the AR(2) model fitted to a sampled free
    vibration x (exact for a sampled damped sinusoid)."""
    lhs = np.column_stack([x[1:-1], x[:-2]])
    a1, a2 = np.linalg.lstsq(lhs, x[2:], rcond=None)[0]
    z = np.roots([1.0, -a1, -a2])[0]
    s = np.log(z) / dt  # continuous pole -sigma + i w_d
    wn = abs(s)
    return wn, -s.real / wn


def fft_peak(x, dt, pad=16):
    n = len(x)
    spectrum = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(n), pad * n))
    return 2.0 * math.pi * np.fft.rfftfreq(pad * n, dt)[np.argmax(spectrum)]


def expected_damping_ratio(p):
    j_eq = p["J_motor"] * p["J_load"] / (p["J_motor"] + p["J_load"])
    return p["d_shaft"] / (2.0 * math.sqrt(p["k_shaft"] * j_eq))


# ------------------------------------------------------------------------------------------
# modelDescription
# ------------------------------------------------------------------------------------------


def test_both_fmus_validate_without_problems(user_fmus):
    assert validate_fmu(str(user_fmus.single)) == []
    assert validate_fmu(str(user_fmus.xy)) == []


def test_model_descriptions_have_the_modelica_style_variables(user_fmus):
    for path, two_axis, identifier, defaults in (
        (user_fmus.single, False, SINGLE_AXIS_MODEL_IDENTIFIER, SINGLE_AXIS_PARAMETERS),
        (user_fmus.xy, True, XY_MODEL_IDENTIFIER, XY_PARAMETERS),
    ):
        md = read_model_description(str(path))
        assert md.fmiVersion == "2.0"
        assert md.modelExchange is None
        assert md.coSimulation.modelIdentifier == identifier
        assert md.coSimulation.canHandleVariableCommunicationStepSize
        variables = {v.name: v for v in md.modelVariables}
        assert list(variables) == variable_names(two_axis)
        assert {n: v.valueReference for n, v in variables.items()} == value_references(two_axis)
        prefixes = ("x.", "y.") if two_axis else ("",)
        expected = {
            "motor.tau": ("input", "N.m"),
            "table.F": ("input", "N"),
            "motor.phi": ("output", "rad"),
            "motor.w": ("output", "rad/s"),
            "table.s": ("output", "m"),
            "table.v": ("output", "m/s"),
            "table.a": ("output", "m/s2"),
            "J_motor": ("parameter", "kg.m2"),
            "J_load": ("parameter", "kg.m2"),
            "k_shaft": ("parameter", "N.m/rad"),
            "d_shaft": ("parameter", "N.m.s/rad"),
            "b_motor": ("parameter", "N.m.s/rad"),
            "b_load": ("parameter", "N.m.s/rad"),
            "lead": ("parameter", "m"),
        }
        for prefix in prefixes:
            for name, (causality, unit) in expected.items():
                v = variables[prefix + name]
                assert (v.causality, v.unit) == (causality, unit), v.name
                assert v.description
        assert {n: float(variables[n].start) for n in defaults} == defaults
        # none of the project's own variable names
        assert not any(n.split(".")[-1] in {"T_m", "theta_m", "omega_m", "x_t"} for n in variables)


def test_default_parameters(user_fmus):
    assert SINGLE_AXIS_PARAMETERS == {
        "J_motor": 5.0853e-4,
        "J_load": 2.6274e-4,
        "k_shaft": 418.15,
        "d_shaft": 0.0121,
        "b_motor": 0.0,
        "b_load": 0.0,
        "lead": 0.020,
    }
    assert X_AXIS_PARAMETERS == SINGLE_AXIS_PARAMETERS
    assert Y_AXIS_PARAMETERS == dict(SINGLE_AXIS_PARAMETERS, J_load=1.8e-4)
    assert free_free_frequency() == pytest.approx(1553.6, abs=0.05)
    # the C defaults agree with the modelDescription start values (both FMUs)
    for unzipdir, defaults in (
        (user_fmus.single_dir, SINGLE_AXIS_PARAMETERS),
        (user_fmus.xy_dir, XY_PARAMETERS),
    ):
        plant = Plant(unzipdir)
        assert dict(zip(defaults, plant.get(list(defaults)))) == defaults
        plant.close()


# ------------------------------------------------------------------------------------------
# simulation against the exact solution
# ------------------------------------------------------------------------------------------


def test_single_axis_matches_the_exact_linear_solution(user_fmus):
    # mostly 125 us steps, sometimes 1 ms; torque step at 0.25 ms, force step at 20 ms
    steps = [TS] * 40 + [1e-3] * 5 + [TS] * 120 + [1e-3] * 10 + [TS] * 80
    plant = Plant(user_fmus.single_dir)
    inputs, ys, sub_steps = [], [], []
    for h in steps:
        u = (1.0 if plant.t > 2 * TS * 0.999 else 0.0, 50.0 if plant.t > 0.02 else 0.0)
        plant.set(**{"motor.tau": u[0], "table.F": u[1]})
        plant.step(h)
        inputs.append(np.array(u))
        ys.append(plant.get(OUTPUTS))
        sub_steps.append(plant.sub_steps())
    time = plant.get(["time"])[0]
    plant.close()

    assert time == pytest.approx(sum(steps), abs=1e-15)
    assert set(zip(steps, sub_steps)) == {(TS, 13), (1e-3, 100)}  # ceil(h / 10 us)
    ys = np.array(ys)
    exact = exact_response(SINGLE_AXIS_PARAMETERS, steps, inputs)
    signals = {name: (ys[:, i], exact[:, i]) for i, name in enumerate(OUTPUTS)}
    signals["twist"] = (twist(ys, SINGLE_AXIS_PARAMETERS), twist(exact, SINGLE_AXIS_PARAMETERS))
    errors = {n: np.max(np.abs(s - e)) / np.max(np.abs(e)) for n, (s, e) in signals.items()}
    print("relative errors against expm:", {n: f"{e:.1e}" for n, e in errors.items()})
    assert max(errors.values()) < 1e-6, errors
    # the response really is what it should be: the table moves, the shaft twists
    assert exact[-1, 2] > 1e-4 and np.max(np.abs(signals["twist"][1])) > 1e-4


def test_single_axis_free_free_mode(user_fmus):
    p = SINGLE_AXIS_PARAMETERS
    x = twist(free_vibration_twist(user_fmus.single_dir), p)
    wn, zeta = ar2_mode(x, TS)
    peak = fft_peak(x, TS)
    expected = free_free_frequency(p)
    print(f"w_expected {expected:.3f}, AR(2) {wn:.3f} (zeta {zeta:.5f}), FFT peak {peak:.1f} rad/s")
    assert wn == pytest.approx(expected, rel=5e-3)
    assert peak == pytest.approx(expected, rel=5e-3)
    assert zeta == pytest.approx(expected_damping_ratio(p), rel=1e-2)


def test_parameters_set_before_initialization_take_effect(user_fmus):
    p = dict(SINGLE_AXIS_PARAMETERS, k_shaft=4 * SINGLE_AXIS_PARAMETERS["k_shaft"], d_shaft=0.0)
    x = twist(free_vibration_twist(user_fmus.single_dir, steps=400, parameters=p), p)
    wn, zeta = ar2_mode(x, TS)
    assert wn == pytest.approx(2 * free_free_frequency(), rel=5e-3)
    assert abs(zeta) < 1e-4


# ------------------------------------------------------------------------------------------
# XY table
# ------------------------------------------------------------------------------------------


def test_xy_torque_on_x_leaves_y_at_rest_and_x_is_the_single_axis(user_fmus):
    single, xy = Plant(user_fmus.single_dir), Plant(user_fmus.xy_dir)
    x_names = [f"x.{n}" for n in OUTPUTS]
    y_names = [f"y.{n}" for n in OUTPUTS]
    for k in range(200):
        h = 1e-3 if k % 50 == 49 else TS
        single.set(**{"motor.tau": 1.0, "table.F": 20.0})
        xy.set_names({"x.motor.tau": 1.0, "x.table.F": 20.0})
        single.step(h)
        xy.step(h)
        assert np.all(xy.get(y_names) == 0.0)
        np.testing.assert_allclose(xy.get(x_names), single.get(OUTPUTS), rtol=1e-13, atol=0)
    assert xy.get(["x.table.s"])[0] > 1e-4
    single.close()
    xy.close()


def test_xy_each_axis_has_its_own_mode(user_fmus):
    for prefix, p in (("x.", X_AXIS_PARAMETERS), ("y.", Y_AXIS_PARAMETERS)):
        y = free_vibration_twist(user_fmus.xy_dir, prefix=prefix, steps=400)
        wn, _ = ar2_mode(twist(y, p), TS)
        assert wn == pytest.approx(free_free_frequency(p), rel=5e-3), prefix
    # the lighter Y table has the higher mode
    assert free_free_frequency(Y_AXIS_PARAMETERS) > 1.1 * free_free_frequency(X_AXIS_PARAMETERS)
    # and the other axis did not move (checked once more with a pulse on Y)
    plant = Plant(user_fmus.xy_dir)
    plant.set_names({"y.motor.tau": 1.0})
    for _ in range(50):
        plant.step(TS)
    assert np.all(plant.get([f"x.{n}" for n in OUTPUTS]) == 0.0)
    assert plant.get(["y.motor.phi"])[0] > 0.0
    plant.close()


# ------------------------------------------------------------------------------------------
# the FMI glue
# ------------------------------------------------------------------------------------------


def test_any_step_size_is_split_into_equal_sub_steps_of_at_most_10_us(user_fmus):
    plant = Plant(user_fmus.single_dir)
    for h, n in (
        (1e-5, 1),
        (3e-6, 1),
        (1e-4, 10),
        (TS, 13),
        (2.5e-4, 25),
        (1e-3, 100),
        (1.234e-3, 124),
        (0.1, 10000),
    ):
        plant.step(h)
        assert plant.sub_steps() == n, h
    plant.close()


def test_glue_refuses_what_it_must(user_fmus):
    md = read_model_description(user_fmus.single_dir)
    with pytest.raises(Exception, match="instantiate"):
        FMU2Slave(
            guid="{wrong}",
            unzipDirectory=user_fmus.single_dir,
            modelIdentifier=md.coSimulation.modelIdentifier,
        ).instantiate()
    plant = Plant(user_fmus.single_dir)
    with pytest.raises(FMICallException):  # fixed parameter after initialization
        plant.set(J_load=1e-3)
    with pytest.raises(FMICallException):  # outputs cannot be set
        plant.set(**{"table.s": 1.0})
    with pytest.raises(FMICallException):  # a communication point that is not the FMU time
        plant.fmu.doStep(1.0, TS)
    with pytest.raises(FMICallException):
        plant.fmu.doStep(0.0, -TS)
    plant.step(TS)  # still usable
    plant.close()

    fmu = instantiate_fmu(user_fmus.single_dir, md)  # a parameter out of range
    fmu.setupExperiment(startTime=0.0)
    fmu.setReal([value_references()["J_load"]], [-1.0])
    fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        fmu.exitInitializationMode()
    fmu.freeInstance()


def test_fmu_state_get_set_and_serialize(user_fmus):
    plant = Plant(user_fmus.single_dir)
    plant.set(**{"motor.tau": 1.0})
    for _ in range(10):
        plant.step(TS)
    state = plant.fmu.getFMUstate()
    t0 = plant.t
    blob = plant.fmu.serializeFMUstate(state)
    for _ in range(10):
        plant.step(TS)
    after = plant.get(OUTPUTS)
    plant.fmu.setFMUstate(state)
    plant.t = t0
    for _ in range(10):
        plant.step(TS)
    np.testing.assert_array_equal(plant.get(OUTPUTS), after)
    restored = plant.fmu.deSerializeFMUstate(blob)
    plant.fmu.setFMUstate(restored)
    plant.t = t0
    for _ in range(10):
        plant.step(TS)
    np.testing.assert_array_equal(plant.get(OUTPUTS), after)
    plant.fmu.freeFMUstate(state)
    plant.fmu.freeFMUstate(restored)
    plant.fmu.reset()  # back to the start values
    plant.fmu.setupExperiment(startTime=0.0)
    plant.fmu.enterInitializationMode()
    plant.fmu.exitInitializationMode()
    assert np.all(plant.get(OUTPUTS) == 0.0)
    plant.close()


# ------------------------------------------------------------------------------------------
# FMUs a loader must refuse
# ------------------------------------------------------------------------------------------


def test_bad_fmus(user_fmus):
    bad = user_fmus.bad
    assert set(bad) == {"fmi1", "fmi3", "me_only", "not_a_zip", "no_model_description"}
    assert all(p.is_file() and p.suffix == ".fmu" for p in bad.values())

    md = read_model_description(str(bad["fmi1"]), validate=True)  # valid FMI 1.0 CS
    assert md.fmiVersion == "1.0" and md.coSimulation is not None

    md = read_model_description(str(bad["fmi3"]), validate=True)  # valid FMI 3.0 CS
    assert md.fmiVersion == "3.0" and md.coSimulation is not None

    assert validate_fmu(str(bad["me_only"])) == []  # valid FMI 2.0, but ME only
    md = read_model_description(str(bad["me_only"]))
    assert md.fmiVersion == "2.0" and md.coSimulation is None and md.modelExchange is not None

    assert not zipfile.is_zipfile(bad["not_a_zip"])
    with pytest.raises(zipfile.BadZipFile):
        read_model_description(str(bad["not_a_zip"]))

    assert zipfile.is_zipfile(bad["no_model_description"])
    assert "modelDescription.xml" not in zipfile.ZipFile(bad["no_model_description"]).namelist()
    with pytest.raises(KeyError):
        read_model_description(str(bad["no_model_description"]))

    for kind in ("fmi1", "fmi3", "me_only"):  # none carries a binary
        assert not any(n.startswith("binaries/") for n in zipfile.ZipFile(bad[kind]).namelist())


def test_fmu_contents(user_fmus):
    for path, identifier in (
        (user_fmus.single, SINGLE_AXIS_MODEL_IDENTIFIER),
        (user_fmus.xy, XY_MODEL_IDENTIFIER),
    ):
        names = set(zipfile.ZipFile(path).namelist())
        assert {
            "modelDescription.xml",
            f"binaries/linux64/{identifier}.so",
            "sources/two_inertia.c",
            "sources/config.h",
        } <= names
        assert path.name == f"{identifier}.fmu"
        # built without compiler warnings (they would be kept in documentation/)
        assert "documentation/build-warnings.txt" not in names
