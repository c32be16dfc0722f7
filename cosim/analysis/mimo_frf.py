"""The multi-input, multi-output FRF container of the LFT prediction, and its DOFs.

:class:`MimoFrf` holds an FRF matrix ``H[k, i, j]`` (output i per input j at f_Hz[k]) with
signal names, units, coherence and UFF degrees of freedom (:class:`Dof`);
:mod:`cosim.analysis.uff` writes and reads it as UFF type 58 files, and
:mod:`cosim.analysis.lft` closes loops on it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from cosim.analysis.frf import Frf
from cosim.errors import AnalysisError

__all__ = ["Dof", "MimoFrf"]


class Dof(NamedTuple):
    """A measurement degree of freedom, as UFF records it.

    Attributes
    ----------
    node : int
        Node (point) number, >= 0.
    direction : int
        UFF direction code: 0 scalar, ±1/±2/±3 translation along X/Y/Z, ±4/±5/±6 rotation
        about X/Y/Z.
    """

    node: int
    direction: int


def _check_dofs(dofs: Sequence[Dof] | None, n: int, what: str) -> tuple[Dof, ...] | None:
    if dofs is None:
        return None
    out = tuple(Dof(int(d[0]), int(d[1])) for d in dofs)
    if len(out) != n:
        raise AnalysisError(f"{len(out)} {what} DOFs for {n} {what}s")
    for d in out:
        if d.node < 0 or not -6 <= d.direction <= 6:
            raise AnalysisError(f"{what} DOF {d}: node must be >= 0 and direction in -6..6")
    return out


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class MimoFrf:
    """A multi-input, multi-output FRF matrix on one frequency grid.

    Attributes
    ----------
    f_Hz : ndarray, shape (n_f,)
        Frequencies, Hz, finite, >= 0 and strictly increasing.
    H : ndarray of complex, shape (n_f, n_out, n_in)
        ``H[k, i, j]`` is output ``i`` per unit input ``j`` at ``f_Hz[k]`` (unit
        ``output_units[i]/input_units[j]``). May hold NaN where an estimate is undefined
        (e.g. DC of an H1 estimate); the LFT functions reject non-finite values.
    input_names, output_names : tuple of str
        Signal names, unique within each tuple (e.g. :data:`PLANT_INPUTS`).
    input_units, output_units : tuple of str
        Units ("N", "N m", "m", "rad/s"); empty strings by default.
    coherence : ndarray or None
        Ordinary coherence γ² (0..1) of each element, same shape as ``H``; None for a model.
    input_dofs, output_dofs : tuple of Dof or None
        Reference and response DOFs (UFF node and direction); None: not assigned
        (:mod:`cosim.analysis.uff` then numbers them).
    """

    f_Hz: NDArray[np.float64]
    H: NDArray[np.complex128]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    input_units: tuple[str, ...] = field(default_factory=tuple)
    output_units: tuple[str, ...] = field(default_factory=tuple)
    coherence: NDArray[np.float64] | None = None
    input_dofs: tuple[Dof, ...] | None = None
    output_dofs: tuple[Dof, ...] | None = None

    def __post_init__(self) -> None:
        f = np.asarray(self.f_Hz, dtype=float)
        H = np.asarray(self.H, dtype=complex)
        if f.ndim != 1 or f.size == 0:
            raise AnalysisError(f"f_Hz must be a non-empty 1-D array, got shape {f.shape}")
        if not np.all(np.isfinite(f)) or np.any(f < 0) or np.any(np.diff(f) <= 0):
            raise AnalysisError("f_Hz must be finite, >= 0 and strictly increasing")
        if H.ndim != 3 or H.shape[0] != f.size:
            raise AnalysisError(
                f"H has shape {H.shape}; expected ({f.size}, n_out, n_in) for {f.size} frequencies"
            )
        n_out, n_in = H.shape[1], H.shape[2]
        ins, outs = tuple(self.input_names), tuple(self.output_names)
        if len(ins) != n_in or len(outs) != n_out:
            raise AnalysisError(
                f"H is {n_out} x {n_in} but there are {len(outs)} output_names and "
                f"{len(ins)} input_names"
            )
        for what, names in (("input", ins), ("output", outs)):
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise AnalysisError(f"duplicate {what} names {dup}")
        in_units = tuple(self.input_units) or ("",) * n_in
        out_units = tuple(self.output_units) or ("",) * n_out
        if len(in_units) != n_in or len(out_units) != n_out:
            raise AnalysisError(
                f"{len(out_units)} output_units and {len(in_units)} input_units for a "
                f"{n_out} x {n_in} FRF"
            )
        coh = self.coherence
        if coh is not None:
            coh = np.asarray(coh, dtype=float)
            if coh.shape != H.shape:
                raise AnalysisError(f"coherence shape {coh.shape} differs from H shape {H.shape}")
        # frozen dataclass: normalise the stored values through object.__setattr__
        object.__setattr__(self, "f_Hz", f)
        object.__setattr__(self, "H", H)
        object.__setattr__(self, "input_names", ins)
        object.__setattr__(self, "output_names", outs)
        object.__setattr__(self, "input_units", in_units)
        object.__setattr__(self, "output_units", out_units)
        object.__setattr__(self, "coherence", coh)
        object.__setattr__(self, "input_dofs", _check_dofs(self.input_dofs, n_in, "input"))
        object.__setattr__(self, "output_dofs", _check_dofs(self.output_dofs, n_out, "output"))

    @property
    def n_inputs(self) -> int:
        """Number of inputs (columns)."""
        return int(self.H.shape[2])

    @property
    def n_outputs(self) -> int:
        """Number of outputs (rows)."""
        return int(self.H.shape[1])

    def _index(self, names: tuple[str, ...], which: int | str, what: str) -> int:
        if isinstance(which, str):
            if which not in names:
                raise AnalysisError(f"no {what} {which!r}; {what}s are {names}")
            return names.index(which)
        idx = int(which)
        if not -len(names) <= idx < len(names):
            raise AnalysisError(f"{what} index {which} out of range for {len(names)} {what}s")
        return idx % len(names)

    def select(
        self,
        outputs: Sequence[int | str] | None = None,
        inputs: Sequence[int | str] | None = None,
    ) -> MimoFrf:
        """The sub-matrix of some outputs and inputs (by name or index), in the given order.

        Raises
        ------
        AnalysisError
            If a name or index does not exist.
        """
        oi = (list(range(self.n_outputs)) if outputs is None
              else [self._index(self.output_names, o, "output") for o in outputs])  # fmt: skip
        ii = (list(range(self.n_inputs)) if inputs is None
              else [self._index(self.input_names, i, "input") for i in inputs])  # fmt: skip
        return MimoFrf(
            self.f_Hz,
            self.H[:, oi][:, :, ii],
            tuple(self.input_names[i] for i in ii),
            tuple(self.output_names[o] for o in oi),
            tuple(self.input_units[i] for i in ii),
            tuple(self.output_units[o] for o in oi),
            None if self.coherence is None else self.coherence[:, oi][:, :, ii],
            None if self.input_dofs is None else tuple(self.input_dofs[i] for i in ii),
            None if self.output_dofs is None else tuple(self.output_dofs[o] for o in oi),
        )

    def column(self, which: int | str) -> Frf:
        """The single-input FRF of one input, all outputs (a :class:`Frf` with 2-D ``H``)."""
        j = self._index(self.input_names, which, "input")
        return Frf(
            self.f_Hz,
            self.H[:, :, j],
            None if self.coherence is None else self.coherence[:, :, j],
            self.input_names[j],
            self.output_names,
            self.input_units[j],
            self.output_units,
        )

    def element(self, output: int | str, input: int | str) -> Frf:
        """One element ``output/input`` as a single-output :class:`Frf`."""
        return self.column(input).output(output)

    def band(self, f_lo_Hz: float, f_hi_Hz: float) -> MimoFrf:
        """The part with ``f_lo_Hz <= f <= f_hi_Hz``.

        Raises
        ------
        AnalysisError
            If the band is not finite and increasing, or holds no frequency of the grid.
        """
        if not (np.isfinite(f_lo_Hz) and np.isfinite(f_hi_Hz)) or f_hi_Hz <= f_lo_Hz:
            raise AnalysisError(f"band ({f_lo_Hz}, {f_hi_Hz}) Hz must be finite and increasing")
        sel = (self.f_Hz >= f_lo_Hz) & (self.f_Hz <= f_hi_Hz)
        if not np.any(sel):
            raise AnalysisError(
                f"band ({f_lo_Hz}, {f_hi_Hz}) Hz holds no frequency of the grid "
                f"[{self.f_Hz[0]:.4g}, {self.f_Hz[-1]:.4g}] Hz"
            )
        return replace(
            self,
            f_Hz=self.f_Hz[sel],
            H=self.H[sel],
            coherence=None if self.coherence is None else self.coherence[sel],
        )

    @classmethod
    def from_columns(cls, columns: Sequence[Frf]) -> MimoFrf:
        """Stack single-input FRFs (one experiment per input) into a matrix.

        Parameters
        ----------
        columns : sequence of Frf
            One per input, each with the same grid and the same outputs (labels and units),
            e.g. :func:`cosim.analysis.frf.h1_frf` of each excitation run. Their
            ``input_label`` and ``input_unit`` become the input names and units.

        Raises
        ------
        AnalysisError
            If there are no columns, or their grids or outputs differ.
        """
        if len(columns) == 0:
            raise AnalysisError("from_columns needs at least one Frf")
        first = columns[0]
        for c in columns[1:]:
            if c.f_Hz.shape != first.f_Hz.shape or not np.array_equal(c.f_Hz, first.f_Hz):
                raise AnalysisError(f"column {c.input_label!r} is on another frequency grid")
            if c.output_labels != first.output_labels or c.output_units != first.output_units:
                raise AnalysisError(
                    f"column {c.input_label!r} has outputs {c.output_labels} "
                    f"{c.output_units}, the first has {first.output_labels} {first.output_units}"
                )
        H = np.stack([c.H if c.H.ndim == 2 else c.H[:, None] for c in columns], axis=2)
        cohs = [c.coherence for c in columns]
        coh = None
        if all(x is not None for x in cohs):
            coh = np.stack([x if x.ndim == 2 else x[:, None] for x in cohs if x is not None],
                           axis=2)  # fmt: skip
        return cls(
            first.f_Hz,
            H,
            tuple(c.input_label for c in columns),
            first.output_labels,
            tuple(c.input_unit for c in columns),
            first.output_units,
            coh,
        )
