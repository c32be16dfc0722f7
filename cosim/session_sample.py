"""The commissioning session's signal sample of one bus cycle (compiled with the hot path).

:class:`SessionSample` is the ``sample`` callable of the session's
:class:`~cosim.observers.SignalRecorder`: called once after every bus cycle, it returns,
per recorded axis, in the order of the session's signal names:

=====  ====================================================================  =======
slot   signal                                                                unit
=====  ====================================================================  =======
0      position demand at the instant of the TPDO (the job's demand curve)  m
1      feedback position (linear scale 0x60E4.1, else 0x6064)                m
2      0x6064 position actual value                                          m
3      following error: demand minus feedback                                m
4      velocity command sent in CSV (0 in the other modes)                   m/s
5      0x606C velocity actual value                                          m/s
6      0x6077 torque actual value                                            N m
7      0x6041 statusword                                                     -
8..10  the plant's load position, load velocity and motor speed              SI
=====  ====================================================================  =======

then the derived signals (functions of the values before them). Slots 0..7 are what the
CNC received over the bus; slots 8..10 are the plant's own states, for reference.

A plant signal that a drive's firmware channel reads anyway (the same FMU output, read by
the channel right after the step: :meth:`cosim.plant.PlantStepper.actual_source`) is taken
from the channel's :class:`~drivers.actuals.Actuals`; any other is read from the plant's
outputs (one more ``fmi2GetReal`` per cycle, only when a sample needs it). Both are the
same float64 values, so the recording does not depend on where a value came from.

It runs every bus cycle, so :mod:`drivers.compiled` compiles it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Final

from cosim.cnc.axis_node import CncAxisNode
from cosim.cnc.position_loop import following_error
from drivers.actuals import Actuals
from drivers.cia402 import OperationMode

#: :class:`PlantSignal` kinds: an :class:`~drivers.actuals.Actuals` attribute, or the
#: plant's outputs by index.
X_LOAD: Final = 0
V_LOAD: Final = 1
OMEGA_M: Final = 2
FROM_OUTPUTS: Final = 3
#: The kind of each :class:`~drivers.actuals.Actuals` attribute
#: :meth:`cosim.plant.PlantStepper.actual_source` names.
KIND_OF_ATTRIBUTE: Final = {"x_load_m": X_LOAD, "v_load_m_s": V_LOAD, "omega_m_rad_s": OMEGA_M}


class PlantSignal:
    """Where one plant signal of the sample is read.

    Parameters
    ----------
    kind : int
        :data:`X_LOAD`, :data:`V_LOAD` or :data:`OMEGA_M`: that value of ``actual``;
        :data:`FROM_OUTPUTS`: the plant's outputs at ``index`` (-1: the plant has no such
        output, the sample is NaN).
    actual : Actuals, optional
        The firmware channel's actual values (kinds other than :data:`FROM_OUTPUTS`).
    index : int
        Index into the plant's outputs (:data:`FROM_OUTPUTS`).
    """

    def __init__(self, kind: int, actual: Actuals | None = None, index: int = -1) -> None:
        if kind not in (X_LOAD, V_LOAD, OMEGA_M, FROM_OUTPUTS):
            raise ValueError(f"kind = {kind!r} is not a plant signal kind")
        if kind != FROM_OUTPUTS and actual is None:
            raise ValueError(f"kind {kind} reads a channel's Actuals: actual is None")
        self.kind = kind
        self.actual = actual if actual is not None else Actuals()
        self.index = index

    @property
    def needs_outputs(self) -> bool:
        """True when the signal is read from the plant's outputs."""
        return self.kind == FROM_OUTPUTS and self.index >= 0

    def value(self, outputs: Any) -> float:
        """The signal after the last cycle (``outputs``: the plant's outputs, or None when
        no signal of the sample needs them)."""
        kind = self.kind
        if kind == X_LOAD:
            return self.actual.x_load_m
        if kind == V_LOAD:
            return self.actual.v_load_m_s
        if kind == OMEGA_M:
            return self.actual.omega_m_rad_s
        if self.index < 0:
            return math.nan
        return float(outputs[self.index])


def plant_signal(plant: Any, name: str | None, index: int) -> PlantSignal:
    """Where the sample reads the plant's output ``name``: a drive channel's
    :class:`~drivers.actuals.Actuals` when one holds it
    (:meth:`cosim.plant.PlantStepper.actual_source`), else the plant's outputs at ``index``
    (-1 or ``name`` None: NaN)."""
    source = plant.actual_source(name) if name else None
    if source is None:
        return PlantSignal(FROM_OUTPUTS, index=index)
    actual, attribute = source
    return PlantSignal(KIND_OF_ATTRIBUTE[attribute], actual)


class AxisSignals:
    """The recorded signals of one CNC axis.

    Parameters
    ----------
    axis : int
        Index of the axis in the CNC's :attr:`~cosim.cnc.axis_node.CncAxisNode.axes`.
    x_load, v_load, omega_m : PlantSignal
        Where the plant's load position, load velocity and motor speed are read.
    """

    def __init__(self, axis: int, x_load: PlantSignal, v_load: PlantSignal,
                 omega_m: PlantSignal) -> None:
        self.axis = axis
        self.x_load = x_load
        self.v_load = v_load
        self.omega_m = omega_m


class SessionSample:
    """One sample per bus cycle of every recorded axis (see the module docstring).

    Parameters
    ----------
    cnc : CncAxisNode
        The CNC; its axis objects are read at every call (a bring-up replaces them).
    plant : object
        Has ``outputs`` (the plant's output values after the last cycle), read only when a
        :class:`PlantSignal` needs it.
    axes : sequence of AxisSignals
        The recorded axes, in order.
    demand_at : dict
        Axis index -> the demand curve (time s -> position m) of the running job; an axis
        without one records NaN demand and following error.
    derived : sequence of (callable, list of int)
        Derived signals: a function and the slots of its arguments.
    """

    def __init__(self, cnc: CncAxisNode, plant: Any, axes: Sequence[AxisSignals],
                 demand_at: dict[int, Callable[[float], float]],
                 derived: Sequence[tuple[Callable[..., float], list[int]]] = ()) -> None:
        self.cnc = cnc
        self.plant = plant
        self.axes = list(axes)
        self.demand_at = demand_at
        self.derived = list(derived)
        self._needs_outputs = any(s.needs_outputs for a in self.axes
                                  for s in (a.x_load, a.v_load, a.omega_m))
        self._csv = OperationMode.CSV

    def __call__(self) -> list[float]:
        """The values of this cycle, one per signal name (a new list)."""
        cnc = self.cnc
        outputs: Any = self.plant.outputs if self._needs_outputs else None
        demand_at = self.demand_at
        out: list[float] = []
        for sig in self.axes:
            i = sig.axis
            ax = cnc.axes[i]
            a = ax.actual
            f = demand_at.get(i)
            d = f(a.time_s) if f is not None else math.nan
            x = a.feedback_position_m
            v_cmd = cnc.targets[i] if ax.mode is self._csv else 0.0
            sw = a.statusword
            out.append(d)
            out.append(x)
            out.append(a.position_m)
            out.append(following_error(d, x))
            out.append(v_cmd)
            out.append(a.velocity_m_s)
            out.append(a.torque_Nm)
            out.append(float(sw) if sw is not None else 0.0)
            out.append(sig.x_load.value(outputs))
            out.append(sig.v_load.value(outputs))
            out.append(sig.omega_m.value(outputs))
        for fn, idx in self.derived:
            out.append(fn(*[out[j] for j in idx]))
        return out


__all__ = ["FROM_OUTPUTS", "KIND_OF_ATTRIBUTE", "OMEGA_M", "V_LOAD", "X_LOAD", "AxisSignals",
           "PlantSignal", "SessionSample", "plant_signal"]
