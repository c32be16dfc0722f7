"""The files a run writes about its drives as brought up: the DBC of its bus trace and each
drive's device configuration file.

:class:`BringUpOutputs` is handed to the :class:`~cosim.cnc.controller.CncController` of
``cosim run`` and ``cosim cnc``, which calls it around every bring-up:

* **the trace's DBC**: beside the bus trace (``bus.log``), ``bus.dbc``
  (:func:`cosim.cnc.dbc.build_database` of every drive's effective configuration, scaled
  with the units each drive reported at bring-up). It decodes every frame of the trace:
  the RPDO of every mode of the run, the TPDOs, NMT, SYNC, EMCY, heartbeats, SDO. Since
  every mode of the run has its own RPDO (:mod:`cosim.cnc.drive_config`), a mode switch
  changes no frame layout. Only a drive with too few RPDOs for the modes of its run is
  re-mapped by a later full bring-up; then the trace goes on in a new file per mapping
  phase, ``bus.phase2.log`` with its ``bus.phase2.dbc`` (and so on), each decoded by its
  own DBC (a multiplexed DBC cannot tell the phases apart: an RPDO carries no field that
  says which mapping it has).
* **each drive's DCF**: ``drives/<axis>.dcf`` (CiA 306: the drive's EDS with a
  ``ParameterValue`` on every object the bring-up wrote, as the drive read it back, and
  ``[DeviceComissioning]`` node ID and bit rate) and ``drives/<axis>.cdcf`` (CiA 302-3: the
  bring-up's SDO downloads in their order, as a configuration manager downloads them), after
  every full bring-up (``<axis>_node<N>`` where two drives share an axis name).
  ``cosim cnc --dcf`` brings a drive up from such a file (:attr:`DriveConfig.dcf
  <cosim.cnc.drive_config.DriveConfig.dcf>`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from cosim.cnc.bringup import BringUpReport, final_values
from cosim.cnc.dcf import write_concise_dcf, write_dcf
from cosim.cnc.drive_config import DriveConfig
from cosim.errors import CosimError, OutputWriteError
from drivers.od import ObjectDictionary

if TYPE_CHECKING:
    from cosim.scenario import Scenario

#: The folder of the drives' DCFs in a run's output folder.
DRIVES_DIR = "drives"


class Trace(Protocol):
    """What :class:`BringUpOutputs` needs of the run's bus trace
    (:class:`cosim.observers.BusTrace`)."""

    log_path: Path | None

    def drain(self) -> None: ...

    def on_start(self, master: None) -> None: ...

    def on_stop(self, master: None, error: BaseException | None) -> None: ...


@dataclass(frozen=True)
class TracePhase:
    """One file of the bus trace and the DBC that decodes it.

    Attributes
    ----------
    trace : Path
        The trace file (``bus.log``, then ``bus.phase2.log``, ...).
    dbc : Path
        Its DBC (``bus.dbc``, ``bus.phase2.dbc``, ...).
    """

    trace: Path
    dbc: Path


def dbc_path(trace: Path) -> Path:
    """The DBC beside a trace file: ``bus.log`` -> ``bus.dbc``."""
    return trace.with_suffix(".dbc")


def phase_path(trace: Path, phase: int) -> Path:
    """The trace file of mapping phase ``phase`` (2, 3, ...): ``bus.log`` ->
    ``bus.phase2.log``."""
    return trace.with_name(f"{trace.stem}.phase{phase}{trace.suffix}")


def dcf_names(scenario: Scenario) -> dict[int, str]:
    """The file stem of each drive's DCF by node ID: its axis name, or
    ``<axis>_node<N>`` where two drives share one (a master and its slave)."""
    names = [ax.name for ax in scenario.axes]
    return {ax.node_id: ax.name if names.count(ax.name) == 1 else f"{ax.name}_node{ax.node_id}"
            for ax in scenario.axes}


class BringUpOutputs:
    """The trace's DBC and the drives' DCFs of one run (module docstring).

    Parameters
    ----------
    out_dir : Path
        The run's output folder (the DCFs go in its ``drives/``).
    trace : Trace, optional
        The run's bus trace; None or one without a file: no DBC.
    bitrate : int
        The bus's bit rate, bit/s (``[DeviceComissioning] Baudrate`` of the DCFs).
    names : dict of int to str
        DCF file stem by node ID (:func:`dcf_names`).
    dcf : bool
        Write the DCFs (``output.dcf``).

    Attributes
    ----------
    phases : list of TracePhase
        The trace files and their DBCs so far (one, unless a drive was re-mapped).
    """

    def __init__(self, out_dir: Path, *, trace: Trace | None, bitrate: int,
                 names: dict[int, str], dcf: bool = True) -> None:
        self.out_dir = out_dir
        self.trace = trace
        self.bitrate = bitrate
        self.names = names
        self.dcf = dcf
        self.phases: list[TracePhase] = []
        self._layout: tuple[object, ...] | None = None  # of the current phase
        self._dbc_layout: tuple[object, ...] | None = None  # the current DBC was made for

    @classmethod
    def of(cls, scenario: Scenario, out_dir: Path, trace: Trace | None) -> BringUpOutputs:
        """The outputs of a run of ``scenario`` into ``out_dir`` with ``trace``."""
        return cls(out_dir, trace=trace, bitrate=int(scenario.bus.bitrate),
                   names=dcf_names(scenario), dcf=scenario.output.dcf)

    @staticmethod
    def _layout_of(configs: Sequence[DriveConfig]) -> tuple[object, ...]:
        return tuple((c.node_id, c.pdo_layout) for c in configs)

    def before_bringup(self, configs: Sequence[DriveConfig]) -> str | None:
        """A full bring-up of ``configs`` starts: when it changes the PDO layout of the
        current trace phase, the trace goes on in the next phase's file. Returns what
        happened, for the run's events (None: nothing)."""
        trace = self.trace
        if trace is None or trace.log_path is None:
            return None
        layout = self._layout_of(configs)
        if not self.phases:
            self.phases.append(TracePhase(trace.log_path, dbc_path(trace.log_path)))
        elif layout != self._layout:
            first = self.phases[0].trace
            new = phase_path(first, len(self.phases) + 1)
            trace.drain()
            trace.on_stop(None, None)
            trace.log_path = new
            trace.on_start(None)
            self.phases.append(TracePhase(new, dbc_path(new)))
            self._layout = layout
            return (f"bus trace: the PDOs are re-mapped; the trace goes on in {new.name}, "
                    f"decoded by {dbc_path(new).name}")
        self._layout = layout
        return None

    def after_bringup(self, configs: Sequence[DriveConfig],
                      reports: Sequence[BringUpReport]) -> list[str]:
        """Every drive of ``configs`` is configured (``reports``, in the same order): write
        the current phase's DBC when the layout is new to it, and the DCF of each drive
        that was brought up (not merely switched). Returns the files written, for the
        run's events.

        Raises
        ------
        cosim.errors.OutputWriteError
            When a file cannot be written (a full disk).
        cosim.errors.CosimError
            When the configuration gives no DBC (two frames on one CAN-ID) or no DCF.
        """
        from cosim.cnc.dbc import write_dbc

        written: list[str] = []
        layout = self._layout_of(configs)
        if self.phases and layout != self._dbc_layout:
            dbc = self.phases[-1].dbc
            try:
                write_dbc(dbc, configs, [r.units for r in reports])
            except OSError as err:
                raise OutputWriteError(f"the DBC {dbc}: {err.strerror or err}", err.errno,
                                       str(dbc)) from err
            self._dbc_layout = layout
            written.append(dbc.name)
        if self.dcf:
            for config, report in zip(configs, reports, strict=True):
                if not report.switched:
                    written += self.write_drive_files(config, report)
        return written

    def write_drive_files(self, config: DriveConfig, report: BringUpReport) -> list[str]:
        """``drives/<axis>.dcf`` and ``.cdcf`` of one drive's bring-up (module docstring).

        Raises
        ------
        cosim.errors.OutputWriteError
            When a file cannot be written.
        cosim.errors.CosimError
            When a written object cannot be put in a DCF.
        """
        folder = self.out_dir / DRIVES_DIR
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OutputWriteError(f"{folder}: {err.strerror or err}", err.errno,
                                   str(folder)) from err
        stem = self.names.get(config.node_id, f"node{config.node_id}")
        values = final_values(report.writes, report.read_back)
        dcf = write_dcf(config.eds_path, config.node_id, self.bitrate, values,
                        folder / f"{stem}.dcf")
        od = ObjectDictionary.from_eds(config.eds_path, config.node_id)
        entries = []
        for w in report.writes:
            value = w.value
            if not isinstance(value, (int, float)):
                raise CosimError(f"node {config.node_id}: 0x{w.index:04X}:{w.subindex:02X} = "
                                 f"{value!r} cannot be put in a concise DCF")
            entries.append((w.index, w.subindex, od.entry(w.index, w.subindex).data_type,
                            value))
        try:
            cdcf = write_concise_dcf(entries, folder / f"{stem}.cdcf")
        except ValueError as err:
            raise CosimError(f"node {config.node_id}: no concise DCF: {err}") from err
        return [f"{DRIVES_DIR}/{dcf.name}", f"{DRIVES_DIR}/{cdcf.name}"]


__all__ = ["DRIVES_DIR", "BringUpOutputs", "TracePhase", "dbc_path", "dcf_names",
           "phase_path"]
