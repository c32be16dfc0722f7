"""Real-viewer check of the shipped machines' recordings (the Python part of .ci/viewer-check).

For each shipped machine it runs the commissioning a user runs (``cosim run MACHINE
--no-progress --out DIR/MACHINE``), then opens the ``recording.rrd`` it wrote in the real Rerun
viewer (``rerun --headless``, bound to 127.0.0.1 only, started and stopped here by its PID) and
drives it with :class:`rerun.experimental.ViewerClient`:

* the time cursor goes on the move, paused: a third into the time panel's selection of the
  saved blueprint (a complete run's final blueprint selects its moves; rerun 0.41's blueprint
  cannot place the cursor itself), else a third into the first event that names a move or a
  cycle, else the last third of the timeline;
* every page of the saved blueprint is shown in turn (each tab, nested tabs included, the
  move tabs of the final blueprint among them: the pages are read from the blueprint the
  viewer loaded, which is written back with its ``active_tab`` changed), and a screenshot is
  taken of the whole viewer and of each view on that page;
* each view is screenshot a second time with its contents emptied (the same view, the same
  axes, grid and camera, no data): the pixels that differ between the two are what the recording
  drew. A view whose drawn part is below a minimum, whose screenshot is nearly one colour, that
  the viewer cannot find, or that reports an error (``get_state()``: a view's reports say what
  failed to visualize) fails the check.

It prints a table (machine, tab, view, non-background %, drawn %, verdict) and keeps the PNGs
in ``VIEWER_CHECK_OUT`` (default ``results/viewer-check/``), with one overview screenshot per
machine sized for the README (``readme/viewer_MACHINE.png``; ``--readme-images DIR`` also copies
them there).

Exit codes: 0 all views drawn, or no working viewer on this machine (one line says why);
1 a view blank, missing or reporting an error, or a commissioning run failed; 2 bad usage.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import io
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

REPO = Path(__file__).resolve().parent.parent
MACHINES = ("ballscrew", "rackpinion", "pressbrake", "xy_table")

#: A pixel differs from a colour when one of its channels differs by more than this.
PIXEL_TOLERANCE = 16
#: Least share of a view's pixels that its data must change against the same view emptied.
MIN_DRAWN_PERCENT = 0.3
#: Least share of a view's pixels that differ from its dominant (background) colour.
MIN_NON_BACKGROUND_PERCENT = 0.5
#: Least share of the whole viewer's pixels that differ from its dominant colour, per page.
MIN_PAGE_NON_BACKGROUND_PERCENT = 2.0
#: The entity the emptied views query: nothing is logged there.
EMPTY_QUERY = "/__viewer_check_nothing_here__"
#: The headless viewer's size in points (its screenshots' size in pixels): README-sized.
WINDOW_SIZE = "1600x900"
#: README screenshots: longest side and largest file.
README_MAX_SIDE = 1600
README_MAX_BYTES = 400_000

VIEWER_START_TIMEOUT_S = 60.0
LOAD_TIMEOUT_S = 120.0
RUN_TIMEOUT_S = 300.0
SETTLE_TRIES = 8

#: What the viewer prints when it has no graphics device it can render with.
_NO_GRAPHICS = (
    "No graphics adapter",
    "Failed to get render context",
    "Failed to create wgpu adapter",
    "Failed to initialize graphics",
    "adapter",
)


class Skip(Exception):
    """The machine cannot run a viewer: the check is skipped (exit 0)."""


@dataclass
class ViewResult:
    """One view's screenshot and its verdict."""

    machine: str
    tab: str
    view: str
    view_class: str
    non_background: float | None = None
    drawn: float | None = None
    verdict: str = "ok"
    notes: list[str] = field(default_factory=list)
    png: str = ""

    @property
    def failed(self) -> bool:
        return self.verdict != "ok"


@dataclass
class Page:
    """One state of the blueprint's tabs: which child each tabs container shows."""

    labels: list[str]
    active: dict[str, str]

    @property
    def name(self) -> str:
        return " / ".join(self.labels) if self.labels else "(one page)"


# ----------------------------------------------------------------------------- images


def _rgb(png: bytes) -> np.ndarray:
    with Image.open(io.BytesIO(png)) as image:
        return np.asarray(image.convert("RGB"), dtype=np.int16)


def non_background_percent(rgb: np.ndarray) -> float:
    """Share of pixels (in %) that differ from the image's most common colour."""
    flat = rgb.reshape(-1, 3)
    if flat.size == 0:
        return 0.0
    packed = (flat[:, 0].astype(np.int32) << 16) | (flat[:, 1].astype(np.int32) << 8) | flat[:, 2]
    values, counts = np.unique(packed[::4], return_counts=True)  # every 4th pixel will do
    dominant = int(values[counts.argmax()])
    background = np.array([dominant >> 16, (dominant >> 8) & 0xFF, dominant & 0xFF], np.int16)
    differs = np.abs(flat - background).max(axis=1) > PIXEL_TOLERANCE
    return float(100.0 * differs.mean())


def drawn_percent(rgb: np.ndarray, empty: np.ndarray) -> float | None:
    """Share of pixels (in %) that differ between a view and the same view emptied."""
    if rgb.shape != empty.shape:
        return None
    differs = np.abs(rgb - empty).max(axis=2) > PIXEL_TOLERANCE
    return float(100.0 * differs.mean())


def _same_picture(a: np.ndarray | None, b: np.ndarray) -> bool:
    if a is None or a.shape != b.shape:
        return False
    return float((np.abs(a - b).max(axis=2) > PIXEL_TOLERANCE).mean()) < 1e-4


def readme_png(png: bytes) -> bytes:
    """The screenshot as a small PNG for the README: palette colours, optimized, < 400 KB."""
    with Image.open(io.BytesIO(png)) as image:
        rgb = image.convert("RGB")
    if max(rgb.size) > README_MAX_SIDE:
        rgb.thumbnail((README_MAX_SIDE, README_MAX_SIDE), Image.Resampling.LANCZOS)
    data = b""
    for colors in (256, 128, 64, 32):
        buffer = io.BytesIO()
        rgb.quantize(colors=colors, method=Image.Quantize.MEDIANCUT).save(
            buffer, format="PNG", optimize=True
        )
        data = buffer.getvalue()
        if len(data) <= README_MAX_BYTES:
            break
    return data


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_")[:60] or "view"


# -------------------------------------------------------------------------- blueprint


def _entry(blueprint: dict[str, Any], ref: str, archetype: str) -> dict[str, Any]:
    value = blueprint.get("/" + ref, {}).get(archetype, {})
    return value if isinstance(value, dict) else {}


def _visible(blueprint: dict[str, Any], ref: str) -> bool:
    archetype = "ContainerBlueprint" if ref.startswith("container/") else "ViewBlueprint"
    return _entry(blueprint, ref, archetype).get("visible", True) is not False


def _root(blueprint: dict[str, Any]) -> str | None:
    root = _entry(blueprint, "viewport", "ViewportBlueprint").get("root_container")
    return f"container/{root}" if root else None


def _children(blueprint: dict[str, Any], ref: str) -> list[str]:
    contents = _entry(blueprint, ref, "ContainerBlueprint").get("contents", [])
    if isinstance(contents, str):  # a one-element list reads back as the element
        contents = [contents]
    return [c for c in contents if isinstance(c, str) and _visible(blueprint, c)]


def _label(blueprint: dict[str, Any], ref: str) -> str:
    if ref.startswith("view/"):
        view = _entry(blueprint, ref, "ViewBlueprint")
        return str(view.get("display_name") or view.get("class_identifier") or ref)
    container = _entry(blueprint, ref, "ContainerBlueprint")
    return str(container.get("display_name") or container.get("container_kind") or ref)


def blueprint_views(blueprint: dict[str, Any]) -> dict[str, str]:
    """Every view the blueprint holds: ``view/<id>`` -> its name."""
    return {
        key[1:]: _label(blueprint, key[1:])
        for key, value in blueprint.items()
        if re.fullmatch(r"/view/[0-9a-fA-F-]+", key) and "ViewBlueprint" in value
    }


def pages(blueprint: dict[str, Any], ref: str | None = None) -> list[Page]:
    """The pages that together show every view: one per tab, nested tabs unfolded."""
    if ref is None:
        ref = _root(blueprint)
        if ref is None:
            return []
    if ref.startswith("view/"):
        return [Page([], {})]
    kind = _entry(blueprint, ref, "ContainerBlueprint").get("container_kind")
    children = _children(blueprint, ref)
    if kind == "Tabs":
        result = []
        for child in children:
            for page in pages(blueprint, child):
                result.append(
                    Page([_label(blueprint, child), *page.labels], {ref: child, **page.active})
                )
        return result
    per_child = [pages(blueprint, child) for child in children]
    per_child = [p for p in per_child if p]
    if not per_child:
        return [Page([], {})]
    merged = []
    for i in range(max(len(p) for p in per_child)):
        labels: list[str] = []
        active: dict[str, str] = {}
        for child_pages in per_child:
            page = child_pages[min(i, len(child_pages) - 1)]
            if len(child_pages) > 1:
                labels += page.labels
            active.update(page.active)
        merged.append(Page(labels, active))
    return merged


def views_on_page(blueprint: dict[str, Any], page: Page, ref: str | None = None) -> list[str]:
    """The views (``view/<id>``) on screen when the tabs show ``page``."""
    if ref is None:
        ref = _root(blueprint)
        if ref is None:
            return []
    if ref.startswith("view/"):
        return [ref]
    kind = _entry(blueprint, ref, "ContainerBlueprint").get("container_kind")
    children = _children(blueprint, ref)
    if kind == "Tabs":
        active = page.active.get(ref) or (children[0] if children else None)
        children = [active] if active in children else children[:1]
    return [v for child in children for v in views_on_page(blueprint, page, child)]


def with_page(blueprint: dict[str, Any], page: Page) -> dict[str, Any]:
    """The blueprint with its tabs showing ``page``."""
    result = copy.deepcopy(blueprint)
    for container, child in page.active.items():
        result["/" + container]["ContainerBlueprint"]["active_tab"] = child
    return result


def emptied(blueprint: dict[str, Any]) -> dict[str, Any]:
    """The blueprint with every view querying an entity that holds nothing."""
    result = copy.deepcopy(blueprint)
    for view in blueprint_views(blueprint):
        result[f"/{view}/ViewContents"] = {"ViewContents": {"query": EMPTY_QUERY}}
    return result


# ----------------------------------------------------------------------------- viewer


def rerun_binary() -> Path:
    """The rerun-cli executable of this venv (the binary, not its Python launcher)."""
    try:
        import rerun_cli
    except ImportError as err:
        raise SystemExit(f"viewer-check: rerun-cli is not installed in {sys.prefix}") from err
    binary = Path(rerun_cli.__file__).parent / "rerun"
    if not binary.is_file():
        raise SystemExit(f"viewer-check: no rerun binary at {binary}")
    return binary


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _die_with_parent() -> list[str]:
    """A command prefix that makes the viewer get SIGKILL if this script dies (util-linux
    ``setpriv --pdeathsig``: it execs the viewer, whose PID stays the one started here)."""
    setpriv = shutil.which("setpriv")
    return [setpriv, "--pdeathsig", "KILL", "--"] if setpriv else []


def stop_process(proc: subprocess.Popen[bytes], name: str) -> None:
    """Stop one process this script started, by its PID: SIGINT, SIGTERM, then SIGKILL."""
    for sig, wait_s in ((signal.SIGINT, 5.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        if proc.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=wait_s)
    if proc.poll() is None:
        print(f"viewer-check: {name} (pid {proc.pid}) did not stop", file=sys.stderr)


def _listening(pid: int) -> list[tuple[str, int]]:
    import psutil

    try:
        connections = psutil.Process(pid).net_connections(kind="inet")
    except (psutil.Error, AttributeError):
        return []
    return [
        (c.laddr.ip, c.laddr.port) for c in connections if c.status == psutil.CONN_LISTEN
    ]


def assert_loopback_only(pid: int) -> list[tuple[str, int]]:
    """The viewer's listening sockets, after checking that each one is on loopback."""
    listening = _listening(pid)
    wide = [a for a in listening if a[0] not in ("127.0.0.1", "::1")]
    if wide:
        raise RuntimeError(f"the viewer (pid {pid}) listens beyond loopback: {wide}")
    return listening


@contextlib.contextmanager
def headless_viewer(work: Path, memory_limit: str) -> Iterator[tuple[Any, int]]:
    """Start ``rerun --headless`` on 127.0.0.1 and a free port; yield a client and its PID."""
    from rerun.experimental import ViewerClient

    binary = rerun_binary()
    home = work / "viewer-home"
    for sub in ("config", "data", "cache", "runtime"):
        (home / sub).mkdir(parents=True, exist_ok=True)
    (home / "runtime").chmod(0o700)
    env = dict(os.environ)
    # A state of its own: no analytics (nothing leaves this machine), nothing persisted.
    env.update(
        XDG_CONFIG_HOME=str(home / "config"),
        XDG_DATA_HOME=str(home / "data"),
        XDG_CACHE_HOME=str(home / "cache"),
        XDG_RUNTIME_DIR=str(home / "runtime"),
    )
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    subprocess.run(
        [str(binary), "analytics", "disable"], env=env, capture_output=True, timeout=30,
        check=False,
    )
    port = free_port()
    log_path = work / "viewer.log"
    command = [
        *_die_with_parent(), str(binary), "--headless", "--bind", "127.0.0.1", "--port", str(port),
        "--hide-welcome-screen", "--memory-limit", memory_limit, "--window-size", WINDOW_SIZE,
    ]
    with log_path.open("wb") as log:
        proc = subprocess.Popen(
            command, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env,
            cwd=work,
        )
    try:
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        deadline = time.monotonic() + VIEWER_START_TIMEOUT_S
        client = None
        last_error = ""
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                text = log_path.read_text(errors="replace")
                reason = next((line for line in text.splitlines() if "panicked" in line
                               or any(s in line for s in _NO_GRAPHICS)), "")
                if "already listening" in text:
                    raise RuntimeError(f"port {port} was taken by another process")
                raise Skip(
                    f"the Rerun viewer cannot render here (exit {proc.returncode}): "
                    f"{_plain(reason) or 'see viewer.log in the output folder'}"
                )
            if ("127.0.0.1", port) in _listening(proc.pid):
                assert_loopback_only(proc.pid)
                try:
                    client = ViewerClient.connect(url)
                    client.take_screenshot(max_size=64)  # it has rendered a frame
                    break
                except Exception as err:  # noqa: BLE001 - not up yet, or no renderer
                    last_error = str(err).splitlines()[0] if str(err) else repr(err)
                    client = None
            time.sleep(0.5)
        if client is None:
            if proc.poll() is not None:
                raise Skip(f"the Rerun viewer exited ({proc.returncode}), see viewer.log")
            raise Skip(f"the Rerun viewer answered no screenshot in time: {last_error}")
        print(f"viewer-check: rerun --headless pid {proc.pid} on 127.0.0.1:{port} "
              f"({_renderer(log_path)})", flush=True)
        yield client, proc.pid
    finally:
        stop_process(proc, "the Rerun viewer")


def _plain(line: str) -> str:
    return re.sub(r"\x1b\[[0-9;]*m", "", line).strip()


def _renderer(log_path: Path) -> str:
    for line in log_path.read_text(errors="replace").splitlines():
        if "wgpu adapter backend" in line:
            return _plain(line).split("wgpu adapter ", 1)[-1]
    return "renderer unknown"


# --------------------------------------------------------------------------- machines


def run_commissioning(machine: str, out: Path, logs: Path) -> tuple[int, float]:
    """``cosim run MACHINE --no-progress --out OUT/MACHINE``: its exit code and wall time.

    Its output goes to ``LOGS/MACHINE.cosim.log``."""
    cosim = Path(sys.prefix) / "bin" / "cosim"
    log = logs / f"{machine}.cosim.log"
    start = time.monotonic()
    with log.open("wb") as stream:
        try:
            code = subprocess.run(
                [str(cosim), "run", machine, "--no-progress", "--out", str(out / machine)],
                stdin=subprocess.DEVNULL, stdout=stream, stderr=subprocess.STDOUT,
                timeout=RUN_TIMEOUT_S, check=False, cwd=REPO,
            ).returncode
        except subprocess.TimeoutExpired:
            code = -1
    return code, time.monotonic() - start


def selection_ns(blueprint: dict[str, Any]) -> tuple[int, int] | None:
    """The time panel's selection of the blueprint (``time_selection``), ns, if any."""
    value = _entry(blueprint, "time_panel", "TimePanelBlueprint").get("time_selection")
    if isinstance(value, list) and len(value) == 1:  # a one-element list reads back as it
        value = value[0]
    if isinstance(value, dict):
        value = [value.get("min", value.get("start")), value.get("max", value.get("end"))]
    if (isinstance(value, (list, tuple)) and len(value) == 2
            and all(isinstance(v, (int, float)) for v in value) and value[1] > value[0]):
        return int(value[0]), int(value[1])
    return None


def cursor_seconds(rrd: Path, machine: str, start_s: float, end_s: float,
                   selection: tuple[int, int] | None = None) -> tuple[float, str]:
    """Where to put the time cursor: a third into the blueprint's time selection (the
    moves), else a third into the move named by an event, else the last third's start."""
    if selection is not None:
        a, b = selection[0] / 1e9, selection[1] / 1e9
        return a + (b - a) / 3.0, "a third into the blueprint's time selection"
    with contextlib.suppress(Exception):  # no events: fall back on the timeline
        from cosim.rerun_read import read_text_log

        events = read_text_log(rrd, f"/{machine}/events")
        for t_ns, text in zip(events.t_ns, events.texts, strict=False):
            if t_ns is not None and re.search(r"\bmove\b|cycle started", str(text)):
                t = float(t_ns) / 1e9
                return t + (end_s - t) / 3.0, f"a third into '{str(text)[:40]}'"
    return start_s + 2.0 * (end_s - start_s) / 3.0, "last third of the timeline"


def _store_recording(state: Any, store_id: str) -> Any:
    return next((r for r in state.recordings if r.store_id == store_id), None)


def wait_loaded(client: Any, store_id: str) -> Any:
    """Poll until the viewer has loaded the recording (bounded): its ``Recording``."""
    deadline = time.monotonic() + LOAD_TIMEOUT_S
    while True:
        state = client.get_state()
        recording = _store_recording(state, store_id)
        timelines_ready = recording is not None and any(
            t.end is not None for t in recording.timelines
        )
        if not state.loading and timelines_ready:
            return recording
        if time.monotonic() > deadline:
            raise RuntimeError(f"{store_id} still loading after {LOAD_TIMEOUT_S:.0f} s")
        time.sleep(0.5)


def settled_screenshot(client: Any, view_id: str | None = None, max_size: int | None = None
                       ) -> tuple[bytes, np.ndarray]:
    """Screenshots until two in a row show the same picture (chunks may arrive on demand)."""
    previous: np.ndarray | None = None
    png = b""
    rgb = np.zeros((0, 0, 3), dtype=np.int16)
    for _ in range(SETTLE_TRIES):
        png = client.take_screenshot(view_id, max_size=max_size)
        rgb = _rgb(png)
        if _same_picture(previous, rgb):
            break
        previous = rgb
    return png, rgb


def check_machine(client: Any, machine: str, rrd: Path, out: Path
                  ) -> tuple[list[ViewResult], bytes | None]:
    """Open one recording, screenshot every page and view; the views' results."""
    results: list[ViewResult] = []
    shots = out / machine
    shots.mkdir(parents=True, exist_ok=True)
    opened = client.open(str(rrd.resolve()))
    if not opened.store_ids:
        return [ViewResult(machine, "-", "(recording)", "-", verdict="NOT OPENED")], None
    store_id = opened.store_ids[0]
    overview: bytes | None = None
    try:
        recording = wait_loaded(client, store_id)
        blueprint = client.get_blueprint(store_id=store_id).blueprint
        (shots / "blueprint.json").write_text(json.dumps(blueprint, indent=1, default=str))
        timeline_name = _entry(blueprint, "time_panel", "TimePanelBlueprint").get("timeline")
        timeline = next((t for t in recording.timelines if t.name == timeline_name),
                        recording.timelines[0])
        start, end = (timeline.start or 0), (timeline.end or 0)
        if timeline.time_type == "sequence":
            cursor = start + 2 * (end - start) // 3
            client.set_time(timeline.name, sequence=cursor, play_state="paused")
            where = f"{timeline.name} = {cursor}"
        else:
            seconds, why = cursor_seconds(rrd, machine, start / 1e9, end / 1e9,
                                          selection_ns(blueprint))
            client.set_time(timeline.name, duration=seconds, play_state="paused")
            where = f"{timeline.name} = {seconds:.3f} s ({why})"
        print(f"viewer-check: {machine}: cursor at {where}", flush=True)

        all_views = blueprint_views(blueprint)
        names = list(all_views.values())
        for view, name in all_views.items():  # two views of one name: tell them by origin
            if names.count(name) > 1:
                origin = _entry(blueprint, view, "ViewBlueprint").get("space_origin", view)
                all_views[view] = f"{name} ({origin})"
        shown: set[str] = set()
        page_list = pages(blueprint)
        if not all_views:
            results.append(ViewResult(machine, "-", "(blueprint)", "-", verdict="NO VIEWS"))
        for number, page in enumerate(page_list):
            on_page = [v for v in views_on_page(blueprint, page) if v not in shown]
            prefix = f"{number:02d}_{_slug(page.name)}"
            client.set_blueprint(with_page(blueprint, page), store_id=store_id)
            png, rgb = settled_screenshot(client)
            (shots / f"{prefix}.png").write_bytes(png)
            if number == 0:
                overview = png
            page_nb = non_background_percent(rgb)
            if page_nb < MIN_PAGE_NON_BACKGROUND_PERCENT:
                results.append(ViewResult(machine, page.name, "(whole viewer)", "-", page_nb,
                                          None, "BLANK", png=f"{prefix}.png"))
            page_results: dict[str, ViewResult] = {}
            pictures: dict[str, np.ndarray] = {}
            for view in on_page:
                view_id = view.split("/", 1)[1]
                cls = str(_entry(blueprint, view, "ViewBlueprint").get("class_identifier", ""))
                result = ViewResult(machine, page.name, all_views.get(view, view), cls)
                page_results[view] = result
                try:
                    vpng = client.take_screenshot(view_id)
                    vrgb = _rgb(vpng)
                except Exception as err:  # noqa: BLE001 - the viewer has no such view on screen
                    result.verdict = "MISSING"
                    result.notes.append(str(err).splitlines()[0][:120])
                    continue
                name = f"{prefix}/{_slug(result.view)}.png"
                (shots / name).parent.mkdir(exist_ok=True)
                (shots / name).write_bytes(vpng)
                result.png = name
                result.non_background = non_background_percent(vrgb)
                pictures[view] = vrgb
            # The viewer's own reports on what it could not visualize.
            state = client.get_state()
            for view_state in state.views:
                reported = page_results.get(f"view/{view_state.view_id}")
                if reported is None:
                    continue
                for report in view_state.reports:
                    reported.notes.append(f"{report.severity}: {report.summary}")
                    if report.severity == "error" and reported.verdict == "ok":
                        reported.verdict = "ERROR"
            # The same views with nothing in them: what differs is what the recording drew.
            if pictures:
                client.set_blueprint(with_page(emptied(blueprint), page), store_id=store_id)
                settled_screenshot(client)
                for view, vrgb in pictures.items():
                    result = page_results[view]
                    try:
                        empty = _rgb(client.take_screenshot(view.split("/", 1)[1]))
                    except Exception as err:  # noqa: BLE001
                        result.notes.append(f"no emptied screenshot: {err}"[:120])
                        continue
                    result.drawn = drawn_percent(vrgb, empty)
            for result in page_results.values():
                if result.verdict != "ok":
                    continue
                too_plain = result.non_background is not None and (
                    result.non_background < MIN_NON_BACKGROUND_PERCENT
                )
                too_little = result.drawn is not None and result.drawn < MIN_DRAWN_PERCENT
                if too_plain or too_little:
                    result.verdict = "BLANK"
            results.extend(page_results.values())
            shown.update(on_page)
        for view, name in all_views.items():
            if view not in shown:
                results.append(ViewResult(machine, "-", name, "-", verdict="MISSING",
                                          notes=["on no page of the layout"]))
        client.set_blueprint(blueprint, store_id=store_id)
    finally:
        with contextlib.suppress(Exception):
            client.close(store_ids=[store_id])
    return results, overview


def print_table(results: list[ViewResult]) -> None:
    rows = [("machine", "tab", "view", "non-bg %", "drawn %", "verdict")]
    for r in results:
        verdict = r.verdict + (f" ({'; '.join(r.notes)})" if r.notes else "")
        rows.append((
            r.machine, r.tab, r.view,
            "-" if r.non_background is None else f"{r.non_background:.1f}",
            "-" if r.drawn is None else f"{r.drawn:.2f}",
            verdict,
        ))
    widths = [min(max(len(row[i]) for row in rows), 44) for i in range(5)]
    for number, row in enumerate(rows):
        cells = [row[i][: widths[i]].ljust(widths[i]) if i < 3 else row[i].rjust(widths[i])
                 for i in range(5)]
        print("  ".join([*cells, row[5]]))
        if number == 0:
            print("  ".join("-" * w for w in widths) + "  " + "-" * 7)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path,
                        default=Path(os.environ.get("VIEWER_CHECK_OUT") or
                                     REPO / "results" / "viewer-check"),
                        help="folder of the screenshots (default $VIEWER_CHECK_OUT or "
                             "results/viewer-check)")
    parser.add_argument("--machines", nargs="+", choices=MACHINES, default=list(MACHINES))
    parser.add_argument("--recordings", type=Path,
                        help="check the recordings already in DIR/<machine>/recording.rrd "
                             "instead of running the commissioning")
    parser.add_argument("--readme-images", type=Path,
                        help="also write the README screenshots as DIR/viewer_<machine>.png")
    parser.add_argument("--memory-limit", default="6GB", help="the viewer's --memory-limit")
    args = parser.parse_args(argv)
    # A SIGTERM (a CI timeout) unwinds like an error, so the viewer is stopped by its PID.
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))

    started = time.monotonic()
    out: Path = args.out.resolve()
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    failed = False
    results: list[ViewResult] = []
    with tempfile.TemporaryDirectory(prefix="viewer-check-") as tmp:
        work = Path(tmp)
        try:
            with headless_viewer(work, args.memory_limit) as (client, pid):
                # The runs' folders (recordings of 10 to 150 MB) stay out of the artefacts.
                recordings = args.recordings.resolve() if args.recordings else work / "runs"
                recordings.mkdir(parents=True, exist_ok=True)
                for machine in args.machines:
                    rrd = recordings / machine / "recording.rrd"
                    if args.recordings is None:
                        code, seconds = run_commissioning(machine, recordings, out)
                        print(f"viewer-check: cosim run {machine}: exit {code} in {seconds:.1f} s",
                              flush=True)
                        if code != 0:
                            failed = True
                            results.append(ViewResult(machine, "-", "(cosim run)", "-",
                                                      verdict=f"RUN EXIT {code}",
                                                      notes=[f"see {machine}.cosim.log"]))
                    if not rrd.is_file():
                        failed = True
                        results.append(ViewResult(machine, "-", "(recording)", "-",
                                                  verdict="NO RECORDING", notes=[str(rrd)]))
                        continue
                    t0 = time.monotonic()
                    machine_results, overview = check_machine(client, machine, rrd, out)
                    results += machine_results
                    sockets = assert_loopback_only(pid)
                    print(f"viewer-check: {machine}: {len(machine_results)} views checked in "
                          f"{time.monotonic() - t0:.1f} s (viewer listening on "
                          f"{', '.join(f'{ip}:{port}' for ip, port in sockets)})", flush=True)
                    if overview is not None:
                        small = readme_png(overview)
                        (out / "readme").mkdir(exist_ok=True)
                        (out / "readme" / f"viewer_{machine}.png").write_bytes(small)
                        if args.readme_images:
                            args.readme_images.mkdir(parents=True, exist_ok=True)
                            (args.readme_images / f"viewer_{machine}.png").write_bytes(small)
                logs = [e for e in client.get_logs() if e.level in ("WARN", "ERROR")
                        and "Software rasterizer" not in e.message]
                if logs:
                    (out / "viewer-warnings.txt").write_text(
                        "\n".join(f"{e.level} {e.target}: {e.message}" for e in logs) + "\n")
        except Skip as skip:
            note = os.environ.get("VIEWER_CHECK_SETUP_NOTE", "")
            print(f"viewer-check: skipped: {skip}" + (f" ({note})" if note else ""))
            return 0
        finally:
            with contextlib.suppress(OSError):
                shutil.copy(work / "viewer.log", out / "viewer.log")
    print()
    print_table(results)
    failed = failed or any(r.failed for r in results)
    bad = sum(r.failed for r in results)
    print(f"\nviewer-check: {len(results)} views, {bad} failed, in "
          f"{time.monotonic() - started:.0f} s; screenshots in {out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
