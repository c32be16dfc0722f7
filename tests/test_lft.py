"""The paper's LFT prediction (cosim.analysis.lft): the lower LFT itself, the two-step P-PI
cascade against the independent linear model, the identification experiment against the
closed-loop FMU, and the LFT check (identify P at low gains, predict Kp 0.5 and 5
within 3 % of peak magnitude over 25–100 Hz)."""

from __future__ import annotations

from dataclasses import replace

import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose

from cosim.analysis import lft
from cosim.analysis import rackpinion_model as rm
from cosim.analysis.frf import Frf
from cosim.analysis.lft import (
    EXPERIMENT_INPUTS,
    PLANT_INPUTS,
    PREDICTION_INPUTS,
    MimoFrf,
    PlantInterface,
    cascade_controller_frf,
    closed_loop_experiment,
    excitation_gain_frf,
    from_tick_traces,
    identify_open_loop,
    lower_lft,
    plant_mimo_frf,
    predict_closed_loop,
    predict_compliance,
)
from cosim.errors import AnalysisError, CosimError
from cosim.firmware_channels import FmuFirmwareChannel
from cosim.fmu import FmuSlave
from drivers.firmware import PlantSignalNames
from drivers.firmware_api import ExcitationPoint, FirmwareGains, FirmwareMode
from drivers.preload import PreloadGains
from fmus.build import ensure_fmu

TICK_S = 125e-6
GRID = rm.DEFAULT_GRID_HZ  # 25–100 Hz, 0.1 Hz: the shaker test's band
PLANT = rm.RackPinionParameters()
#: The paper's identification gains (§3.2.1): Kp 0.05 N m s/rad, Ti 50 ms, Kv 1 (m/min)/mm.
LOW_GAINS = rm.ControllerSettings(Kp=0.05, Ti_s=0.050, Kv=rm.kv_from_m_per_min_per_mm(1.0))


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """max |a − b| over max |b|: the error "in % of peak magnitude" of the LFT check."""
    return float(np.abs(a - b).max() / np.abs(b).max())


# ====================================================================== the lower LFT


def test_zero_controller_returns_P11_exactly() -> None:
    rng = np.random.default_rng(0)
    P = rng.standard_normal((7, 5, 4)) + 1j * rng.standard_normal((7, 5, 4))
    F = lower_lft(P, np.zeros((7, 2, 3)), n_u=2, n_y=3)
    assert F.shape == (7, 2, 2)
    assert np.array_equal(F, P[:, :2, :2])


def test_scalar_textbook_unity_feedback() -> None:
    """Plant G, controller C in unity negative feedback: the generalised plant
    ``z = G·u, v = r − G·u`` is ``P = [[0, G], [1, −G]]`` and F_l(P, C) = GC/(1 + GC);
    compared with python-control's own feedback()."""
    f = np.array([0.05, 0.2, 1.0, 3.0])
    s = 2j * np.pi * f
    G = 1.0 / (s * (s + 1.0))
    C = 2.0 + 0.5 / s  # a PI
    P = np.zeros((f.size, 2, 2), dtype=complex)
    P[:, 0, 1] = G
    P[:, 1, 0] = 1.0
    P[:, 1, 1] = -G
    F = lower_lft(P, C[:, None, None], n_u=1, n_y=1)[:, 0, 0]
    assert_allclose(F, G * C / (1.0 + G * C), rtol=1e-14)
    sys = ct.feedback(ct.tf([1], [1, 1, 0]) * ct.tf([2, 0.5], [1, 0]), 1)
    assert_allclose(F, sys(s), rtol=1e-12)


def test_lft_shape_and_well_posedness_errors() -> None:
    P = np.ones((3, 3, 3), dtype=complex)
    with pytest.raises(AnalysisError, match=r"K has shape \(3, 2, 2\)"):
        lower_lft(P, np.zeros((3, 2, 2)), n_u=1, n_y=1)
    with pytest.raises(AnalysisError, match="n_u = 4"):
        lower_lft(P, np.zeros((3, 4, 1)), n_u=4, n_y=1)
    # P22 = 1, K = 1: I − P22·K = 0, no closed loop exists
    with pytest.raises(AnalysisError, match="singular at frequency index 0"):
        lower_lft(P, np.ones((1, 1)), n_u=1, n_y=1)
    with pytest.raises(CosimError):
        lower_lft(np.ones((3, 3)), np.ones((1, 1)), n_u=1, n_y=1)


# ====================================================================== prediction from P


@pytest.mark.parametrize(
    "settings",
    [
        rm.ControllerSettings(Kp=0.5),
        rm.ControllerSettings(Kp=5.0),
        rm.ControllerSettings(Kp=2.0, Ti_s=0.03, Kv=30.0, position_delay_cycles=2),
        # asymmetric slave and weights: a swapped master/slave column would show
        rm.ControllerSettings(Kp=3.0, Kp_slave=1.5, Ti_slave_s=0.02,
                              preload=PreloadGains(Kp=0.2, Ti_s=0.04, K_TM=0.7, K_TS=0.3)),
        rm.ControllerSettings(Kp=1.0, sampled=False),
    ],
)  # fmt: skip
def test_prediction_from_the_model_P_is_the_model_closed_loop(
    settings: rm.ControllerSettings,
) -> None:
    """P of the linear plant, closed by the two LFTs of predict_closed_loop, equals
    rackpinion_model.closed_loop_frf (its own partitioning) for every output."""
    P = plant_mimo_frf(PLANT, GRID, ("x_tool", "a_tool", "x_scale", "omega_m1", "omega_m2"))
    got = predict_closed_loop(P, settings)
    want = rm.closed_loop_frf(PLANT, settings, GRID)
    assert got.input_names == PREDICTION_INPUTS
    for name in ("x_tool", "a_tool", "x_scale", "omega_m1", "omega_m2"):
        a, b = got.element(name, "F_tool").H, want.output(name).H
        assert _rel(a, b) < 1e-12, name
    assert _rel(got.element("T_m1", "F_tool").H, want.output("torque1").H) < 1e-12
    c = predict_compliance(P, settings)
    assert c.input_unit == "N" and c.output_units == ("m",)
    assert np.array_equal(c.H, got.element("x_tool", "F_tool").H)


def test_continuous_prediction_equals_the_state_space_closed_loop() -> None:
    """Every column (F_tool, x_set, M_T) and output against the continuous closed loop of
    rackpinion_model.closed_loop_ss (algebraic equalisation loop solved in state space)."""
    c = rm.ControllerSettings(Kp=2.5, Kp_slave=2.0, sampled=False)
    f = np.linspace(0.5, 200.0, 400)
    P = plant_mimo_frf(PLANT, f)
    got = predict_closed_loop(P, c)
    ss = rm.closed_loop_ss(PLANT, c)
    resp = np.asarray(ss(2j * np.pi * f))  # (n_out, n_in, n_f)
    names = {"x_tool": "x_tool", "x_scale": "x_scale", "omega_m1": "omega_m1",
             "omega_m2": "omega_m2", "T_m1": "torque1", "T_m2": "torque2"}  # fmt: skip
    for ours, theirs in names.items():
        i = ss.output_labels.index(theirs)
        for j, inp in enumerate(("F_tool", "x_set", "M_T")):
            assert ss.input_labels[j] == inp
            want = resp[i, j, :]
            assert _rel(got.element(ours, inp).H, want) < 1e-9, (ours, inp)


def test_two_step_cascade_equals_one_lft_with_the_cascade_controller() -> None:
    """The paper's velocity-then-position LFTs and a single LFT with K_c on the measured
    outputs are the same closed loop (an LFT of an LFT is an LFT)."""
    c = rm.ControllerSettings(Kp=1.5, Ti_s=0.02)
    P = plant_mimo_frf(PLANT, GRID)
    two = predict_closed_loop(P, c).element("x_tool", "F_tool").H
    G = P.H
    Pa = np.concatenate([G, G[:, 1:, :]], axis=1)  # z = all outputs; y = omega1, omega2, x_scale
    one = lower_lft(Pa, cascade_controller_frf(c, GRID), n_u=2, n_y=3)[:, 0, 0]
    assert _rel(one, two) < 1e-12


def test_interface_of_drive_traces_moves_the_holds_into_P() -> None:
    """P measured from drive traces (commanded torque, encoder-difference velocity) holds
    the torque ZOH and the difference; predicting it with PlantInterface.drive_traces()
    gives the same compliance as the model P with the default interface. Using the wrong
    interface counts both holds twice (phase lag ωT/2 = 0.8° each at 35 Hz): a small but
    visible bias, 6e-4 of peak at Kp 5."""
    c = rm.ControllerSettings(Kp=5.0)
    P = plant_mimo_frf(PLANT, GRID)
    x = 2j * np.pi * GRID * TICK_S
    h = (1 - np.exp(-x)) / x
    H = P.H.copy()
    H[:, :, 1:] *= h[:, None, None]  # torque commands held over the tick
    H[:, 1:3, :] *= h[:, None, None]  # velocity actual = backward difference of the angle
    P_traces = replace(P, H=H)
    want = predict_compliance(P, c).H
    assert _rel(predict_compliance(P_traces, c, PlantInterface.drive_traces()).H, want) < 1e-12
    assert _rel(predict_compliance(P_traces, c).H, want) > 3e-4


# ====================================================================== the experiment


_TRACES = {"x_tool": "x_tool", "omega_m1": "omega_m1", "omega_m2": "omega_m2",
           "x_scale": "x_scale", "T_m1": "torque1", "T_m2": "torque2"}  # fmt: skip


def _fmu_run(c: rm.ControllerSettings, M_T_Nm: float, inp: str, lines_Hz: np.ndarray,
             period: int, n_periods: int) -> dict[str, np.ndarray]:  # fmt: skip
    """The closed-loop FMU (fast path, both drives CSV, the slave following, the preload
    PI at M_T) with the CNC's P loop on the scale latched one cycle earlier
    (docs/architecture.md "One bus cycle"). One input excited by a periodic multisine on
    ``lines_Hz``: the tool-tip force per tick (F_exc) or a torque chirp on one drive's
    torque command (excitation point TORQUE). Returns the DFT of the last period of the
    per-tick traces (end of each tick; torque: held during it) and of the excitation."""
    r = PLANT.r_pinion
    k = np.arange(period)
    ph = np.random.default_rng(3).uniform(0, 2 * np.pi, lines_Hz.size)
    amp = 50.0 if inp == "F_tool" else 2.0  # N, N m per line
    u = amp * np.sin(2 * np.pi * lines_Hz[:, None] * k * TICK_S + ph[:, None]).sum(0)
    g = FirmwareGains(Kp=c.Kp, Ki=c.Kp / c.Ti_s, Ka=1.0, Kt=1.0, torque_limit_Nm=210.0,
                      feedback_scale=1.0, encoder_counts=2**31 - 1)  # fmt: skip
    rec: dict[str, list[np.ndarray]] = {n: [] for n in _TRACES.values()}
    with FmuSlave(ensure_fmu("rackpinion")) as fmu:
        fmu.initialize({"fw1_enable": True, "fw2_enable": True, "scale_resolution": 1e-12,
                        "pl_Kp": c.preload.Kp, "pl_Ti": c.preload.Ti_s})  # fmt: skip
        chans = []
        for i in (1, 2):
            sig = PlantSignalNames(theta_m=f"theta_m{i}", omega_m=f"omega_m{i}",
                                   x_load="x_carriage", v_load="v_carriage",
                                   a_load="a_carriage", x_scale="x_scale")  # fmt: skip
            ch = FmuFirmwareChannel(fmu, f"fw{i}_", signals=sig, torque_output=f"torque{i}")
            ch.set_gains(g)
            chans.append(ch)
        fmu.set("pl_M_T", M_T_Nm)
        force = fmu.real_port([f"F_exc_{j + 1}" for j in range(8)])
        trace = {n: fmu.real_port([f"tr_{n}_{j + 1}" for j in range(8)])
                 for n in _TRACES.values()}  # fmt: skip
        x_latched = x_now = 0.0
        for cyc in range(n_periods * period // 8):
            samples = u[(8 * cyc + np.arange(8)) % period]
            chans[0].set_command(FirmwareMode.CSV,
                                 velocity_target=c.Kv * (0.0 - x_latched) / r)  # fmt: skip
            chans[1].set_command(FirmwareMode.CSV)
            if inp == "F_tool":
                force.values[:] = samples
                fmu.set_port(force)
            else:
                chans[0 if inp == "T_exc1" else 1].set_excitation(ExcitationPoint.TORQUE,
                                                                   samples)  # fmt: skip
            for ch in chans:
                ch.write_inputs()
            fmu.do_step(1_000_000)
            for ch in chans:
                ch.read_outputs()
            x_latched, x_now = x_now, chans[0].actual.x_scale_m
            if cyc >= (n_periods - 1) * period // 8:
                for n in _TRACES.values():
                    rec[n].append(fmu.get_port(trace[n]).copy())
    out = {n: np.fft.rfft(np.concatenate(v)) for n, v in rec.items()}
    out["u"] = np.fft.rfft(u)
    return out


def _fmu_closed_loop(c: rm.ControllerSettings, M_T_Nm: float, lines_Hz: np.ndarray,
                     n_periods: int) -> MimoFrf:  # fmt: skip
    """The FMU's closed-loop FRF matrix of the traces at the lines, one run per input
    (1 s periods: lines on whole hertz); from_tick_traces brings it to the model's
    conventions."""
    period = 8000
    bins = np.round(lines_Hz * period * TICK_S).astype(int)
    H = np.empty((lines_Hz.size, len(_TRACES), 3), dtype=complex)
    for j, inp in enumerate(EXPERIMENT_INPUTS):
        spec = _fmu_run(c, M_T_Nm, inp, lines_Hz, period, n_periods)
        for i, trace in enumerate(_TRACES.values()):
            H[:, i, j] = spec[trace][bins] / spec["u"][bins]
    return MimoFrf(lines_Hz, H, EXPERIMENT_INPUTS, tuple(_TRACES), ("N", "N m", "N m"),
                   ("m", "rad/s", "rad/s", "m", "N m", "N m"))  # fmt: skip


def _gross_errors(got: MimoFrf, c: rm.ControllerSettings) -> dict[tuple[str, str], float]:
    """Per element (output, input): max |FMU − model| over the element's gross scale, the
    sum of the magnitudes of the paths that superpose into it (|P_yF| + Σ |P_yu|·|T_u|;
    the element itself for torques). The velocity loop makes ω a small residual of its
    contributions (at Kp 5, ω/F is 0.5 % of them), so an error relative to the element
    alone would mostly measure that cancellation."""
    P = plant_mimo_frf(PLANT, got.f_Hz)
    model = lft.closed_loop_experiment(P, c)
    errs = {}
    for j, inp in enumerate(EXPERIMENT_INPUTS):
        tu = np.abs(model.select(outputs=["T_m1", "T_m2"]).H[:, :, j])
        for name in _TRACES:
            want = model.element(name, inp).H
            if name.startswith("T_m"):
                scale = np.abs(want)
            else:
                i = P.output_names.index(name)
                scale = np.abs(P.H[:, i, 1]) * tu[:, 0] + np.abs(P.H[:, i, 2]) * tu[:, 1]
                if inp == "F_tool":
                    scale = scale + np.abs(P.H[:, i, 0])
            err = np.abs(got.element(name, inp).H - want).max() / scale.max()
            errs[(name, inp)] = float(err)
    return errs


_LINES_HZ = np.array([22.0, 30.0, 33.0, 35.0, 36.0, 37.0, 41.0, 55.0, 70.0, 95.0])


@pytest.fixture(scope="module")
def fmu_closed_loops() -> dict[float, MimoFrf]:
    """The FMU's closed loop at Kp 0.5 and 5 (Ti 10 ms, Kv 1, M_T 10 %); 3 periods settle."""
    return {kp: from_tick_traces(_fmu_closed_loop(rm.ControllerSettings(Kp=kp), 7.0, _LINES_HZ,
                                                  n_periods=4), TICK_S)
            for kp in (0.5, 5.0)}  # fmt: skip


@pytest.mark.parametrize("kp", [0.5, 5.0])
def test_experiment_model_matches_the_closed_loop_fmu(
    kp: float, fmu_closed_loops: dict[float, MimoFrf], monkeypatch: pytest.MonkeyPatch
) -> None:
    """closed_loop_experiment (one LFT with the cascade controller and the excitation gain
    E: the chirp added to the torque command, which the equalisation controller feeds
    back) against the FMU's closed loop (M_T 10 %): 3 inputs x 6 outputs within 3e-3 of
    each element's gross scale at the lines (measured <= 1.4e-3). A model whose chirp
    bypasses the equalisation controller (E = H_zoh·I) misses the cross torques by 20 %
    and more."""
    c = rm.ControllerSettings(Kp=kp)
    got = fmu_closed_loops[kp]
    errs = _gross_errors(got, c)
    worst = max(errs, key=lambda k: errs[k])
    assert errs[worst] < 3e-3, (worst, errs[worst])

    def bypass(c: rm.ControllerSettings, f_Hz: np.ndarray,
               interface: PlantInterface | None = None) -> np.ndarray:  # fmt: skip
        x = 2j * np.pi * np.asarray(f_Hz) * TICK_S
        return ((1 - np.exp(-x)) / x)[:, None, None] * np.eye(2)

    monkeypatch.setattr(lft, "excitation_gain_frf", bypass)
    naive = _gross_errors(got, c)
    assert naive[("T_m2", "T_exc1")] > 0.1


@pytest.fixture(scope="module")
def fmu_low_gains() -> MimoFrf:
    """The FMU's low-gain identification experiment; 7 periods settle the slow modes."""
    return from_tick_traces(_fmu_closed_loop(LOW_GAINS, 7.0, _LINES_HZ, n_periods=8), TICK_S)


@pytest.mark.parametrize("kp", [0.5, 5.0])
def test_lft_check_through_the_fmu(
    kp: float, fmu_closed_loops: dict[float, MimoFrf], fmu_low_gains: MimoFrf
) -> None:
    """The LFT check on simulated experiments: P identified from the FMU's
    low-gain experiment (Kp 0.05, Ti 50 ms, Kv 1, M_T 10 %; shaker and torque chirps run
    one at a time, 7 periods settle), the loop predicted at Kp 0.5 and 5 and compared with
    the FMU's own closed loop at those gains: within 3e-3 of peak (the bound is 3 %;
    measured 1.5e-4 / 2.6e-4), and within 1e-4 of the linear model (measured 4e-5 /
    3e-5). The low-gain loop itself differs from both by ~60 %."""
    T_low = fmu_low_gains
    P = identify_open_loop(T_low, LOW_GAINS)
    c = rm.ControllerSettings(Kp=kp)
    predicted = predict_compliance(P, c).H
    direct = fmu_closed_loops[kp].element("x_tool", "F_tool").H
    assert _rel(predicted, direct) < 3e-3
    assert _rel(predicted, rm.tool_tip_compliance(PLANT, c, _LINES_HZ).H) < 1e-4
    # the low-gain loop itself is far from the target loop: the prediction does the work
    assert _rel(T_low.element("x_tool", "F_tool").H, direct) > 0.1


def test_lft_check_through_the_fmu_with_measured_torques(
    fmu_closed_loops: dict[float, MimoFrf],
) -> None:
    """The paper's own route (eq. 19): P from the FMU's traced torques instead of the
    known controller, with P's torque input the traced command (torque hold inside P).
    M_T = 0 here: a preload step excites the 0.22 Hz, 7 % pole of the low-gain loop
    (decay time 10 s), whose leakage swamps the small torque-per-force responses within a
    few periods; the linear loop does not depend on M_T without backlash. Within 3e-3 of
    peak of the FMU's closed loop at Kp 0.5 and 5 (measured 1.8e-4 / 2.8e-4); without the
    tick corrections 1.4–1.8 %."""
    iface = PlantInterface(torque_hold_in_plant=True)
    raw = _fmu_closed_loop(LOW_GAINS, 0.0, _LINES_HZ, n_periods=8)
    P = identify_open_loop(from_tick_traces(raw, TICK_S, interface=iface), None, iface)
    for kp in (0.5, 5.0):
        predicted = predict_compliance(P, rm.ControllerSettings(Kp=kp), iface).H
        direct = fmu_closed_loops[kp].element("x_tool", "F_tool").H
        assert _rel(predicted, direct) < 3e-3, kp
    # without the tick corrections the one-tick advance of the traces biases P
    biased = identify_open_loop(raw, None, iface)
    err = _rel(predict_compliance(biased, rm.ControllerSettings(Kp=5.0), iface).H,
               fmu_closed_loops[5.0].element("x_tool", "F_tool").H)  # fmt: skip
    assert err > 3e-3
    with pytest.raises(AnalysisError, match="true motor velocities"):
        from_tick_traces(raw, TICK_S, interface=PlantInterface.drive_traces())


def test_excitation_reaches_both_motors_through_the_equalisation() -> None:
    """The chirp on the master alone moves the slave's torque too (paper §3.2.2): E has
    off-diagonal terms K_MT·(−K_TM) and K_MT·K_TS; with the preload PI at zero gain (Q = 0)
    E is the torque hold on the diagonal only."""
    c = rm.ControllerSettings(Kp=1.0)
    E = excitation_gain_frf(c, np.array([35.0]))
    assert abs(E[0, 1, 0]) > 1e-3 and abs(E[0, 0, 1]) > 1e-3
    quiet = replace(c, preload=PreloadGains(Kp=0.0, Ti_s=1e9))
    E0 = excitation_gain_frf(quiet, np.array([35.0]))
    x = 2j * np.pi * 35.0 * TICK_S
    assert_allclose(np.diag(E0[0]), (1 - np.exp(-x)) / x, rtol=1e-6)
    assert E0[0, 0, 1] == 0 and E0[0, 1, 0] == 0


# ====================================================================== identification


def test_identification_recovers_P_exactly_without_noise() -> None:
    """From the low-gain experiment's FRFs, with the known controller or with the measured
    torques (the paper's eq. 19), P comes back to rounding."""
    P = plant_mimo_frf(PLANT, GRID)
    T = closed_loop_experiment(P, LOW_GAINS)
    assert T.input_names == EXPERIMENT_INPUTS
    # the shaker column is the model's own closed loop at the low gains
    direct = rm.closed_loop_frf(PLANT, LOW_GAINS, GRID)
    for name in ("x_tool", "x_scale", "omega_m1", "omega_m2"):
        assert _rel(T.element(name, "F_tool").H, direct.output(name).H) < 1e-12, name
    for est in (identify_open_loop(T, LOW_GAINS), identify_open_loop(T, None)):
        assert est.input_names == PLANT_INPUTS
        assert est.output_names == P.output_names and est.output_units == P.output_units
        for i in range(P.n_outputs):
            for j in range(P.n_inputs):
                assert _rel(est.H[:, i, j], P.H[:, i, j]) < 1e-9, (i, j)


def test_identification_with_the_wrong_controller_is_biased() -> None:
    """The known controller matters: identifying with Kp 0.5 instead of the experiment's
    0.05 misses P by far more than the noise the LFT check tolerates."""
    P = plant_mimo_frf(PLANT, GRID)
    T = closed_loop_experiment(P, LOW_GAINS)
    wrong = identify_open_loop(T, replace(LOW_GAINS, Kp=0.5))
    assert _rel(wrong.H[:, 0, 0], P.H[:, 0, 0]) > 0.05


@pytest.mark.parametrize("kp", [0.5, 5.0])
def test_lft_check_prediction_from_low_gain_identification(kp: float) -> None:
    """The LFT check. "Measured" closed-loop FRFs of the low-gain experiment
    (Kp 0.05, Ti 50 ms, Kv 1, preload PI 0.1/50 ms; M_T 10 % sets only the operating point)
    with 1 % complex noise on every element (seeded), P identified from them, the loop
    predicted at Kp 0.5 and 5 (Ti 10 ms, Kv 1) and compared with the direct model
    rackpinion_model.closed_loop_frf: within 3 % of peak magnitude over 25–100 Hz
    (measured 2.1 % / 2.3 %; noise-free: < 1e-9)."""
    P = plant_mimo_frf(PLANT, GRID)
    T = closed_loop_experiment(P, LOW_GAINS)
    rng = np.random.default_rng(1)
    noise = rng.standard_normal(T.H.shape) + 1j * rng.standard_normal(T.H.shape)
    T_noisy = replace(T, H=T.H * (1.0 + 0.01 * noise / np.sqrt(2.0)))
    target = rm.ControllerSettings(Kp=kp, Ti_s=0.010, Kv=rm.kv_from_m_per_min_per_mm(1.0))
    direct = rm.tool_tip_compliance(PLANT, target, GRID).H
    clean = predict_compliance(identify_open_loop(T, LOW_GAINS), target).H
    assert _rel(clean, direct) < 1e-9
    predicted = predict_compliance(identify_open_loop(T_noisy, LOW_GAINS), target).H
    assert _rel(predicted, direct) < 0.03
    # and the prediction is not the low-gain response itself: the gains do change it
    low = T.element("x_tool", "F_tool").H
    assert _rel(low, direct) > 0.1


# ====================================================================== container, errors


def test_mimo_from_columns_select_and_band() -> None:
    f = np.array([10.0, 20.0, 30.0])
    a = Frf(f, np.ones((3, 2)) * (1 + 1j), np.full((3, 2), 0.9), "F_tool", ("x", "v"), "N",
            ("m", "m/s"))  # fmt: skip
    b = Frf(f, np.ones((3, 2)) * 2.0, np.full((3, 2), 0.8), "T_m1", ("x", "v"), "N m",
            ("m", "m/s"))  # fmt: skip
    m = MimoFrf.from_columns([a, b])
    assert m.H.shape == (3, 2, 2) and m.input_names == ("F_tool", "T_m1")
    assert m.input_units == ("N", "N m") and m.output_units == ("m", "m/s")
    assert m.coherence is not None and m.coherence[0, 1, 1] == 0.8
    s = m.select(outputs=["v"], inputs=["T_m1", "F_tool"])
    assert s.H[0, 0, 0] == 2.0 and s.H[0, 0, 1] == 1 + 1j and s.output_units == ("m/s",)
    assert m.element("x", "T_m1").H[1] == 2.0
    assert m.band(15.0, 35.0).f_Hz.tolist() == [20.0, 30.0]
    with pytest.raises(AnalysisError, match="no input 'T_m2'"):
        m.column("T_m2")
    with pytest.raises(AnalysisError, match="another frequency grid"):
        MimoFrf.from_columns([a, Frf(f * 2, b.H, None, "T_m2", ("x", "v"))])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"H": np.ones((3, 2))}, r"expected \(3, n_out, n_in\)"),
        ({"input_names": ("a", "a")}, "duplicate input names"),
        ({"f_Hz": np.array([3.0, 2.0, 1.0])}, "strictly increasing"),
        ({"output_units": ("m",)}, "1 output_units"),
        ({"output_dofs": ((1, 9), (2, 1))}, "direction in -6..6"),
    ],
)
def test_bad_mimo_frf_is_named(kwargs: dict, message: str) -> None:
    base = {"f_Hz": np.array([1.0, 2.0, 3.0]), "H": np.ones((3, 2, 2)),
            "input_names": ("a", "b"), "output_names": ("x", "y")}  # fmt: skip
    base.update(kwargs)
    with pytest.raises(AnalysisError, match=message):
        MimoFrf(**base)


def test_prediction_rejects_incomplete_or_non_finite_P() -> None:
    P = plant_mimo_frf(PLANT, GRID)
    with pytest.raises(AnalysisError, match=r"lacks \['x_scale'\]"):
        predict_closed_loop(P.select(outputs=["x_tool", "omega_m1", "omega_m2"]),
                            rm.ControllerSettings())  # fmt: skip
    H = P.H.copy()
    H[5, 0, 1] = np.nan
    with pytest.raises(AnalysisError, match="x_tool/T_m1 is not finite at 25.5 Hz"):
        predict_compliance(replace(P, H=H), rm.ControllerSettings())
    T = closed_loop_experiment(P, LOW_GAINS)
    with pytest.raises(AnalysisError, match="closed_loop inputs are"):
        identify_open_loop(T.select(inputs=["T_exc1", "F_tool", "T_exc2"]), LOW_GAINS)
    with pytest.raises(AnalysisError, match=r"lacks \['T_m1', 'T_m2'\]"):
        identify_open_loop(T.select(outputs=["x_tool", "omega_m1", "omega_m2", "x_scale"]),
                           None)  # fmt: skip
    with pytest.raises(AnalysisError, match="r_pinion_m_per_rad = 0"):
        PlantInterface(r_pinion_m_per_rad=0.0)
