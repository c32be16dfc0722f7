"""How the command line shows a warning: the tool's own in one line, foreign ones as Python does.

The tool's own warnings are the warning classes of :mod:`drivers` and :mod:`cosim`
(:class:`~drivers.periodic_load.BusLoadWarning`, :class:`~drivers.cycle_budget.BusCycleWarning`,
:class:`~drivers.errors.EdsWarning` and their subclasses), which derive from the packages'
error roots. Python's own format (``file:line: Category: message`` and the source line) names
the line that called :func:`warnings.warn` or, with a ``stacklevel``, one of its callers, often
inside python-can (``can/listener.py``): no use to the user. They are shown as
``cosim: warning: <message>`` instead. Numpy's, python-can's own and any other package's
warnings keep Python's format.

:func:`one_line` wraps a :func:`warnings.showwarning`; the CLI installs it for the time of a
command (``cosim.cli``, which also collapses the EDS reader's "no DefaultValue" warnings),
each sweep worker for its lifetime (:func:`cosim.sweep.run_sweep` runs the points in worker
processes). Python's filters still apply: a warning filtered out (``-W ignore``,
``PYTHONWARNINGS``) is not shown, a repeated one once per place it comes from.
"""

from __future__ import annotations

import sys
from typing import Any, Protocol, TextIO

from cosim.errors import CosimError
from drivers.errors import DriversError


class ShowWarning(Protocol):
    """The signature of :func:`warnings.showwarning`."""

    def __call__(self, message: Warning | str, category: type[Warning], filename: str,
                 lineno: int, file: TextIO | None = None, line: str | None = None) -> None:
        """Show one warning."""


def is_tool_warning(category: type[Warning]) -> bool:
    """True for a warning class of this project (a subclass of an error root of
    :mod:`cosim` or :mod:`drivers`)."""
    return issubclass(category, (CosimError, DriversError))


def tool_warning_line(message: Warning | str) -> str:
    """The line a tool warning is shown as: ``cosim: warning: <message>``."""
    return f"cosim: warning: {message}"


def one_line(show: ShowWarning) -> ShowWarning:
    """A :func:`warnings.showwarning` that writes the tool's warnings as one line
    (:func:`tool_warning_line`) to ``file`` (stderr when None) and hands every other
    warning to ``show``."""

    def display(message: Warning | str, category: type[Warning], filename: str,
                lineno: int, file: TextIO | None = None, line: str | None = None) -> None:
        if not is_tool_warning(category):
            show(message, category, filename, lineno, file, line)
            return
        out: Any = file if file is not None else sys.stderr
        if out is None:  # pythonw: no stderr, as Python drops the warning then
            return
        try:
            out.write(tool_warning_line(message) + "\n")
            out.flush()
        except OSError:
            pass  # stderr closed (a broken pipe): as Python drops the warning then

    return display
