"""Exit codes of the ``cosim`` command line and of its subcommands.

One table for every command (``cosim --help`` prints :data:`EXIT_CODES_HELP`):

====  ==========================================================================
0     success
1     the run finished but a check failed (a drive faulted, a fit did not converge)
2     bad usage or a bad scenario / parameter (nothing was simulated)
3     the FMU build failed (e.g. no C compiler)
4     the simulation stopped with an error (FMU, bus); partial results are kept
====  ==========================================================================

A core module: it imports nothing, so the command line (:mod:`cosim.cli`) and the
subcommands it registers (:mod:`cosim.replay`, ...) take their codes from here without
importing each other.
"""

from __future__ import annotations

EXIT_OK = 0
"""Success (``cosim replay``: the replayed side answered identically)."""

EXIT_CHECK_FAILED = 1
"""The run finished but a check failed: a drive faulted, a fit did not converge, a
replay found mismatches, the configured bus does not fit."""

EXIT_USAGE = 2
"""Bad usage, or a bad scenario, parameter or trace file: nothing was simulated."""

EXIT_BUILD = 3
"""The FMU build failed (e.g. no C compiler)."""

EXIT_RUNTIME = 4
"""The simulation stopped with an error (FMU, bus, an interruption by SIGINT/SIGTERM, a full
disk); partial results are kept and ``summary.json`` says ``interrupted`` or ``failed``."""

EXIT_CODES_HELP = """exit codes: 0 success, 1 a check failed, 2 bad usage or scenario,
3 FMU build failed, 4 simulation error, interruption or full disk (partial results kept)"""
"""The exit codes in one line, the epilog of ``cosim --help`` and of its subcommands."""

__all__ = [
    "EXIT_BUILD",
    "EXIT_CHECK_FAILED",
    "EXIT_CODES_HELP",
    "EXIT_OK",
    "EXIT_RUNTIME",
    "EXIT_USAGE",
]
