"""The gains ``cosim tune`` proposes, as files a user and a real drive take.

* ``gains.toml``: a machine-file fragment (``[drive.gains]`` Kp/Ki, the acceleration
  feedback as ``[experiments.active_damping]`` ω0, the CNC's ``[experiments.move]`` Kv) to
  paste into the machine file or to give with ``--set``;
* per drive, ``<axis>.dcf``: the drive's EDS as a device configuration file (CiA 306), with
  ``ParameterValue`` on the tuned objects and ``[DeviceComissioning]`` node ID and bit rate,
  written by canopen's exporter;
* per drive, ``<axis>.cdcf``: the same writes as a concise DCF (CiA 302-3: the entry count,
  then per entry index, sub-index, size and data, little-endian), as a CANopen master's
  configuration manager downloads them at boot.

Both are written by :mod:`cosim.cnc.dcf`, as the DCFs every run writes of its drives after
bring-up (``drives/``, :mod:`cosim.cnc.bringup_outputs`).

The CNC's position gain is the CNC's own setting, not a drive object: it is in
``gains.toml`` only.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

from cosim.cnc.dcf import concise_dcf, write_concise_dcf, write_dcf
from cosim.cnc.scenario_drives import eds_path_of
from cosim.errors import OutputWriteError
from cosim.scenario import Scenario
from drivers.od import ObjectDictionary
from drivers.unit_scaling import GAIN_SUBINDEX

if TYPE_CHECKING:
    from cosim.commissioning.result import CommissioningResult
    from cosim.commissioning.tuning import AxisTuning

GAINS_TOML = "gains.toml"
#: The drive objects a proposal writes: (index, sub-index, gain name).
TUNED_OBJECTS = tuple((0x2000, GAIN_SUBINDEX[name], name) for name in ("Kp", "Ki", "acc_gain_s"))


def proposal_values(t: AxisTuning) -> dict[str, float]:
    """The tuned drive objects' values by gain name."""
    p = t.proposal
    assert p is not None
    return {"Kp": p.Kp, "Ki": p.Ki, "acc_gain_s": p.acc_gain_s}


def _dcf(eds: Path, node_id: int, bitrate: int, values: dict[str, float], dest: Path) -> None:
    """The drive's DCF with the proposal on the tuned objects (:func:`cosim.cnc.dcf.write_dcf`,
    canopen's exporter, as the bring-up's DCFs)."""
    write_dcf(eds, node_id, bitrate, {(index, sub): values[name]
                                      for index, sub, name in TUNED_OBJECTS}, dest)


def _toml_fragment(sc: Scenario, tunings: list[AxisTuning]) -> str:
    first = tunings[0]
    v = proposal_values(first)
    lines = [
        "# Gains proposed by cosim tune and confirmed in a second run (see report.md).",
        f"# Machine: {sc.machine.name}. Paste into the machine file, or pass each value with",
        "# --set (e.g. --set drive.gains.Kp=...).",
        "",
        "[drive.gains]",
        f"Kp = {v['Kp']!r}    # V/(velocity unit), was {sc.drive.gains.Kp!r}",
        f"Ki = {v['Ki']!r}    # V/(velocity unit · s), was {sc.drive.gains.Ki!r}",
    ]
    if v["acc_gain_s"] > 0.0:
        lines += ["", "[experiments.active_damping]",
                  (f"omega0_rad_s = {1.0 / v['acc_gain_s']!r}    # acceleration feedback "
                   f"1/ω0 = {v['acc_gain_s']:.6g} s, was ω0 = "
                   f"{sc.experiments.active_damping.omega0_rad_s!r}")]
    if math.isfinite(first.Kv_1_s):
        lines += ["", "[experiments.move]",
                  (f"Kv_1_s = {first.Kv_1_s!r}    # CNC position gain, 1/s, was "
                   f"{sc.experiments.move.Kv_1_s!r}")]
    for t in tunings[1:]:
        w = proposal_values(t)
        lines += ["", (f"# Axis {t.run.name}: its own proposal (the machine file holds one "
                       "set of gains for every drive; its DCF carries these):"),
                  (f"#   Kp = {w['Kp']!r}, Ki = {w['Ki']!r}, acc_gain_s = "
                   f"{w['acc_gain_s']!r}, Kv_1_s = {t.Kv_1_s!r}")]
    return "\n".join(lines) + "\n"


def write_gains_files(result: CommissioningResult, sc: Scenario,
                      tunings: list[AxisTuning]) -> dict[str, str]:
    """Write ``gains.toml`` and each drive's DCF and concise DCF into the result's folder;
    returns what was written (``{"toml": name, "<axis>": {"dcf": ..., "cdcf": ...}}``).

    Raises
    ------
    OutputWriteError
        When a file cannot be written.
    """
    out = result.out_dir
    files: dict[str, str] = {"toml": GAINS_TOML}
    try:
        (out / GAINS_TOML).write_text(_toml_fragment(sc, tunings), encoding="utf-8")
        for t in tunings:
            ax = sc.axes[t.run.index]
            eds = eds_path_of(sc, t.run.index)
            values = proposal_values(t)
            dcf = out / f"{ax.name}.dcf"
            _dcf(eds, ax.node_id, sc.bus.bitrate, values, dcf)
            od = ObjectDictionary.from_eds(eds, ax.node_id)
            entries = [(i, s, od.entry(i, s).data_type, values[name])
                       for i, s, name in TUNED_OBJECTS]
            cdcf = write_concise_dcf(entries, out / f"{ax.name}.cdcf")
            files[f"{ax.name}.dcf"] = dcf.name
            files[f"{ax.name}.cdcf"] = cdcf.name
    except OSError as err:  # the TOML fragment (the DCFs raise OutputWriteError themselves)
        raise OutputWriteError(f"the gains files in {out}: {err.strerror or err}",
                               err.errno, err.filename) from err
    return files


__all__ = ["GAINS_TOML", "TUNED_OBJECTS", "concise_dcf", "proposal_values", "write_gains_files"]
