"""Fixtures of the tests that need a real SocketCAN ``vcan0`` (run in CI by ``.ci/vcan-vm``).

Every test under tests/vcan/ gets the ``vcan`` marker and is skipped, with the reason and the
way to get a vcan0, when the kernel has none; with ``FEEDDRIVE_REQUIRE_VCAN=1`` (set by
``.ci/vcan-vm`` inside its VM, where vcan0 must exist) a missing vcan0 is an error instead.

All tests share the one ``vcan0``: pytest runs them one after another, and each closes its
buses and drains what it left on the interface (:func:`quiet_vcan0`), so a frame of one test
never reaches the next. Subprocesses started through :func:`cosim_process` are always
terminated (SIGTERM, then SIGKILL) and reaped.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import pytest

#: The SocketCAN interface these tests use.
VCAN = "vcan0"
#: Set to 1 where vcan0 must exist (the CI VM): then its absence fails instead of skipping.
REQUIRE_ENV = "FEEDDRIVE_REQUIRE_VCAN"
#: How to get a vcan0 on a Linux machine whose kernel has the vcan module.
HOW_TO_GET = (
    "sudo modprobe vcan; sudo ip link add dev vcan0 type vcan; sudo ip link set up vcan0 "
    "(or run .ci/vcan-vm, which boots a VM with one when the kernel has no CAN)"
)
ROOT = Path(__file__).resolve().parents[2]


def vcan_unavailable_reason() -> str | None:
    """Why vcan0 cannot be used here, or None when a python-can SocketCAN bus opens on it."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN (SocketCAN needs Linux)"
    try:
        probe = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as err:
        return f"the kernel has no CAN_RAW sockets ({err})"
    probe.close()
    try:
        bus = can.Bus(interface="socketcan", channel=VCAN, ignore_config=True)
    except (OSError, can.CanError) as err:
        return f"cannot open SocketCAN {VCAN} ({err})"
    bus.shutdown()
    return None


@pytest.fixture(scope="session")
def vcan0() -> str:
    """The name of a working SocketCAN vcan0; skips (or errors, see the module doc) without."""
    reason = vcan_unavailable_reason()
    if reason is not None:
        message = f"no usable vcan0: {reason}. To get one: {HOW_TO_GET}"
        if os.environ.get(REQUIRE_ENV) == "1":
            pytest.fail(f"{REQUIRE_ENV}=1 but {message}", pytrace=False)
        pytest.skip(message)
    return VCAN


@pytest.fixture(autouse=True)
def _needs_vcan0(vcan0: str) -> None:
    """Every test here needs vcan0; autouse fixtures run first, so the skip comes before any
    other fixture touches the bus."""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test under tests/vcan ``vcan`` (``-m "not vcan"`` deselects them)."""
    here = Path(__file__).parent
    for item in items:
        if here in item.path.parents:
            item.add_marker(pytest.mark.vcan)


def drain_vcan0(channel: str = VCAN) -> int:
    """Drop every frame in flight on ``channel`` (see :func:`drain`) with a short-lived bus."""
    probe = can.Bus(interface="socketcan", channel=channel, ignore_config=True)
    try:
        return drain(probe)
    finally:
        probe.shutdown()


def drain(bus: can.BusABC, quiet_s: float = 0.05, limit_s: float = 2.0) -> int:
    """Read and drop frames until ``bus`` has been quiet for ``quiet_s``; returns how many.

    Raises
    ------
    AssertionError
        If frames keep coming for longer than ``limit_s`` (somebody is still sending).
    """
    count = 0
    deadline = time.monotonic() + limit_s
    while bus.recv(quiet_s) is not None:
        count += 1
        assert time.monotonic() < deadline, f"{VCAN} still busy after {limit_s} s ({count} frames)"
    return count


@pytest.fixture
def quiet_vcan0(vcan0: str) -> Iterator[str]:
    """vcan0, with no frame of an earlier test pending; drained again after the test.

    A listener opened for the test's whole duration would hold every frame the test sends;
    instead one short-lived bus reads what is in flight before and after.
    """
    drain_vcan0(vcan0)
    yield vcan0
    drain_vcan0(vcan0)


@dataclass
class CosimProcess:
    """A ``python -m cosim.cli ...`` subprocess with its output collected by threads.

    Attributes
    ----------
    proc : subprocess.Popen
        The process (text mode).
    stdout_lines, stderr_lines : list of str
        Lines read so far (without newlines).
    """

    proc: subprocess.Popen[str]
    stdout_lines: list[str] = field(default_factory=list)
    stderr_lines: list[str] = field(default_factory=list)
    _new_line: threading.Condition = field(default_factory=threading.Condition)
    _readers: list[threading.Thread] = field(default_factory=list)

    def _read(self, stream: object, lines: list[str]) -> None:
        for line in stream:  # type: ignore[attr-defined]
            with self._new_line:
                lines.append(line.rstrip("\n"))
                self._new_line.notify_all()
        with self._new_line:
            self._new_line.notify_all()

    def start_readers(self) -> None:
        for stream, lines in ((self.proc.stdout, self.stdout_lines),
                              (self.proc.stderr, self.stderr_lines)):
            reader = threading.Thread(target=self._read, args=(stream, lines), daemon=True)
            reader.start()
            self._readers.append(reader)

    def wait_for_line(self, predicate: Callable[[str], bool], timeout_s: float) -> str:
        """The first stdout line ``predicate`` accepts, waiting at most ``timeout_s``.

        Raises
        ------
        AssertionError
            On timeout or when the process exits first; the message holds its stderr.
        """
        deadline = time.monotonic() + timeout_s
        with self._new_line:
            while True:
                for line in self.stdout_lines:
                    if predicate(line):
                        return line
                if self.proc.poll() is not None and not self._readers[0].is_alive():
                    raise AssertionError(
                        f"cosim exited with {self.proc.returncode} before the expected line; "
                        f"stdout {self.stdout_lines!r}, stderr:\n{self.stderr_text()}"
                    )
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(
                        f"no expected line from cosim within {timeout_s} s; stdout "
                        f"{self.stdout_lines!r}, stderr:\n{self.stderr_text()}"
                    )
                self._new_line.wait(min(left, 0.5))

    def stop(self, timeout_s: float = 30.0) -> int:
        """SIGTERM, wait up to ``timeout_s`` for the exit, SIGKILL after; the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10.0)
        for reader in self._readers:
            reader.join(timeout=5.0)
        return self.proc.returncode

    def stderr_text(self) -> str:
        return "\n".join(self.stderr_lines)


def start_cosim(*args: str) -> CosimProcess:
    """Start ``python -m cosim.cli ARGS...`` from the repository root, without any ``CAN_*``
    variable of the user's set-up; the caller must :meth:`CosimProcess.stop` it."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    env["PYTHONUNBUFFERED"] = "1"
    proc = subprocess.Popen(
        [sys.executable, "-m", "cosim.cli", *args], cwd=ROOT, env=env, text=True,
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    handle = CosimProcess(proc)
    handle.start_readers()
    return handle


@contextlib.contextmanager
def cosim_processes() -> Iterator[Callable[..., CosimProcess]]:
    """A :func:`start_cosim` whose processes are all stopped (SIGTERM, SIGKILL after 30 s)
    and reaped on leaving the block, whatever happened in it."""
    started: list[CosimProcess] = []

    def start(*args: str) -> CosimProcess:
        handle = start_cosim(*args)
        started.append(handle)
        return handle

    try:
        yield start
    finally:
        for handle in started:
            handle.stop()


@pytest.fixture
def cosim_process() -> Iterator[Callable[..., CosimProcess]]:
    """Factory ``start(*cli_args)`` for ``python -m cosim.cli`` subprocesses
    (:func:`start_cosim`); the teardown stops and reaps every one, so no process outlives
    the test."""
    with cosim_processes() as start:
        yield start
