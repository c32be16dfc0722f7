"""Shared pytest set-up: the repository root on sys.path, no user CAN configuration, and
the shipped machines' ``cosim run`` results, run once per session (:func:`shipped_run`)."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# python-can reads CAN_INTERFACE/CAN_CHANNEL/CAN_CONFIG from the environment; tests must not
# depend on the user's set-up (they also pass ignore_config=True everywhere).
for _var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
    os.environ.pop(_var, None)


@pytest.fixture(scope="session")
def shipped_run(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str], Any]:
    """``shipped_run(machine)``: the result (a :class:`cosim.commissioning.CommissioningResult`)
    of ``cosim run <machine>`` on the shipped machine file with its defaults (recording,
    trace and report included), run once per test session and shared by every test that
    asks for the same machine. Its output folder is read-only to the tests."""
    runs: dict[str, Any] = {}

    def run(machine: str) -> Any:
        if machine not in runs:
            from cosim.machines import run_commissioning
            from cosim.scenario import load_scenario

            out = tmp_path_factory.mktemp(f"shipped-{machine}")
            runs[machine] = run_commissioning(load_scenario(machine), out, progress=False)
        return runs[machine]

    return run
