"""A thin, fast wrapper over one FMI 2.0 co-simulation FMU instance (fmpy underneath).

:class:`FmuSlave` loads and extracts a ``.fmu``, instantiates it with a logger that
collects the FMU's messages, sets parameters by name, runs initialization, and steps it
with an integer nanosecond clock (docs/architecture.md "Time"). Value references are resolved once
by name into *ports*: preallocated ctypes arrays with a NumPy view of their values, so the
hot path is one raw ctypes call per group of values and no allocation.

Every FMI status goes through one choke point, :meth:`FmuSlave._check`, which raises
:class:`cosim.errors.FmuCallError` naming the function, the status and the messages the
FMU logged (for example ``"J_m = -1 must be > 0"``).

Lifecycle::

    with FmuSlave(path) as fmu:              # instantiated
        fmu.set_parameters({"J_m": 5e-4})     # parameters before initialization
        fmu.initialize()                      # setupExperiment, enter + exit init
        port = fmu.real_port(["T_m"])         # resolve once
        port.values[0] = 0.1
        fmu.set_port(port)
        fmu.do_step(125_000)                  # whole ticks, in ns
    # close(): terminate (if stepping) and free

After an :class:`~cosim.errors.FmuCallError` the instance is only good for :meth:`close`:
every other call raises again without reaching the FMU.
"""

from __future__ import annotations

import shutil
import tempfile
import weakref
from collections.abc import Iterable, Mapping, Sequence
from ctypes import byref, c_double, c_int, c_uint, c_void_p
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import fmpy
import numpy as np
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2CoSimulation,
)

from cosim.errors import FmuCallError

_STATUS_NAMES = {0: "fmi2OK", 1: "fmi2Warning", 2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal",
                 5: "fmi2Pending"}  # fmt: skip
_FMI2_OK = 0
_FMI2_WARNING = 1
#: Messages kept per instance (the oldest are dropped).
_MAX_LOG = 200


@dataclass(frozen=True)
class LogRecord:
    """One message an FMU sent to the logger callback.

    Attributes
    ----------
    status : str
        FMI status name the FMU logged with (``fmi2Error``, ``fmi2OK``...).
    category : str
        Log category (``logStatusError``, ``logAll``...).
    message : str
        The formatted text.
    """

    status: str
    category: str
    message: str


# ----------------------------------------------------------------------------- logging
# fmpy formats the FMU's printf-style messages in a small native proxy (fmpy.logging),
# which forwards to ONE global Python callback. We install a dispatcher as that callback
# and route each message by the componentEnvironment we passed to fmi2Instantiate.

_LOGS: dict[int, list[LogRecord]] = {}
_next_env_id = 1


def _decode(raw: bytes | None) -> str:
    return raw.decode("utf-8", errors="replace") if raw else ""


def _dispatch_log(env: int | None, instance: bytes | None, status: int, category: bytes | None,
                  message: bytes | None) -> None:  # fmt: skip
    record = LogRecord(_STATUS_NAMES.get(status, str(status)), _decode(category), _decode(message))
    log = _LOGS.get(env or 0)
    if log is None:  # an instance not created by FmuSlave (fmpy's defaults): print as fmpy
        print(f"[{record.status}] {_decode(instance)}: {record.message}")
        return
    log.append(record)
    if len(log) > _MAX_LOG:
        del log[: len(log) - _MAX_LOG]


_LOGGER = fmi2CallbackLoggerTYPE(_dispatch_log)


def _make_callbacks(env_id: int) -> fmi2CallbackFunctions:
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = _LOGGER
    # The FMUs built here use calloc/free themselves (canNotUseMemoryManagementFunctions);
    # others get fmpy's allocators.
    callbacks.allocateMemory = fmpy.fmi2.defaultCallbacks.allocateMemory
    callbacks.freeMemory = fmpy.fmi2.defaultCallbacks.freeMemory
    callbacks.componentEnvironment = env_id
    try:
        from fmpy.logging import addLoggerProxy
    except ImportError:  # pragma: no cover - fmpy always ships it on linux64
        return callbacks
    addLoggerProxy(byref(callbacks))
    return callbacks


# ----------------------------------------------------------------------------- ports


class Port:
    """A group of variables of one FMI type, resolved once for the hot path.

    Attributes
    ----------
    names : tuple[str, ...]
        Variable names, in the order of :attr:`values`.
    values : numpy.ndarray
        A view of the ctypes value buffer (float64 for Real, int32 for Integer and
        Boolean). Write it before :meth:`FmuSlave.set_port`; read it after
        :meth:`FmuSlave.get_port`.
    """

    fmi_type: str = ""
    _ctype: Any = c_double

    def __init__(self, names: Sequence[str], vrs: Sequence[int]) -> None:
        self.names: tuple[str, ...] = tuple(names)
        n = len(self.names)
        self._n = n
        self._vr = (c_uint * n)(*vrs)
        self._buf = (self._ctype * n)()
        self.values: np.ndarray = np.ctypeslib.as_array(self._buf) if n else np.zeros(0)

    @property
    def buffer(self) -> Any:
        """The ctypes value array itself (indexing it yields Python scalars, which is the
        fastest access from a per-tick Python loop)."""
        return self._buf

    def index(self, name: str) -> int:
        """Position of ``name`` in :attr:`values`.

        Raises
        ------
        KeyError
            If the port does not hold ``name``.
        """
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"port has no variable {name!r}; it holds {list(self.names)}") from None

    def __len__(self) -> int:
        return self._n


class RealPort(Port):
    """A :class:`Port` of Real variables (``values`` is float64)."""

    fmi_type = "Real"
    _ctype = c_double


class IntegerPort(Port):
    """A :class:`Port` of Integer variables (``values`` is int32)."""

    fmi_type = "Integer"
    _ctype = c_int


class BooleanPort(Port):
    """A :class:`Port` of Boolean variables (``values`` is int32, 0 or 1)."""

    fmi_type = "Boolean"
    _ctype = c_int


_PORT_TYPES: dict[str, type[Port]] = {"Real": RealPort, "Integer": IntegerPort,
                                      "Boolean": BooleanPort}  # fmt: skip


# ----------------------------------------------------------------------------- slave

_INSTANTIATED, _INITIALIZING, _STEPPING, _TERMINATED, _FAILED, _CLOSED = range(6)


def _short(names: tuple[str, ...]) -> str:
    return ", ".join(names) if len(names) <= 4 else ", ".join(names[:4]) + ", ..."


def _cleanup(path: str) -> None:
    shutil.rmtree(path, ignore_errors=True)


class FmuSlave:
    """One instance of an FMI 2.0 co-simulation FMU.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.fmu`` file.
    instance_name : str, optional
        FMI instance name (default: the model identifier).
    logging_on : bool
        Pass ``loggingOn`` to ``fmi2Instantiate`` (informational messages too; errors are
        always collected).

    Raises
    ------
    cosim.errors.FmuCallError
        If the FMU cannot be read, loaded or instantiated (message with the FMU's log).
    """

    def __init__(
        self, path: str | Path, *, instance_name: str | None = None, logging_on: bool = False
    ) -> None:
        global _next_env_id
        self.path = Path(path)
        self._phase = _CLOSED
        try:
            self.model_description = fmpy.read_model_description(str(self.path))
        except Exception as err:  # fmpy raises bare Exception/ValidationError subclasses
            raise FmuCallError(f"cannot read FMU {self.path}: {err}") from err
        cs = self.model_description.coSimulation
        if cs is None:
            raise FmuCallError(f"{self.path} is not a co-simulation FMU")
        if self.model_description.fmiVersion != "2.0":
            raise FmuCallError(
                f"{self.path} is FMI {self.model_description.fmiVersion}, not FMI 2.0"
            )
        self._unzip_dir = tempfile.mkdtemp(prefix="cosim-fmu-")
        self._finalizer = weakref.finalize(self, _cleanup, self._unzip_dir)
        self._variables = {v.name: v for v in self.model_description.modelVariables}
        self.instance_name = instance_name or cs.modelIdentifier
        self._env_id = _next_env_id
        _next_env_id += 1
        self._log: list[LogRecord] = []
        self._reported = 0
        _LOGS[self._env_id] = self._log
        try:
            fmpy.extract(str(self.path), self._unzip_dir)
            self._fmu = FMU2Slave(
                guid=self.model_description.guid,
                unzipDirectory=self._unzip_dir,
                modelIdentifier=cs.modelIdentifier,
                instanceName=self.instance_name,
            )
        except Exception as err:  # fmpy raises bare Exception when the library fails to load
            _LOGS.pop(self._env_id, None)
            self._finalizer()
            raise FmuCallError(f"cannot load FMU {self.path}: {err}") from err
        f = self._fmu._functions  # raw ctypes functions with argtypes (fmpy's C layer)
        self._c_doStep = f["fmi2DoStep"]
        self._c_get = {"Real": f["fmi2GetReal"], "Integer": f["fmi2GetInteger"],
                       "Boolean": f["fmi2GetBoolean"]}  # fmt: skip
        self._c_set = {"Real": f["fmi2SetReal"], "Integer": f["fmi2SetInteger"],
                       "Boolean": f["fmi2SetBoolean"]}  # fmt: skip
        self._callbacks = _make_callbacks(self._env_id)
        resources = (Path(self._unzip_dir) / "resources").as_uri()
        component = f["fmi2Instantiate"](
            self.instance_name.encode(),
            fmi2CoSimulation,
            self.model_description.guid.encode(),
            resources.encode(),
            byref(self._callbacks),
            0,
            1 if logging_on else 0,
        )
        if not component:
            message = self._format_new_messages()
            _LOGS.pop(self._env_id, None)
            self._fmu.freeLibrary()
            self._finalizer()
            raise FmuCallError(f"fmi2Instantiate of {self.path} failed: {message}")
        self._component = c_void_p(component)
        self._phase = _INSTANTIATED
        self._time_ns = 0
        self._t = c_double(0.0)
        self._h = c_double(0.0)
        self._h_ns = -1
        self._ports: dict[tuple[str, tuple[str, ...]], Port] = {}

    # ------------------------------------------------------------------ status choke point

    def _format_new_messages(self) -> str:
        new = self._log[self._reported :]
        self._reported = len(self._log)
        text = "; ".join(r.message for r in new if r.message)
        return text or "the FMU logged no message"

    def _check(self, function: str, status: int) -> None:
        """Raise :class:`FmuCallError` unless ``status`` is fmi2OK or fmi2Warning.

        The one place FMI statuses become exceptions.
        """
        if status == _FMI2_OK or status == _FMI2_WARNING:
            return
        self._phase = _FAILED
        raise FmuCallError(
            f"{function} returned {_STATUS_NAMES.get(status, status)} in "
            f"{self.instance_name!r} ({self.path.name}): {self._format_new_messages()}"
        )

    def _require_usable(self, function: str) -> None:
        if self._phase == _FAILED:
            raise FmuCallError(
                f"{function}: {self.instance_name!r} failed earlier; it can only be closed"
            )
        if self._phase == _CLOSED:
            raise FmuCallError(f"{function}: {self.instance_name!r} is closed")

    # ------------------------------------------------------------------ introspection

    @property
    def variable_names(self) -> list[str]:
        """Names of all model variables, in modelDescription order."""
        return list(self._variables)

    def variable(self, name: str) -> Any:
        """The fmpy ``ScalarVariable`` of ``name``.

        Raises
        ------
        KeyError
            If the FMU has no such variable (message lists close names).
        """
        try:
            return self._variables[name]
        except KeyError:
            near = [n for n in self._variables if name.lower() in n.lower()][:8]
            raise KeyError(
                f"{self.path.name} has no variable {name!r}"
                + (f" (similar: {near})" if near else "")
            ) from None

    def has_variable(self, name: str) -> bool:
        """True when the FMU declares ``name``."""
        return name in self._variables

    @property
    def time_ns(self) -> int:
        """Simulation time of the instance, ns (integer; advanced by :meth:`do_step`)."""
        return self._time_ns

    @property
    def messages(self) -> list[LogRecord]:
        """Messages the FMU logged so far (the last 200)."""
        return list(self._log)

    @property
    def failed(self) -> bool:
        """True after an FMI call failed (only :meth:`close` is allowed then)."""
        return self._phase == _FAILED

    # ------------------------------------------------------------------ ports

    def port(self, names: Iterable[str], fmi_type: str | None = None) -> Port:
        """Resolve ``names`` (all of one FMI type) into a preallocated port.

        Parameters
        ----------
        names : iterable of str
            Variable names.
        fmi_type : {"Real", "Integer", "Boolean"}, optional
            Expected type; default the type of the first name.

        Returns
        -------
        Port
            A :class:`RealPort`, :class:`IntegerPort` or :class:`BooleanPort`.

        Raises
        ------
        KeyError
            If a name is unknown.
        TypeError
            If the names are not all of ``fmi_type``.
        """
        names = tuple(names)
        variables = [self.variable(n) for n in names]
        if fmi_type is None:
            fmi_type = variables[0].type if variables else "Real"
        if fmi_type not in _PORT_TYPES:
            raise TypeError(f"fmi_type = {fmi_type!r} must be Real, Integer or Boolean")
        wrong = [v.name for v in variables if v.type != fmi_type]
        if wrong:
            raise TypeError(f"variables {wrong} are not of type {fmi_type}")
        return _PORT_TYPES[fmi_type](names, [v.valueReference for v in variables])

    def real_port(self, names: Iterable[str]) -> RealPort:
        """A :class:`RealPort` of ``names`` (see :meth:`port`)."""
        port = self.port(names, "Real")
        assert isinstance(port, RealPort)
        return port

    def integer_port(self, names: Iterable[str]) -> IntegerPort:
        """An :class:`IntegerPort` of ``names`` (see :meth:`port`)."""
        port = self.port(names, "Integer")
        assert isinstance(port, IntegerPort)
        return port

    def boolean_port(self, names: Iterable[str]) -> BooleanPort:
        """A :class:`BooleanPort` of ``names`` (see :meth:`port`)."""
        port = self.port(names, "Boolean")
        assert isinstance(port, BooleanPort)
        return port

    def set_port(self, port: Port) -> None:
        """Write ``port.values`` to the FMU (one fmi2Set* call).

        Raises
        ------
        cosim.errors.FmuCallError
            If the FMU refuses (e.g. a NaN input, a fixed parameter after initialization).
        """
        if self._phase >= _FAILED:
            self._require_usable("set_port")
        status = self._c_set[port.fmi_type](self._component, port._vr, port._n, port._buf)
        if status:
            self._check(f"fmi2Set{port.fmi_type}({_short(port.names)})", status)

    def get_port(self, port: Port) -> np.ndarray:
        """Read the FMU's values into ``port.values`` (one fmi2Get* call); returns the view.

        Raises
        ------
        cosim.errors.FmuCallError
            If the FMU refuses (e.g. called before initialization).
        """
        if self._phase >= _FAILED:
            self._require_usable("get_port")
        status = self._c_get[port.fmi_type](self._component, port._vr, port._n, port._buf)
        if status:
            self._check(f"fmi2Get{port.fmi_type}({_short(port.names)})", status)
        return port.values

    # ------------------------------------------------------------------ by name (slow path)

    def _scalar_port(self, name: str) -> Port:
        key = ("scalar", (name,))
        port = self._ports.get(key)
        if port is None:
            port = self.port([name])
            self._ports[key] = port
        return port

    def get(self, name: str) -> float | int | bool:
        """Value of one variable by name (convenience; use ports in loops).

        Returns
        -------
        float, int or bool
            According to the variable's FMI type.
        """
        port = self._scalar_port(name)
        self.get_port(port)
        value = port.values[0]
        if port.fmi_type == "Real":
            return float(value)
        if port.fmi_type == "Boolean":
            return bool(value)
        return int(value)

    def set(self, name: str, value: float | bool) -> None:
        """Set one variable by name (convenience; use ports in loops).

        Raises
        ------
        cosim.errors.FmuCallError
            If the FMU refuses the value; the message names the variable.
        TypeError
            If ``value`` does not fit the variable's type.
        """
        port = self._scalar_port(name)
        if port.fmi_type == "Real":
            port.values[0] = float(value)
        elif port.fmi_type == "Boolean":
            port.values[0] = 1 if value else 0
        else:
            if isinstance(value, float) and not value.is_integer():
                raise TypeError(f"{name} is an Integer; {value!r} is not a whole number")
            port.values[0] = int(value)
        self.set_port(port)

    def set_parameters(self, values: Mapping[str, float | int | bool]) -> None:
        """Set several variables by name (parameters before initialization, tunable
        parameters and inputs after).

        Raises
        ------
        cosim.errors.FmuCallError
            If the FMU refuses a value (e.g. a fixed parameter after initialization).
        KeyError
            If a name is unknown.
        """
        for name, value in values.items():
            self.set(name, value)

    # ------------------------------------------------------------------ lifecycle

    def enter_initialization(self, start_ns: int = 0) -> None:
        """``fmi2SetupExperiment(startTime=start_ns)`` and ``fmi2EnterInitializationMode``.

        Parameters
        ----------
        start_ns : int
            Start time, ns.
        """
        self._require_usable("enter_initialization")
        f = self._fmu._functions
        self._check(
            "fmi2SetupExperiment",
            f["fmi2SetupExperiment"](self._component, 0, 0.0, start_ns / 1e9, 0, 0.0),
        )
        self._check("fmi2EnterInitializationMode",
                    f["fmi2EnterInitializationMode"](self._component))  # fmt: skip
        self._time_ns = int(start_ns)
        self._phase = _INITIALIZING

    def exit_initialization(self) -> None:
        """``fmi2ExitInitializationMode``: the FMU checks its parameters here.

        Raises
        ------
        cosim.errors.FmuCallError
            If a parameter is out of range (the message names it and its value).
        """
        self._require_usable("exit_initialization")
        self._check("fmi2ExitInitializationMode",
                    self._fmu._functions["fmi2ExitInitializationMode"](self._component))  # fmt: skip
        self._phase = _STEPPING

    def initialize(
        self, parameters: Mapping[str, float | int | bool] | None = None, *, start_ns: int = 0
    ) -> None:
        """Set ``parameters``, then enter and exit initialization at ``start_ns``.

        Raises
        ------
        cosim.errors.FmuCallError
            If a parameter is refused or out of range (the message names it).
        """
        if parameters:
            self.set_parameters(parameters)
        self.enter_initialization(start_ns)
        self.exit_initialization()

    def do_step(self, step_ns: int) -> None:
        """Advance by ``step_ns`` nanoseconds: one raw ``fmi2DoStep`` from :attr:`time_ns`.

        Parameters
        ----------
        step_ns : int
            Communication step, ns (whole drive ticks for this project's FMUs).

        Raises
        ------
        cosim.errors.FmuCallError
            If the FMU refuses or fails the step (message with the FMU's log).
        """
        if self._phase >= _FAILED:
            self._require_usable("do_step")
        if step_ns != self._h_ns:
            self._h.value = step_ns / 1e9
            self._h_ns = step_ns
        # time from the integer clock: exact to well below 1 ns for any run length here
        self._t.value = self._time_ns / 1e9
        status = self._c_doStep(self._component, self._t, self._h, 1)
        if status:
            self._check("fmi2DoStep", status)
        self._time_ns += step_ns

    def reset(self) -> None:
        """``fmi2Reset``: back to the instantiated state with the start values, time 0."""
        self._require_usable("reset")
        self._check("fmi2Reset", self._fmu._functions["fmi2Reset"](self._component))
        self._phase = _INSTANTIATED
        self._time_ns = 0

    def terminate(self) -> None:
        """``fmi2Terminate`` (only while stepping)."""
        self._require_usable("terminate")
        self._check("fmi2Terminate", self._fmu._functions["fmi2Terminate"](self._component))
        self._phase = _TERMINATED

    def close(self) -> None:
        """Terminate (when stepping and healthy), free the instance, unload, clean up.

        Safe to call more than once and after an error.
        """
        if self._phase == _CLOSED:
            return
        f = self._fmu._functions
        try:
            if self._phase == _STEPPING:
                status = f["fmi2Terminate"](self._component)
                if status > _FMI2_WARNING:
                    self._phase = _FAILED
            f["fmi2FreeInstance"](self._component)
        finally:
            self._phase = _CLOSED
            _LOGS.pop(self._env_id, None)
            self._fmu.freeLibrary()
            self._finalizer()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"FmuSlave({str(self.path)!r}, instance_name={self.instance_name!r})"


__all__ = ["BooleanPort", "FmuSlave", "IntegerPort", "LogRecord", "Port", "RealPort"]
