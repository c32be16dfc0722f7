"""The Rerun recorder of one run: its ``.rrd`` file (and opt-in live stream), its lifecycle.

The master loop never imports this module (docs/architecture.md "Observers"); a
Rerun observer owns one :class:`RerunRecorder` and hands it whole bus cycles, or larger
batches, of data through the typed loggers it inherits (:mod:`cosim.rerun_loggers`).

The recording is saved to an ``.rrd`` file with a default blueprint stored inside it
(:mod:`cosim.rerun_blueprint`). Serving a viewer is opt-in and binds the loopback address
only (rerun's own default bind is every interface): per recorder (``serve_grpc_port``), or
for the first recorder a run opens inside :func:`live_view` (``cosim run/cnc --view``, whose
machine types open their recorders themselves). :meth:`RerunRecorder.flush` writes the
chunks logged so far, so a hard crash loses only what came after it.

When a run completes, :meth:`RerunRecorder.close` compacts the file's chunks as ``rerun rrd
optimize`` does (:mod:`cosim.rerun_compact`); after an error or an interruption the file is
kept as it was streamed.

The blueprint a run starts with cannot show what is only known at its end (the time span of
its move). The recorder keeps the span of each step of the run (:meth:`note_step`, from the
commissioning session), and its owner may hand it a **final blueprint**
(:meth:`set_final_blueprint`, e.g. :func:`cosim.rerun_layouts.final_blueprint` from those
spans): the compaction of a complete run then writes that one in place of the start one, so
the file holds exactly one blueprint either way.
"""

from __future__ import annotations

import errno
import os
import sys
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from cosim.errors import OutputWriteError
from cosim.rerun_blueprint import _generic_blueprint
from cosim.rerun_compact import compact_recording
from cosim.rerun_conventions import (
    LOOPBACK_BIND_IP,
    RecordingError,
    RecordingInputError,
    RecordingNotFoundError,
    _strict_rerun,
)
from cosim.rerun_loggers import TypedLoggers, _EntityState

#: Free bytes below which a failed write of the recording is taken for a full disk (rerun's
#: messages are up to a few MB).
_FULL_BYTES = 8 << 20


class LiveView:
    """A loopback gRPC server for the first recording opened inside :func:`live_view`.

    Parameters
    ----------
    port : int
        The server's port on 127.0.0.1 (1..65535).
    on_serve : callable or None
        Called with the server's URI (``rerun+http://127.0.0.1:PORT/proxy``) once the
        recorder serves, e.g. to print it or to start a viewer connected to it.

    Attributes
    ----------
    uri : str or None
        The URI once a recorder serves this view (None before, and when the run opened no
        recording).
    """

    def __init__(self, port: int, on_serve: Callable[[str], None] | None = None) -> None:
        if not 1 <= int(port) <= 65535:
            raise RecordingInputError(f"live view port {port} must be in 1..65535")
        self.port = int(port)
        self.on_serve = on_serve
        self.uri: str | None = None


#: The view of the :func:`live_view` block being run, if any.
_LIVE_VIEW: LiveView | None = None


@contextmanager
def live_view(view: LiveView) -> Iterator[LiveView]:
    """For the time of the block, the first :class:`RerunRecorder` opened without a
    ``serve_grpc_port`` also serves ``view`` (its file is written all the same); the
    recorders opened after it write their files only (one server per port)."""
    global _LIVE_VIEW
    previous, _LIVE_VIEW = _LIVE_VIEW, view
    try:
        yield view
    finally:
        _LIVE_VIEW = previous


class RerunRecorder(TypedLoggers):
    """A Rerun recording of one run, saved to an ``.rrd`` file with its blueprint inside.

    Lifecycle: construct (opens the file and stores the blueprint), call the logging
    methods any number of times as the run goes (and :meth:`note_step` at the end of each
    step, :meth:`set_final_blueprint` once the final layout is known), then :meth:`close`
    (or leave the ``with`` block), which also compacts the file's chunks and writes the
    final blueprint, if any, in place of the start one. Leaving the block through an exception
    also closes the file, so everything logged before the exception stays readable, as it
    was streamed; the exception itself propagates. After :meth:`close`, every logging method
    raises :class:`RecordingError`.

    Parameters
    ----------
    path : pathlib.Path
        Output file; must end in ``.rrd``; its folder must exist. An existing file is
        overwritten.
    app_id : str
        Rerun application id (recordings of one app share a default blueprint).
    recording_id : str or None
        Recording id; a fresh UUID4 when None (rerun would otherwise reuse one id for the
        whole process).
    blueprint : rerun.blueprint.Blueprint or None
        Default blueprint stored in the file, e.g. from
        :func:`~cosim.rerun_blueprint.default_blueprint`. When None, a generic one (all
        series, the bus log, the ``sim_time`` panel) is stored.
    serve_grpc_port : int or None
        Opt-in: also serve the recording over gRPC on ``127.0.0.1:serve_grpc_port`` so a
        viewer can follow the run live (``rerun --connect <uri>``). None (the default)
        serves nothing, or the view of the enclosing :func:`live_view` block when no
        recorder has served it yet. Port 0 is refused because rerun does not report the port
        the OS picks.

    Raises
    ------
    RecordingInputError
        If ``path`` does not end in ``.rrd`` or ``serve_grpc_port`` is out of range.
    RecordingNotFoundError
        If the folder of ``path`` does not exist.
    RecordingError
        If rerun is disabled (environment variable ``RERUN=off``) or refuses the sink.
    """

    def __init__(
        self,
        path: Path,
        *,
        app_id: str = "feeddrive",
        recording_id: str | None = None,
        blueprint: rrb.Blueprint | None = None,
        serve_grpc_port: int | None = None,
    ) -> None:
        path = Path(path)
        if path.suffix != ".rrd":
            raise RecordingInputError(f"recording path {str(path)!r} must end in .rrd")
        if not path.parent.is_dir():
            raise RecordingNotFoundError(
                f"folder {str(path.parent)!r} of the recording does not exist"
            )
        view = _LIVE_VIEW if serve_grpc_port is None else None
        if view is not None and view.uri is None:
            serve_grpc_port = view.port
        else:
            view = None
        if serve_grpc_port is not None and not 1 <= int(serve_grpc_port) <= 65535:
            raise RecordingInputError(f"serve_grpc_port={serve_grpc_port} must be in 1..65535")
        self._path = path
        self._app_id = app_id
        self._recording_id = recording_id if recording_id is not None else uuid.uuid4().hex
        self._entities: dict[str, _EntityState] = {}
        self._temporal_chunks: dict[str, int] = {}
        self._run_error: BaseException | None = None
        self._steps: dict[str, tuple[int, int]] = {}
        self._last_step = (0, 0)  # (end, events noted) of the step noted last
        self._final_blueprint: rrb.Blueprint | None = None
        self._closed = False
        self._grpc_uri: str | None = None
        bp = blueprint if blueprint is not None else _generic_blueprint()
        with _strict_rerun("RerunRecorder.__init__"):
            self._rec = rr.RecordingStream(app_id, recording_id=self._recording_id)
            if not self._rec.is_enabled():  # type: ignore[misc]  # rerun-sdk 0.41's stub
                raise RecordingError(
                    f"rerun logging is disabled (environment variable RERUN="
                    f"{os.environ.get('RERUN')!r}); nothing would be saved to {path}"
                )
            if serve_grpc_port is None:
                self._rec.save(path, default_blueprint=bp)
            else:
                server = rr.GrpcServerSink(bind_ip=LOOPBACK_BIND_IP, port=int(serve_grpc_port))
                self._rec.set_sinks(rr.FileSink(path), server, default_blueprint=bp)
                self._grpc_uri = f"rerun+http://{LOOPBACK_BIND_IP}:{int(serve_grpc_port)}/proxy"
        if view is not None and self._grpc_uri is not None:
            view.uri = self._grpc_uri
            if view.on_serve is not None:
                try:
                    view.on_serve(self._grpc_uri)
                except BaseException:
                    self.close()  # the caller never gets the recorder to close
                    raise

    # -- properties ---------------------------------------------------------------------

    @property
    def path(self) -> Path:
        """The ``.rrd`` file being written."""
        return self._path

    @property
    def recording_id(self) -> str:
        """Rerun recording id."""
        return self._recording_id

    @property
    def app_id(self) -> str:
        """Rerun application id."""
        return self._app_id

    @property
    def grpc_uri(self) -> str | None:
        """URI of the opt-in loopback gRPC server, or None when not serving."""
        return self._grpc_uri

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._closed

    @property
    def steps(self) -> dict[str, tuple[int, int]]:
        """The span ``(start_ns, end_ns)`` on ``sim_time`` of each step noted so far
        (:meth:`note_step`), by name, in the order noted (a name noted twice: its last)."""
        return dict(self._steps)

    # -- context manager ----------------------------------------------------------------

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        # Close on every exit path so the file is finalized; never swallow the exception.
        self.close(compact=exc_type is None)

    # -- flushing -----------------------------------------------------------------------

    def flush(self, *, blocking: bool = True) -> None:
        """Write everything logged so far to the file (it stays open).

        An observer may call this every few seconds of a long run, so that a hard crash
        (an FMU segfault) loses at most the data since the last flush. With
        ``blocking=False`` the flush is started and not waited for (rerun's writer thread
        does it; a real-time cycle is not held up by the disk).

        Raises
        ------
        RecordingError
            If the recorder is closed or the flush fails.
        """
        self._check_open()
        with self._write_errors(), _strict_rerun("RerunRecorder.flush"):
            self._rec.flush(**({} if blocking else {"timeout_sec": 0.0}))

    def note_step(self, what: str, end_ns: int, events_ns: Sequence[int] = ()) -> None:
        """Say that step ``what`` of the run ended at ``end_ns`` on ``sim_time``.

        The step's span starts at the first event noted since the previous step ended (a
        step that runs a move notes "move ..." as the move starts), else where the previous
        step ended (0 for the first). Bookkeeping only: nothing is logged, and a step noted
        after :meth:`close` is of no effect on the file.

        Parameters
        ----------
        what : str
            The step's name (the commissioning session's, e.g. ``"move x"``).
        end_ns : int
            Its end, integer ns of simulated time.
        events_ns : sequence of int
            The times of the run's events noted so far, ns, in the order noted (the
            session's :attr:`~cosim.commissioning.session.Events.t_ns`).

        Raises
        ------
        RecordingInputError
            If ``end_ns`` is not an integer.
        """
        if isinstance(end_ns, bool) or not isinstance(end_ns, (int, np.integer)):
            raise RecordingInputError(f"step {what!r}: end_ns={end_ns!r} must be integer ns")
        previous_end, previous_events = self._last_step
        later = list(events_ns[previous_events:])
        start = int(later[0]) if later else previous_end
        end = int(end_ns)
        self._steps.pop(what, None)  # a step noted again goes last
        self._steps[what] = (min(max(start, previous_end), end), end)
        self._last_step = (end, len(events_ns))

    def set_final_blueprint(self, blueprint: rrb.Blueprint | None) -> None:
        """The blueprint the file holds once the run completes, in place of the one it was
        opened with (None: keep that one).

        It is written by the compaction of :meth:`close`
        (:func:`~cosim.rerun_compact.compact_recording`); a run that ends with an error or an
        interruption, and a file the compaction leaves as it was (too large, a failure), keep
        the start blueprint. A live viewer keeps the blueprint it was sent.

        Parameters
        ----------
        blueprint : rerun.blueprint.Blueprint or None
            E.g. :func:`cosim.rerun_layouts.final_blueprint`.
        """
        self._final_blueprint = blueprint

    def note_run_error(self, error: BaseException) -> None:
        """Say that the run ended with ``error`` (a failure, an interruption): :meth:`close`
        then keeps the file as it was streamed, without compacting it.

        Parameters
        ----------
        error : BaseException
            What ended the run.
        """
        self._run_error = error

    def close(self, *, compact: bool = True) -> None:
        """Flush, write the file footer and close; idempotent.

        A complete run's file is then compacted (:func:`~cosim.rerun_compact.compact_recording`:
        fewer, bigger chunks, the same data, and the final blueprint of
        :meth:`set_final_blueprint` in place of the start one; replaced atomically, left as
        it was if that fails). It is kept as it was streamed when ``compact`` is False,
        after :meth:`note_run_error`, when ``close`` is called while an exception is being
        handled (the ``with`` block or its owner is left through one), or when no entity has
        more than one chunk of time-indexed data and there is no final blueprint (nothing to
        do).

        Parameters
        ----------
        compact : bool
            Compact the file of a complete run (the default).

        Raises
        ------
        RecordingError
            If rerun fails to flush or close the file.
        """
        if self._closed:
            return
        self._closed = True
        with self._write_errors(), _strict_rerun("RerunRecorder.close"):
            self._rec.flush()
            # Closes the file sink (writing the RRD footer) and any loopback server.
            self._rec.disconnect()
        if not compact or self._run_error is not None or sys.exc_info()[1] is not None:
            return
        final = self._final_blueprint
        if final is not None or max(self._temporal_chunks.values(), default=0) > 1:
            compact_recording(self._path, blueprint=final)

    # -- helpers ------------------------------------------------------------------------

    @contextmanager
    def _write_errors(self) -> Iterator[None]:
        """rerun's file writer stops at a full disk and says only that it shut down (the
        cause goes to its log): a failure with (almost) no room left in the folder is raised
        as what it is, :class:`~cosim.errors.OutputWriteError` with ENOSPC."""
        try:
            yield
        except RecordingError as err:
            try:
                st = os.statvfs(self._path.parent)
                full = st.f_bavail * st.f_frsize < _FULL_BYTES
            except (OSError, AttributeError):
                full = False
            if not full:
                raise
            raise OutputWriteError(
                f"no space left on device writing the recording {self._path} (kept up to "
                "its last whole message)", errno.ENOSPC, str(self._path)) from err

    def _check_open(self) -> None:
        if self._closed:
            raise RecordingError(f"recorder for {self._path} is closed")

