"""Serve a Rerun recording to the web viewer and photograph it with headless Chromium.

Used for README screenshots and for the browser test, which checks that a recording really
shows up in the viewer. The viewer is the `rerun` CLI's own web viewer (`--serve-web`): it
hosts the viewer page over HTTP on one port and a live gRPC proxy on another, which a saved
recording is streamed into; the page is told where the recording is by its `?url=` parameter.

    python -m tangle_viz.viz.webview RECORDING.rrd OUT.png     # screenshot
    python -m tangle_viz.viz.webview RECORDING.rrd --serve     # print the URL, serve until Ctrl-C
"""

from __future__ import annotations

import argparse
import atexit
import ipaddress
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import parse_qs, quote, urlsplit

import cv2
import numpy as np

CHROMIUM = "/usr/bin/chromium"
# Software rendering (SwiftShader via ANGLE) because there is no GPU; no background traffic.
CHROMIUM_ARGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
)
LOCAL_NAMES = {"localhost"}


def rerun_executable() -> Path:
    """The `rerun` CLI of the running Python environment (it sits next to the interpreter)."""
    exe = Path(sys.executable).parent / "rerun"
    if not exe.exists():
        raise FileNotFoundError(f"rerun CLI not found next to {sys.executable} (is rerun-sdk installed?)")
    return exe


def is_loopback(bind: str) -> bool:
    if bind in LOCAL_NAMES:
        return True
    try:
        return ipaddress.ip_address(bind).is_loopback
    except ValueError:
        return False


def _connect_host(bind: str) -> str:
    """The host a local browser uses to reach a server bound to `bind`, formatted for a URL."""
    try:
        addr = ipaddress.ip_address(bind)
    except ValueError:
        return bind  # a host name
    if addr.is_unspecified:  # 0.0.0.0 or :: listen everywhere, including loopback
        return "127.0.0.1"
    return f"[{addr}]" if addr.version == 6 else str(addr)


def free_ports(bind: str, count: int) -> list[int]:
    """`count` distinct ports that are free on `bind` right now (held open together, so distinct)."""
    family = socket.getaddrinfo(bind, 0, type=socket.SOCK_STREAM)[0][0]
    socks = []
    try:
        for _ in range(count):
            s = socket.socket(family, socket.SOCK_STREAM)
            s.bind((bind, 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _address(bind: str) -> str:
    """`bind` as an IP address (rerun's --bind takes no host name): a name is looked up."""
    try:
        ipaddress.ip_address(bind)
        return bind
    except ValueError:
        pass
    try:
        return socket.getaddrinfo(bind, 0, type=socket.SOCK_STREAM)[0][4][0]
    except (OSError, UnicodeError) as e:
        raise ValueError(f"--bind {bind}: no such address ({e})") from None


def viewer_url(host: str, web_port: int, grpc_port: int) -> str:
    """The page to open: the web viewer, told to stream the recording from the gRPC proxy."""
    source = f"rerun+http://{host}:{grpc_port}/proxy"
    return f"http://{host}:{web_port}/?url={quote(source, safe='')}"


def _private_rerun_config(root: Path) -> dict[str, str]:
    """Environment that gives the rerun CLI its own config with usage analytics turned off.

    The CLI otherwise keeps a per-user analytics config and reports usage over the network;
    this run should neither send anything nor change the user's settings.
    """
    config_dir, data_dir = root / "config", root / "data"
    config_file = config_dir / "rerun" / "analytics.json"
    config_file.parent.mkdir(parents=True)
    config_file.write_text(
        json.dumps(
            {
                "analytics_enabled": False,
                "analytics_id": uuid.uuid4().hex,
                "metadata": {},
                "config_file_path": str(config_file),
                "data_dir_path": str(data_dir / "rerun" / "analytics"),
            }
        )
    )
    return {"XDG_CONFIG_HOME": str(config_dir), "XDG_DATA_HOME": str(data_dir)}


@dataclass(eq=False)  # identity semantics: one object per running server
class ServedViewer:
    """A running `rerun --serve-web` serving one recording. Stop it with `.stop()` or `with`."""

    url: str  # open this in a browser
    grpc_url: str  # where the recording is streamed from (also usable by `rerun --connect`)
    web_port: int
    grpc_port: int
    process: subprocess.Popen
    workdir: Path  # private config and the server log
    _stopped: bool = field(default=False, repr=False)

    @property
    def log_path(self) -> Path:
        return self.workdir / "rerun.log"

    def log_tail(self, lines: int = 5) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""

    def stop(self, timeout_s: float = 5.0) -> None:
        """Kill the whole process group: the Python wrapper and the real rerun binary it started."""
        if self._stopped:
            return
        self._stopped = True
        _running.discard(self)
        pgid = self.process.pid  # own session, so the group id is the leader's pid
        members = _group_members(pgid)
        children = [pid for pid in members if pid != pgid]
        deadline = time.monotonic() + timeout_s
        # The binary first: the wrapper then reaps it and exits by itself. Killing the wrapper
        # first would leave the binary to an init that may never reap it (a zombie).
        for pid in children:
            _signal_pid(pid, signal.SIGTERM)
        while children and time.monotonic() < deadline and self.process.poll() is None:
            time.sleep(0.05)
        _signal_group(pgid, signal.SIGTERM)
        while time.monotonic() < deadline and (self.process.poll() is None or _alive(members)):
            time.sleep(0.05)
        if self.process.poll() is None or _alive(members):
            _signal_group(pgid, signal.SIGKILL)
            for pid in _alive(members):
                _signal_pid(pid, signal.SIGKILL)
        try:
            self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            pass
        shutil.rmtree(self.workdir, ignore_errors=True)

    def wait(self) -> None:
        """Block until the server exits (or Ctrl-C)."""
        self.process.wait()

    def __enter__(self) -> ServedViewer:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


# Servers still running when the interpreter exits are stopped then (they run in their own
# process group, so nothing else would end them).
_running: set[ServedViewer] = set()


@atexit.register
def _stop_all() -> None:
    for viewer in list(_running):
        viewer.stop()


def _group_members(pgid: int) -> list[int]:
    """Pids in process group `pgid` (Linux /proc; empty elsewhere, then only the group is signalled)."""
    pids = []
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) "
        if int(fields[2]) == pgid:
            pids.append(int(entry.name))
    return pids


def _alive(pids: list[int]) -> list[int]:
    """The pids that still run (a zombie has finished; its parent just has not reaped it)."""
    out = []
    for pid in pids:
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            continue
        if stat[stat.rindex(")") + 2] != "Z":
            out.append(pid)
    return out


def _signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _signal_pid(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def serve_recording(
    rrd_path,
    port: int | None = None,
    web_port: int | None = None,
    bind: str = "127.0.0.1",
    start_timeout_s: float = 30.0,
) -> ServedViewer:
    """Serve `rrd_path` to the web viewer (None: serve live, for an SDK to stream into
    `.grpc_url`); returns once the viewer page answers.

    `port` is the gRPC port the recording is streamed from, `web_port` the HTTP port of the
    viewer page; free ports are picked when None. Binding anything but loopback makes the
    recording reachable from the network, so that prints a warning.
    """
    rrd = None if rrd_path is None else Path(rrd_path)
    if rrd is not None and not rrd.is_file():
        raise FileNotFoundError(f"no such recording: {rrd}")
    if not is_loopback(bind):
        print(f"warning: the web viewer binds {bind}, so the recording is reachable from the network", file=sys.stderr)
    bind = _address(bind)
    if port is None or web_port is None:
        picked = free_ports(bind, 2)
        port = picked[0] if port is None else port
        web_port = picked[1] if web_port is None else web_port
    host = _connect_host(bind)

    workdir = Path(tempfile.mkdtemp(prefix="tangle-viz-webview-"))
    env = dict(os.environ, **_private_rerun_config(workdir))
    env["BROWSER"] = shutil.which("true") or "/bin/true"  # the CLI would open a browser window
    # a live gRPC proxy; a file is streamed into it below (`rerun --web-viewer FILE` would serve
    # the file itself, but in 0.41 one of its threads then spins at 100% of a core while it runs)
    cmd = [str(rerun_executable()), "--serve-web", "--bind", bind, "--port", str(port)]
    cmd += ["--web-viewer-port", str(web_port)]
    if rrd is not None:  # the proxy keeps what it was sent for viewers yet to come: all of it
        cmd += ["--server-memory-limit", f"{max(1 << 30, 2 * rrd.stat().st_size)}B"]
    with open(workdir / "rerun.log", "wb") as log:
        process = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )
    viewer = ServedViewer(
        url=viewer_url(host, web_port, port),
        grpc_url=f"rerun+http://{host}:{port}/proxy",
        web_port=web_port,
        grpc_port=port,
        process=process,
        workdir=workdir,
    )
    _running.add(viewer)
    try:
        _wait_until_serving(viewer, host, start_timeout_s)
        if rrd is not None:
            stream_file(rrd, viewer.grpc_url)
    except BaseException:
        viewer.stop()
        raise
    return viewer


def stream_file(rrd: Path, grpc_url: str, timeout_s: float = 120.0) -> None:
    """Send the saved recording `rrd` to the live proxy at `grpc_url`: each recording in it under
    its own id, with the file's blueprint as its default blueprint, sent ahead of the data as a
    live run sends it (so that the viewer opens with the saved layout, side panels and all)."""
    import rerun as rr
    import rerun_bindings
    from rerun.chunk import RrdReader

    from tangle_viz.viz.stream import blueprint_stream

    reader = RrdReader(str(rrd))
    blueprints = reader.blueprints()
    for entry in reader.recordings():
        layout = None
        if blueprints:
            bp = blueprint_stream(entry.application_id)
            memory = bp.memory_recording()
            bp.send_chunks(reader.stream(store=blueprints[0]).to_chunks())
            layout = memory.storage
        rec = rr.RecordingStream(entry.application_id, recording_id=entry.recording_id, send_properties=False)
        rerun_bindings.set_sinks([rr.GrpcSink(grpc_url)], default_blueprint=layout, recording=rec.to_native())
        rec.send_chunks(reader.stream(store=entry).to_chunks())
        rec.flush(timeout_sec=timeout_s)
        rec.disconnect()


def serve_live(bind: str = "127.0.0.1", port: int | None = None, web_port: int | None = None) -> ServedViewer:
    """A web viewer with an empty live gRPC proxy: stream a recording to `.grpc_url`."""
    return serve_recording(None, port=port, web_port=web_port, bind=bind)


def _wait_until_serving(viewer: ServedViewer, host: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    page = f"http://{host}:{viewer.web_port}/"
    while True:
        code = viewer.process.poll()
        if code is not None:
            raise RuntimeError(f"rerun exited with code {code}: {viewer.log_tail(1)}")
        if _http_ok(page) and _tcp_open(host.strip("[]"), viewer.grpc_port):
            return
        if time.monotonic() > deadline:
            raise TimeoutError(f"rerun web viewer did not answer on {page} within {timeout_s:.0f} s")
        time.sleep(0.1)


def _http_ok(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=1.0) as response:
            return response.status == 200
    except (urllib.error.URLError, OSError):
        return False


def _tcp_open(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=1.0):
            return True
    except OSError:
        return False


# --- screenshots --------------------------------------------------------------------------------


def looks_drawn(image: np.ndarray, min_std: float = 8.0) -> bool:
    """True once the page shows more than a blank canvas (the viewer paints nothing at first)."""
    return float(image.std()) >= min_std


def _same_frame(a: np.ndarray, b: np.ndarray, max_changed: float = 0.001) -> bool:
    if a.shape != b.shape:
        return False
    changed = np.any(cv2.absdiff(a, b) > 8, axis=2)
    return float(changed.mean()) <= max_changed


def _allowed_hosts(url: str) -> set[str]:
    """The viewer page's host and the host of the recording it streams (`?url=`)."""
    parts = urlsplit(url)
    hosts = {parts.hostname or ""}
    for source in parse_qs(parts.query).get("url", []):
        hosts.add(urlsplit(source).hostname or "")
    return hosts


def screenshot(
    url: str,
    png_path,
    wait_s: float = 45.0,
    size: tuple[int, int] = (1600, 1000),
    ready: Callable[[np.ndarray], bool] | None = None,
    settle_s: float = 3.0,
    poll_s: float = 1.0,
    chromium: str = CHROMIUM,
) -> bool:
    """Open `url` in headless Chromium, wait for the viewer to show data, save a PNG of the page.

    Screenshots are taken every `poll_s` until the page shows content (not a blank canvas) and
    then `ready(image)` (BGR array) holds, or, without `ready`, the picture has not changed for
    `settle_s`. Returns whether that happened within `wait_s`; the last screenshot is saved either
    way (software rendering needs some 15-40 s before the viewer shows anything).
    Requests to hosts other than the viewer's are blocked: the page would otherwise fetch fonts,
    examples and telemetry from the internet.
    """
    from playwright.sync_api import Error as PlaywrightError  # optional dependency: import lazily
    from playwright.sync_api import sync_playwright

    if not Path(chromium).exists():
        raise FileNotFoundError(f"chromium not found at {chromium}")
    allowed = _allowed_hosts(url)

    def only_local(route):
        target = urlsplit(route.request.url)
        if target.hostname in allowed:
            route.continue_()
        elif target.path.endswith("examples_manifest.json"):
            # an empty example list instead of a failed fetch, which shows an error toast
            route.fulfill(
                status=200, content_type="application/json", body="[]", headers={"Access-Control-Allow-Origin": "*"}
            )
        else:
            route.abort()

    start = time.monotonic()
    deadline = start + wait_s
    last_png, last_image, unchanged_since, done = None, None, None, False
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=list(CHROMIUM_ARGS), headless=True)
        try:
            context = browser.new_context(viewport={"width": size[0], "height": size[1]})
            context.route("**/*", only_local)
            page = context.new_page()
            page.goto(url, wait_until="load", timeout=wait_s * 1000)
            while not done:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                try:
                    # blocks while the viewer compiles shaders in software, which can take long
                    png = page.screenshot(timeout=max(remaining, 1.0) * 1000)
                except PlaywrightError:
                    break
                now = time.monotonic()
                image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
                if last_image is None or not _same_frame(image, last_image):
                    unchanged_since = now
                last_png, last_image = png, image
                if looks_drawn(image):
                    done = ready(image) if ready is not None else now - unchanged_since >= settle_s
                if not done:
                    time.sleep(poll_s)
        finally:
            browser.close()
    if last_png is not None:
        _write_atomically(Path(png_path), last_png)
    return done


def _write_atomically(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def screenshot_recording(rrd_path, png_path, *, bind: str = "127.0.0.1", **screenshot_kw) -> bool:
    """Serve `rrd_path`, screenshot it (see `screenshot` for the keywords), always stop the server."""
    with serve_recording(rrd_path, bind=bind) as viewer:
        return screenshot(viewer.url, png_path, **screenshot_kw)


# --- command line -------------------------------------------------------------------------------


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, e.g. 1600x1000, got {text!r}") from None
    if not (64 <= w <= 8192 and 64 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"size {w}x{h} out of range 64..8192")
    return w, h


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text}")
    return value


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage block
        self.exit(2, f"{self.prog}: error: {message}\n")


def main(argv=None) -> int:
    parser = _Parser(
        prog="python -m tangle_viz.viz.webview",
        description="Screenshot a Rerun recording in the web viewer (headless Chromium).",
    )
    parser.add_argument("recording", help="a .rrd file")
    parser.add_argument("out", nargs="?", help="PNG to write")
    parser.add_argument("--serve", action="store_true", help="only serve: print the viewer URL, wait for Ctrl-C")
    parser.add_argument("--wait", type=_positive, default=60.0, help="seconds to wait for the viewer (default 60)")
    parser.add_argument(
        "--settle",
        type=_positive,
        default=3.0,
        help="seconds the picture must stay unchanged before it is taken (default 3)",
    )
    parser.add_argument("--size", type=_size, default=(1600, 1000), help="page size WIDTHxHEIGHT (default 1600x1000)")
    parser.add_argument("--bind", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    args = parser.parse_args(argv)

    rrd = Path(args.recording)
    if not rrd.is_file():
        parser.error(f"no such recording: {rrd}")
    with open(rrd, "rb") as f:
        if not f.read(4).startswith(b"RRF"):
            parser.error(f"not a Rerun .rrd recording: {rrd}")
    if not args.serve:
        if args.out is None:
            parser.error("give an output PNG, or --serve")
        out = Path(args.out)
        if out.suffix.lower() != ".png":
            parser.error(f"output must be a .png file: {out}")
        if not out.parent.is_dir():
            parser.error(f"output folder does not exist: {out.parent}")

    # a plain `kill` must also stop the rerun server, which runs in its own process group
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    try:
        if args.serve:
            with serve_recording(rrd, bind=args.bind) as viewer:
                print(viewer.url, flush=True)
                while viewer.process.poll() is None:
                    time.sleep(0.5)
                print(f"{parser.prog}: error: rerun stopped: {viewer.log_tail(1)}", file=sys.stderr)
                return 1
        tmp = out.with_name(f".{out.stem}.{os.getpid()}.partial.png")
        try:
            ok = screenshot_recording(rrd, tmp, bind=args.bind, wait_s=args.wait, size=args.size, settle_s=args.settle)
            if not ok:
                print(
                    f"{parser.prog}: error: the viewer showed no settled picture within {args.wait:g} s",
                    file=sys.stderr,
                )
                return 1
            os.replace(tmp, out)
        finally:
            tmp.unlink(missing_ok=True)
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # one line for the user, no traceback
        print(f"{parser.prog}: error: {' '.join(str(exc).split()) or type(exc).__name__}", file=sys.stderr)
        return 1
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
