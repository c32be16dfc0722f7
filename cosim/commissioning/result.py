"""The outcome of a commissioning run: the summary and where the files are."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.commissioning.verdict import Verdict, run_passes, summary_entries


def _section_lines(s: dict[str, Any]) -> list[str]:
    """The modes, the active damping and the move of one axis's summary section."""
    lines = []

    def mode(key: str, d: dict[str, Any]) -> str:
        return f"{key}: ω_n {d['wn_rad_s']:.1f} rad/s, ζ {100 * d['zeta']:.2f} %"

    ol = s.get("open_loop", {})
    for key in ("motor_mode", "table_antiresonance"):
        if key in ol:
            lines.append(mode(f"open loop {key}", ol[key]))
    for key in ("velocity_loop", "velocity_loop_active_damping"):
        if key in s:
            lines.append(mode(key, s[key]))
    if "velocity_loop_active_damping" in s:
        lines.append(
            f"active damping attenuation: "
            f"{s['velocity_loop_active_damping']['peak_attenuation_dB']:.2f} dB"
        )
    if "move" in s:
        m = s["move"]
        lines.append(
            f"move: max following error {1e6 * m['max_following_error_m']:.1f} µm, "
            f"settling {1e3 * m['settling_time_s']:.1f} ms"
        )
    return lines


@dataclass
class CommissioningResult:
    """Summary of a run.

    Attributes
    ----------
    summary : dict
        The content of ``summary.json`` (SI units, ζ as a fraction).
    out_dir : Path
        Output folder.
    verdicts : list of Verdict
        The run's criteria, each with its limit and measured value
        (:mod:`cosim.commissioning.verdict`); ``ok`` is the conjunction of those that are
        not advisory. ``summary.json`` carries them as ``verdicts`` and ``ok``.
    artifacts : dict
        In-memory results for plots, reports and tests: FRFs, fits, the move, the recorded
        signals ``(t_ns, {entity: values})`` and the session events.
    """

    summary: dict[str, Any]
    out_dir: Path
    verdicts: list[Verdict] = field(default_factory=list)
    artifacts: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when every criterion that is not advisory passed."""
        return run_passes(self.verdicts)

    @property
    def checks(self) -> dict[str, bool]:
        """Whether each criterion passed, by criterion."""
        return {v.criterion: v.passed for v in self.verdicts}

    def write_summary(self) -> Path:
        """Write ``summary.json`` (strict JSON, atomically: NaN and ±inf as null) with
        ``"status": "complete"``, through the run folder when the CLI claimed one
        (:func:`cosim.run_folder.write_summary`)."""
        from cosim.run_folder import write_summary
        from drivers.compiled import summary_entry

        self.summary["verdicts"] = summary_entries(self.verdicts)
        self.summary["ok"] = self.ok
        self.summary["hot_path"] = summary_entry()
        return write_summary(self.out_dir, self.summary, "complete")

    def text_summary(self) -> str:
        """A few lines for the terminal (per axis on a machine of several axes)."""
        lines: list[str] = []
        s = self.summary
        axes = s.get("axes") or {}
        if len(axes) > 1:
            for name, section in axes.items():
                lines += [f"axis {name}: {line}" for line in _section_lines(section)]
        else:
            lines += _section_lines(s)
        if "bus" in s:
            b = s["bus"]
            lines.append(
                f"bus: {b['frames']} frames, load {b['load_percent']:.1f} % at {b['bitrate']} bit/s"
            )
        if "realtime_factor" in s:
            hot = s.get("hot_path", {}).get("implementation")
            how = (" (compiled hot path)" if hot == "compiled" else
                   " (Python source; cosim build-compiled runs about 2x faster)"
                   if hot == "python" else "")
            lines.append(f"real-time factor: {s['realtime_factor']:.1f}{how}")
        failed = [v.criterion for v in self.verdicts if not v.passed and not v.advisory]
        warned = [v.criterion for v in self.verdicts if not v.passed and v.advisory]
        if failed:
            lines.append("FAILED criteria: " + ", ".join(failed))
        if warned:
            lines.append("advisory criteria not met (the run still passes): "
                         + ", ".join(warned))
        return "\n".join(lines)
