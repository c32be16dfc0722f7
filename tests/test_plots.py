"""Report figures (cosim.plots): PNG files are written, sized as asked and not blank; and what
they show, read through matplotlib's objects (axis labels, line data and styles, legends,
limit lines) for every machine's plots."""

from __future__ import annotations

import itertools
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import control as ct
import matplotlib.image as mpimg
import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from cosim import plots
from cosim.analysis.frf import Frf, frf_from_model
from cosim.analysis.modal import fit_rational
from cosim.commissioning.result import CommissioningResult
from cosim.errors import AnalysisError
from cosim.plots import (
    Level,
    Mark,
    bar_plot,
    bode_figure,
    bode_plot,
    frf_unit,
    log_ticks,
    time_figure,
    time_plot,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _read_png(path: Path) -> np.ndarray:
    assert path.read_bytes()[:8] == PNG_MAGIC
    return mpimg.imread(path)


def _colored_fraction(img: np.ndarray) -> float:
    """Share of pixels that are clearly coloured (lines), not white/grey/black text."""
    rgb = img[..., :3]
    return float(np.mean(np.ptp(rgb, axis=-1) > 0.25))


def _gm_frf(noise: float = 0.0) -> Frf:
    Jm, JL, k, c = 5.0853e-4, 2.6274e-4, 418.15, 0.0121
    Gm = ct.tf([JL, c, k], np.polymul([1, 0], [Jm * JL, c * (Jm + JL), k * (Jm + JL)]))
    f = np.linspace(10.0, 1000.0, 991)
    m = frf_from_model(Gm, f)
    rng = np.random.default_rng(0)
    H = m.H * np.exp(-2j * np.pi * f * 125e-6) * (1 + noise * rng.standard_normal(f.size))
    coh = np.clip(1.0 - 0.5 * np.exp(-((f - 200.8) / 5.0) ** 2), 0, 1)  # a dip
    return Frf(f, H, coh, "torque", ("omega_m",), "N m", ("rad/s",))


def test_bode_plot_with_fit_and_coherence(tmp_path: Path) -> None:
    frf = _gm_frf(0.01)
    fit = fit_rational(frf, (80.0, 500.0), 2, 2, integrator=True)
    out = bode_plot(tmp_path / "sub" / "gm.png", frf, {"fit": fit}, "G_m",
                    figsize_in=(6.0, 6.0), dpi=100)
    assert out == tmp_path / "sub" / "gm.png" and out.stat().st_size > 10_000
    img = _read_png(out)
    assert img.shape[:2] == (600, 600)
    # The fit is really drawn (dashed over the data: test_bode_figure_* read the lines).
    plain = _read_png(bode_plot(tmp_path / "plain.png", frf, None, "G_m",
                                figsize_in=(6.0, 6.0), dpi=100))
    assert _colored_fraction(img) > 0.005 and _colored_fraction(plain) > 0.005
    assert not np.array_equal(img, plain)
    # No coherence panel when asked: a different layout, still a valid image.
    nocoh = _read_png(bode_plot(tmp_path / "nocoh.png", frf, show_coherence=False,
                                figsize_in=(6.0, 6.0), dpi=100))
    assert not np.array_equal(nocoh, plain)


def test_bode_plot_several_and_multi_output_frfs(tmp_path: Path) -> None:
    a = _gm_frf()
    two = Frf(a.f_Hz, np.column_stack([a.H, 2 * a.H]), None, "torque", ("omega_m", "omega_L"))
    out = bode_plot(tmp_path / "two.png", [a, two], {"model": a},
                    labels=["meas", "m1", "m2"], f_range_Hz=(20.0, 800.0))
    assert _colored_fraction(_read_png(out)) > 0.005
    with pytest.raises(AnalysisError, match="2 labels for 3"):
        bode_plot(tmp_path / "x.png", [a, two], labels=["a", "b"])
    with pytest.raises(AnalysisError, match=r"\.png"):
        bode_plot(tmp_path / "x.jpg", a)
    with pytest.raises(AnalysisError, match="at least one"):
        bode_plot(tmp_path / "x.png", [])


def test_time_plot_panels(tmp_path: Path) -> None:
    t = np.linspace(0.0, 0.5, 501)
    series = {"demand": np.sin(t), "actual": np.sin(t - 0.01), "error": np.sin(t) - np.sin(
        t - 0.01)}
    out = time_plot(tmp_path / "move.png", t, series, "move",
                    panels=[["demand", "actual"], ["error"]],
                    ylabels=["position [m]", "error [m]"], figsize_in=(8.0, 4.0), dpi=100)
    img = _read_png(out)
    assert img.shape[:2] == (400, 800) and _colored_fraction(img) > 0.002
    with pytest.raises(AnalysisError, match="'oops'"):
        time_plot(tmp_path / "bad.png", t, {"oops": t[:-1]})
    with pytest.raises(AnalysisError, match="unknown series 'nope'"):
        time_plot(tmp_path / "bad.png", t, series, panels=[["nope"]])


def test_bar_plot_bus_load(tmp_path: Path) -> None:
    out = bar_plot(tmp_path / "load.png", ["1 axis", "2 axes", "3 axes"], [28.0, 56.0, 84.0],
                   "bus load at 1 Mbit/s", limit=100.0, warn=70.0)
    img = _read_png(out)
    assert out.stat().st_size > 5_000
    # The bar above the warning level is orange (≈ (1.0, 0.5, 0.05)).
    orange = (img[..., 0] > 0.9) & (np.abs(img[..., 1] - 0.5) < 0.08) & (img[..., 2] < 0.2)
    assert np.count_nonzero(orange) > 500
    with pytest.raises(AnalysisError, match="2 value"):
        bar_plot(tmp_path / "x.png", ["a"], [1.0, 2.0])
    with pytest.raises(AnalysisError, match="finite"):
        bar_plot(tmp_path / "x.png", ["a"], [float("nan")])


def test_plots_leave_no_pyplot_figures_open(tmp_path: Path) -> None:
    # Figures are built on an Agg canvas outside pyplot's registry, so a long sweep that
    # writes hundreds of plots cannot leak figures (python-control itself imports pyplot).
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    frf = _gm_frf()
    for i in range(3):
        bode_plot(tmp_path / f"b{i}.png", frf, dpi=50)
        time_plot(tmp_path / f"t{i}.png", frf.f_Hz, {"mag": np.abs(frf.H)}, dpi=50)
        bar_plot(tmp_path / f"l{i}.png", ["a"], [1.0], dpi=50)
    assert plt.get_fignums() == before
    assert len(list(tmp_path.glob("*.png"))) == 9


# ============================================================================ figure contents
# The figures are read through matplotlib's objects (labels, line data and styles, legend
# texts, limit lines), not pixels. The machines' plot calls are fed synthetic FRFs and
# signals (no commissioning run); `figures` keeps each figure instead of writing its PNG.



@pytest.fixture
def figures(monkeypatch: pytest.MonkeyPatch) -> dict[str, Figure]:
    """Figures the plot calls would write, by file name (nothing is rendered to disk)."""
    kept: dict[str, Figure] = {}

    def keep(fig: Figure, path_png: str | Path, dpi: int) -> Path:
        kept[Path(path_png).name] = fig
        return Path(path_png)

    monkeypatch.setattr(plots, "_save", keep)
    return kept


def _legend(ax: Axes) -> list[str]:
    leg = ax.get_legend()
    return [] if leg is None else [t.get_text() for t in leg.get_texts()]


def _line(ax: Axes, label: str) -> Line2D:
    (line,) = [ln for ln in ax.get_lines() if ln.get_label() == label]
    return line


def _y(line: Line2D) -> np.ndarray:
    return np.asarray(line.get_ydata(), dtype=float)


def _x(line: Line2D) -> np.ndarray:
    return np.asarray(line.get_xdata(), dtype=float)


def _hlines(ax: Axes) -> dict[str, list[float]]:
    """Horizontal lines across the axes (axhline: x from 0 to 1 in axes coordinates)."""
    out: dict[str, list[float]] = {}
    for ln in ax.get_lines():
        x, y = np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)
        if x.size == 2 and tuple(x) == (0.0, 1.0) and y[0] == y[1]:
            out.setdefault(str(ln.get_label()), []).append(float(y[0]))
    return out


def _no_overlap(fig: Figure, ax: Any) -> list[str]:
    """The visible major tick labels of an x axis; asserts that no two overlap."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    labels = [t for t in ax.get_xticklabels() if t.get_visible() and t.get_text()]
    boxes = sorted((t.get_window_extent(renderer) for t in labels), key=lambda b: b.x0)
    for a, b in itertools.pairwise(boxes):
        assert a.x1 < b.x0, "tick labels overlap"
    assert all(not t.get_text() for t in ax.get_xticklabels(minor=True))  # minor: unlabelled
    return [t.get_text() for t in labels]


def _gt_frf() -> Frf:
    Jl, k, c = 2.6274e-4, 418.15, 0.0121
    f = np.linspace(10.0, 1000.0, 991)
    m = frf_from_model(ct.tf([c, k], [Jl, c, k]), f)
    return Frf(f, m.H, np.full(f.size, 0.98), "omega_m", ("omega_L",), "rad/s", ("rad/s",))


def test_frf_unit_and_log_ticks() -> None:
    gm = _gm_frf()
    assert frf_unit(gm) == "(rad/s)/(N m)" and frf_unit(_gt_frf()) == "1"
    assert frf_unit(Frf(gm.f_Hz, gm.H, input_unit="N", output_units=("m",))) == "m/N"
    assert frf_unit(Frf(gm.f_Hz, gm.H, input_unit="N", output_units=("m/s2",))) == "(m/s²)/N"
    assert frf_unit(Frf(gm.f_Hz, gm.H, input_unit="1", output_units=("m/s",))) == "m/s"
    assert log_ticks(20.0, 1000.0) == [20.0, 30.0, 50.0, 70.0, 100.0, 200.0, 300.0, 500.0,
                                       700.0, 1000.0]
    assert log_ticks(20.0, 110.0) == [20.0, 30.0, 40.0, 50.0, 60.0, 80.0, 100.0]


def test_bode_figure_separates_units_and_tells_data_from_fit() -> None:
    gm, gt = _gm_frf(0.01), _gt_frf()
    fit_m = fit_rational(gm, (80.0, 500.0), 2, 2, integrator=True)
    fig = bode_figure([gm, gt], {"G_m fit": fit_m, "G_t model": gt}, "mechanics",
                      labels=["G_m measured", "G_t measured"], quantities=["G_m", "G_t"],
                      f_range_Hz=(20.0, 1000.0), freq_unit="rad/s",
                      freq_marks_Hz=[(200.8, "motor mode ω_n = 1261.7 rad/s (table)")])
    ax_m, ax_t, ax_ph, ax_coh = fig.axes[:4]
    # G_m and G_t have different units: one magnitude axis each, dB with their reference
    assert ax_m.get_ylabel() == "|G_m| [dB re 1 (rad/s)/(N m)]"
    assert ax_t.get_ylabel() == "|G_t| [dB re 1]"
    assert ax_ph.get_ylabel() == "phase [°]" and ax_coh.get_ylabel() == "coherence γ² [1]"
    # in rad/s as the tables, Hz on the secondary axis on top
    assert ax_coh.get_xlabel() == "angular frequency ω [rad/s]"
    (sec,) = ax_m.child_axes
    assert sec.get_xlabel() == "frequency f [Hz]"
    data, fit = _line(ax_m, "G_m measured"), _line(ax_m, "G_m fit")
    assert np.allclose(_x(data), 2 * np.pi * gm.f_Hz)
    assert np.allclose(_y(data), 20 * np.log10(np.abs(gm.H)))
    assert data.get_linestyle() == "-" and fit.get_linestyle() == "--"
    assert fit.get_zorder() > data.get_zorder()  # the fit on top, dashed: the data show through
    assert np.sum(fit.get_color()) < np.sum(np.asarray(to_rgb(data.get_color())))
    assert _line(ax_t, "G_t model").get_linestyle() == "--"
    leg = _legend(ax_m)
    assert leg[:2] == ["G_m measured", "G_m fit"]
    assert "fit band 502.7–3142 rad/s (G_m fit)" in leg  # the shaded band explained
    assert "motor mode ω_n = 1261.7 rad/s (table)" in leg
    mark = _line(ax_m, "motor mode ω_n = 1261.7 rad/s (table)")
    assert np.allclose(_x(mark), 2 * np.pi * 200.8)
    # coherence of the measured curves below, solid
    coh = _line(ax_coh, "γ² G_m measured")
    assert gm.coherence is not None and np.allclose(_y(coh), gm.coherence) and coh.get_linestyle() == "-"
    # readable log ticks on both frequency axes
    assert _no_overlap(fig, ax_coh) == ["200", "300", "500", "700", "1000", "2000", "3000",
                                        "5000"]
    assert _no_overlap(fig, sec) == ["20", "30", "50", "70", "100", "200", "300", "500", "700",
                                     "1000"]


def test_bode_figure_styles_per_curve_and_errors() -> None:
    a = _gm_frf()
    fig = bode_figure([a, a], labels=["sim", "lft"], styles=[{"color": "C0"},
                                                              {"color": "C0", "ls": "--"}])
    ax = fig.axes[0]
    assert _line(ax, "sim").get_linestyle() == "-" and _line(ax, "lft").get_linestyle() == "--"
    assert fig.axes[-1].get_xlabel() == "frequency f [Hz]"
    with pytest.raises(AnalysisError, match="1 styles for 2"):
        bode_figure([a, a], styles=[{}])
    with pytest.raises(AnalysisError, match="fit_of"):
        bode_figure(a, {"m": a}, fit_of=[3])
    with pytest.raises(AnalysisError, match="freq_unit"):
        bode_figure(a, freq_unit="kHz")  # type: ignore[arg-type]


def test_time_figure_levels_and_marks() -> None:
    t = np.linspace(0.0, 1.0, 101)
    e = 20 * np.sin(6 * t)
    fig = time_figure(t, {"error": e}, ylabels=["e [µm]"],
                      levels=[Level(5.0, "tolerance ±5 µm", symmetric=True),
                              Level(0.5, "profile end", vertical=True)],
                      marks=[Mark(0.26, 19.99, "max |e| 20.0 µm (table)")])
    ax = fig.axes[0]
    assert ax.get_xlabel() == "time t [s]" and ax.get_ylabel() == "e [µm]"
    h = _hlines(ax)  # ±5: one legend entry, two lines
    assert h.pop("tolerance ±5 µm") == [5.0] and list(h.values()) == [[-5.0]]
    assert _legend(ax) == ["error", "tolerance ±5 µm", "profile end", "max |e| 20.0 µm (table)"]
    with pytest.raises(AnalysisError, match="panel 2 of 1"):
        time_figure(t, {"error": e}, levels=[Level(1.0, "x", panel=2)])


# ---------------------------------------------------------------------------- per machine
def _mode(f_Hz: float, zeta: float = 0.02) -> dict[str, float]:
    return {"wn_rad_s": 2 * np.pi * f_Hz, "zeta": zeta, "f_Hz": f_Hz}


def test_ballscrew_plots(figures: dict[str, Figure], tmp_path: Path) -> None:
    from cosim.commissioning.torque_axes import AxisRun, _plots
    from drivers.busload import PeriodicFrame

    gm, gt = _gm_frf(0.01), _gt_frf()
    f = gm.f_Hz
    vl = frf_from_model(ct.tf([1.0], [1 / (2 * np.pi * 150) ** 2, 0.6 / (2 * np.pi * 150), 1]),
                        f)
    vl = Frf(f, vl.H, np.full(f.size, 0.99), "v_set", ("v_table",), "m/s", ("m/s",))
    t = np.linspace(0.0, 0.3, 301)
    demand = 0.01 * np.clip(t / 0.2, 0, 1)
    x = demand - 40e-6 * np.sin(np.pi * np.clip(t / 0.22, 0, 1))
    fe = demand - x
    move = {"t_s": t, "x_m": x, "demand_m": demand, "following_error_m": fe, "start_m": 0.0}
    summ: dict[str, Any] = {"open_loop": {"motor_mode": _mode(200.8), "motor_frf_antiresonance": _mode(142.0),
                          "table_antiresonance": _mode(141.0)},
            "velocity_loop": _mode(150.0),
            "move": {"profile_duration_s": 0.2, "settling_time_s": 0.03,
                     "max_following_error_m": float(np.max(np.abs(fe)))}}
    result = CommissioningResult(summary={"axes": {"x": summ}, "bus": {"bitrate": 1_000_000}},
                                 out_dir=tmp_path)
    result.artifacts.update(
        axes={"x": {"frfs": {"G_m": gm, "G_t": gt, "velocity_loop": vl},
                    "fits": {"G_m": gm, "G_t": gt, "velocity_loop": vl}, "move": move}},
        bus_frames=[PeriodicFrame("SYNC", 0, 1e-3)])
    _plots(result, [AxisRun(0, "x", "/ballscrew/x", 0.01, False)], tmp_path, 5e-6)
    mech = figures["frf_mechanics.png"]
    assert [ax.get_ylabel() for ax in mech.axes[:4]] == [
        "|G_m| [dB re 1 (rad/s)/(N m)]", "|G_t| [dB re 1]", "phase [°]", "coherence γ² [1]"]
    assert mech.axes[3].get_xlabel() == "angular frequency ω [rad/s]"
    leg = _legend(mech.axes[0])
    assert "G_m measured (H1)" in leg and "G_m fit" in leg
    assert f"motor mode ω_n = {2 * np.pi * 200.8:.1f} rad/s (table)" in leg
    assert _line(mech.axes[1], "G_t fit").get_linestyle() == "--"
    assert _line(mech.axes[1], "G_t measured (H1)").get_linestyle() == "-"
    vel = figures["frf_velocity_loop.png"]
    assert vel.axes[0].get_ylabel() == "|v_load/v_set| [dB re 1]"
    assert f"velocity loop ω_n = {2 * np.pi * 150:.1f} rad/s (table)" in _legend(vel.axes[0])
    mv = figures["move_following_error.png"]
    ax_pos, ax_fe = mv.axes
    assert ax_pos.get_ylabel() == "position x from the start [mm]"
    assert ax_fe.get_ylabel() == "following error e [µm]"
    assert ax_fe.get_xlabel() == "time t from the move start [s]"
    tol = "settling tolerance ±5 µm on |x − target| (after the profile end)"
    assert tol in _legend(ax_fe)
    assert sorted(v for vs in _hlines(ax_fe).values() for v in vs) == pytest.approx([-5.0, 5.0])
    peak = _line(ax_fe, f"max |e| = {1e6 * summ['move']['max_following_error_m']:.1f} µm (table)")
    assert abs(_y(peak)[0]) == pytest.approx(1e6 * summ["move"]["max_following_error_m"])
    assert np.max(np.abs(_y(_line(ax_fe, "following error demand − actual")))) == (
        pytest.approx(1e6 * summ["move"]["max_following_error_m"]))
    (bus,) = figures["bus_load.png"].axes
    assert bus.get_ylabel() == "bus load [%]" and bus.get_xlabel() == "cyclic frame"
    assert _legend(bus) == ["warn 80 %", "limit 100 %"]
    assert sorted(v for vs in _hlines(bus).values() for v in vs) == [80.0, 100.0]


def test_rackpinion_plots(figures: dict[str, Figure], tmp_path: Path) -> None:
    from cosim.commissioning.rackpinion import _plots

    f = np.linspace(20.0, 110.0, 361)
    wn, z, m = 2 * np.pi * 35.7, 0.03, 400.0
    s = 2j * np.pi * f
    acc = np.asarray(s**2 / (m * (s**2 + 2 * z * wn * s + wn**2)), dtype=complex)
    frf = Frf(f, acc, np.full(f.size, 0.99), "F_tool", ("a_tool",), "N", ("m/s2",))
    torques = np.column_stack([np.full(3000, 1.5), np.full(3000, -1.4)])
    result = CommissioningResult(summary={
        "modes": [{"f_Hz": 35.7, "zeta": 0.03}],
        "preload": {"torque_master_Nm": 1.5, "torque_slave_Nm": -1.4}}, out_dir=tmp_path)
    result.artifacts.update(frf=frf, fit=frf, torques=torques)
    _plots(result, tmp_path, 2.0)
    bode = figures["frf_tool_tip.png"]
    assert bode.axes[0].get_ylabel() == "|a_tool/F_tool| [dB re 1 (m/s²)/N]"
    assert bode.axes[-1].get_xlabel() == "frequency f [Hz]"
    assert "fitted mode 1: f = 35.700 Hz, ζ = 3.000 % (table)" in _legend(bode.axes[0])
    assert _line(bode.axes[0], "modal fit").get_linestyle() == "--"
    pre = figures["preload_torques.png"]
    (ax,) = pre.axes
    assert ax.get_ylabel() == "motor torque M [N m]"
    assert ax.get_xlabel() == "time t from the start of the position hold [s]"
    h = _hlines(ax)
    assert h["master static torque +1.500 N m (table: mean before the shaker)"] == [1.5]
    assert h["slave static torque -1.400 N m (table: mean before the shaker)"] == [-1.4]
    assert "shaker starts" in _legend(ax)


def test_pressbrake_plots(figures: dict[str, Figure], tmp_path: Path) -> None:
    from cosim.commissioning.pressbrake import RECORD, BendTargets, HydraulicFrf, _plots

    n = 400
    t = np.arange(n) * 1e-3
    bump = np.exp(-(((t - 0.2) / 0.05) ** 2))
    rec = {k: np.zeros(n) for k in RECORD}
    rec["y1"], rec["y2"] = 0.2 * bump, 0.2 * bump + 50e-6 * bump
    rec["F_bend1"], rec["F_bend2"] = 266.6e3 * bump, 291.7e3 * bump
    rec["hy1_force"] = rec["F_bend1"] - 11.8e3  # the cylinder force: less the ram weight
    rec["hy2_force"] = rec["F_bend2"] - 11.8e3
    rec["p_supply"] = np.full(n, 210e5)
    tg = BendTargets(0.2 * bump, 0.2 * bump, 10, 300, 399)
    f = np.arange(40.0, 140.0 + 1e-9, 4.0)
    wn = 2 * np.pi * 82.5
    h = frf_from_model(ct.tf([wn**2 * 0.05], [1, 2 * 0.2 * wn, wn**2]), f)
    frf = Frf(f, h.H, np.full(f.size, 0.97), "x_v1", ("v_1",), "1", ("m/s",))
    fit = fit_rational(frf, (40.0, 140.0), 0, 2, fit_delay=False)
    summary: dict[str, Any] = {"bend": {"bend_force_max_N": [266.6e3, 291.7e3], "parallelism_max_m": 50e-6},
               "hydraulic": {"position_m": 0.1286, "wn_measured_Hz": 82.5,
                             "wn_formula_Hz": 84.2}}
    result = CommissioningResult(summary=summary, out_dir=tmp_path)
    result.artifacts.update(record=rec, targets=tg, deviation=np.zeros(n - 1),
                            hydraulic_frf=HydraulicFrf(frf, fit, 82.5, 0.1286, 0.97))
    recorded = -50e-6 * bump  # the recorded deviation: its peak is the table's
    _plots(result, tmp_path, 1e-3, 210e5, recorded)
    bend = figures["bend_cycle.png"]
    ax_y, ax_p, ax_f, ax_par = bend.axes
    assert ax_y.get_ylabel() == "ram position y (down) [mm]"
    assert ax_p.get_ylabel() == "pressure p (gauge) [bar]"
    assert ax_f.get_ylabel() == "force F [kN]"
    assert ax_par.get_ylabel() == "parallelism deviation [µm]"
    assert ax_par.get_xlabel() == "time t from the start of the bending cycle [s]"
    # the table's quantity (the sheet's bending force) with its peaks, the table's values
    for i, side in ((0, "Y1"), (1, "Y2")):
        line = _line(ax_f, f"sheet bending force at {side}")
        assert np.max(_y(line)) == pytest.approx(summary["bend"]["bend_force_max_N"][i]
                                                          * 1e-3)
        peak = _line(ax_f, f"max bending force {side} "
                           f"{summary['bend']['bend_force_max_N'][i] * 1e-3:.1f} kN (table)")
        assert _y(peak)[0] == pytest.approx(np.max(_y(line)))
        cyl = _line(ax_f, f"cylinder force of {side} pA·A_A − pB·A_B (axis firmware)")
        assert cyl.get_linestyle() == "--"
    # the 1 mm deviation limit, both signs, in the legend
    lim = "deviation limit ±1000 µm (CNC quick stop)"
    assert lim in _legend(ax_par)
    assert sorted(v for vs in _hlines(ax_par).values() for v in vs) == [-1000.0, 1000.0]
    assert "max |parallelism deviation| 50.0 µm (table)" in _legend(ax_par)
    watch = _line(ax_par, "(y2 − y1) − (d2 − d1), TPDO positions, as the CNC watches it")
    assert np.nanmax(np.abs(_y(watch))) == pytest.approx(1e6 * summary["bend"]["parallelism_max_m"])
    assert _line(ax_par, "the same from the plant positions").get_linestyle() == "--"
    assert "supply tolerance ±10 % of p_s" in _legend(ax_p)
    # the FRF behind ω_h, with the fit and the table's frequencies
    hyd = figures["frf_hydraulic.png"]
    assert hyd.axes[0].get_ylabel() == "|v_1/x_v1| [dB re 1 m/s]"
    assert hyd.axes[-1].get_ylabel() == "coherence γ² [1]"
    assert hyd.axes[-1].get_xlabel() == "frequency f [Hz]"
    leg = _legend(hyd.axes[0])
    assert leg[:2] == ["measured H1 (plant FMU, excited lines)", "two-pole rational fit"]
    assert "ω_h measured: f = 82.50 Hz (table)" in leg
    assert "ω_h formula: f = 84.20 Hz (table)" in leg
    assert _line(hyd.axes[0], "two-pole rational fit").get_linestyle() == "--"


def test_sweep_overlay_tells_lft_from_simulated(figures: dict[str, Figure],
                                                tmp_path: Path) -> None:
    from cosim.sweep import _plot

    a = _gm_frf()
    frfs = []
    for kp in (0.5, 1.0):
        frfs.append({"point": {"Kp": kp}, "f_Hz": a.f_Hz, "compliance": kp * a.H,
                     "coherence": a.coherence, "source": "simulated"})
        frfs.append({"point": {"Kp": kp}, "f_Hz": a.f_Hz, "compliance": kp * a.H * 1.01,
                     "source": "lft"})
    _plot(SimpleNamespace(frfs=frfs), tmp_path)  # type: ignore[arg-type]
    fig = figures["frf_overlay.png"]
    ax = fig.axes[0]
    assert ax.get_ylabel() == "|X/F| [dB re 1 m/N]"
    assert _legend(ax) == ["Kp 0.5 simulated (H1)", "Kp 0.5 LFT prediction",
                           "Kp 1 simulated (H1)", "Kp 1 LFT prediction"]
    sim, lft = _line(ax, "Kp 0.5 simulated (H1)"), _line(ax, "Kp 0.5 LFT prediction")
    assert sim.get_linestyle() == "-" and lft.get_linestyle() == "--"
    # one colour per point (the LFT row a darker shade of it), the line style per source
    assert lft.get_color() == plots.darker(sim.get_color())
    assert sim.get_color() != _line(ax, "Kp 1 simulated (H1)").get_color()
    assert lft.get_zorder() > sim.get_zorder()
    assert fig.axes[-1].get_ylabel() == "coherence γ² [1]"
