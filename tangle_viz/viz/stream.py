"""Where recordings go: a file (written atomically), a live web viewer, a native viewer or a
running viewer's URL. One `RecordingStream` per output (`Stream`, a context manager: the file
appears when the block ends, and not at all when it fails); one trace logger per image, of the
image's method (`logger_for`)."""

from __future__ import annotations

import os
import select
import socket
import sys
import threading
import urllib.parse
from pathlib import Path

import rerun as rr
import rerun_bindings

from tangle_viz.errors import UsageError
from tangle_viz.imageio import Output
from tangle_viz.viz.blueprint import blueprint_for, detector_blueprint
from tangle_viz.viz.log import TraceLogger, log_static_styling
from tangle_viz.viz.log_paper import PaperLogger
from tangle_viz.viz.log_strands import StrandsLogger

APP_ID = "tangle-viz"
RECORDINGS = Path("recordings")
LOGGERS = {"paper": PaperLogger, "strands": StrandsLogger}  # method -> its trace logger


def logger_for(method: str) -> type[TraceLogger]:
    """The trace logger class of a method of `detector.METHODS`."""
    return LOGGERS[method]


class _SinkPipe:
    """A pipe that rerun's FileSink writes the recording into, and a thread copying it to the
    output file. rerun's own file writer stops at its first write error (disk full, file too
    large) and the stream's flush then waits for it forever, deaf to signals; here the pipe is
    always drained, and the first write error is kept for `finish` to raise."""

    def __init__(self, out: Output):
        self.out, self.error, self.dropping = out, None, False
        try:
            self.fd = os.open(out.path, os.O_WRONLY | getattr(os, "O_CLOEXEC", 0))  # a FIFO waits for its reader
            os.set_blocking(self.fd, False)  # a FIFO's reader that stops reading must not hold `drop` up
        except OSError as e:
            raise OSError(e.errno, e.strerror, str(out.name)) from None
        self.read_end, self.write_end = os.pipe()
        self.sink_path = f"/dev/fd/{self.write_end}"  # rerun opens its own descriptor of the pipe
        self.thread = threading.Thread(target=self._copy, name="recording-writer", daemon=True)
        self.thread.start()

    def drop(self) -> None:
        """The recording is not wanted: stop writing it, only drain the pipe (so that rerun's
        flush ends even when a FIFO's reader stopped reading)."""
        self.dropping = True

    def _copy(self) -> None:
        while chunk := os.read(self.read_end, 1 << 16):
            view = memoryview(chunk)
            while view and self.error is None and not self.dropping:
                try:
                    view = view[os.write(self.fd, view) :]
                except BlockingIOError:  # a FIFO whose reader is behind: wait, looking at `dropping`
                    writable = select.poll()
                    writable.register(self.fd, select.POLLOUT)
                    writable.poll(250)
                except OSError as e:
                    self.error = e  # keep draining the pipe: rerun must never block on it
        os.close(self.read_end)

    def finish(self) -> None:
        """After the sink closed: wait for the last bytes, close the file; OSError if a write failed.
        Our end of the pipe stays open until now, so that its number cannot name another file
        while rerun may still open it."""
        if self.write_end is not None:
            os.close(self.write_end)  # rerun's own descriptor is closed: the pipe ends
            self.write_end = None
        self.thread.join()
        try:
            os.close(self.fd)
        except OSError as e:
            self.error = self.error or e
        if self.error is not None:
            raise OSError(self.error.errno, self.error.strerror, str(self.out.name))


def check_viewer_url(url: str, timeout_s: float = 5.0) -> None:
    """A UsageError unless a viewer answers at `url` (rerun+http://HOST:PORT/proxy): else the
    recording would be streamed nowhere, and its flush would wait for the viewer forever."""
    parts = urllib.parse.urlsplit(url)
    try:
        host, port = parts.hostname, parts.port
    except ValueError:  # a port out of range
        host = port = None
    if parts.scheme not in ("rerun", "rerun+http", "rerun+https") or not host or not port:
        raise UsageError(f"--connect {url}: expected rerun+http://HOST:PORT/proxy")
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as e:
        raise UsageError(f"--connect {url}: no viewer answers ({(e.strerror or str(e)).lower()})") from None


class Stream:
    """A RecordingStream plus the output it writes (`imageio.Output`: a temporary file renamed
    into place by `close`, or a device or FIFO written directly).

    As a context manager: `close` when the block ends, `discard` when it raises (an error,
    Ctrl-C, SIGTERM), so no recording is left half-written; `written` is then the file."""

    def __init__(self, save: Path | None = None, grpc_url: str | None = None, blueprint=None, styling: bool = True):
        # a stream keeps its threads (about 2-4) until it is dropped AND the SDK sweeps the dropped
        # ones (which rr.init does; not dropping them, `detect --record` of 500 images held 2000)
        rerun_bindings.flush_and_cleanup_orphaned_recordings()
        if grpc_url:
            check_viewer_url(grpc_url)
        self.rec = rr.RecordingStream(APP_ID, send_properties=False)
        self.save = Path(save) if save else None
        self.out = self.pipe = None
        self.next_step = 0
        self.images = 0
        self.closed = False
        self.written = None
        sinks = []
        try:
            if self.save:
                self.out = Output(self.save, unnamed=True)
                self.pipe = _SinkPipe(self.out)
                sinks.append(rr.FileSink(self.pipe.sink_path))
            if grpc_url:
                sinks.append(rr.GrpcSink(grpc_url))
            bp = blueprint if blueprint is not None else detector_blueprint()
            rerun_bindings.set_sinks(sinks, default_blueprint=_blueprint_storage(bp), recording=self.rec.to_native())
            if styling:  # the detector's annotation contexts and series styles; not for sweep plots
                log_static_styling(self.rec)
        except BaseException:  # e.g. Ctrl-C while starting: the caller never gets a Stream to discard
            self.discard()
            raise

    def __enter__(self) -> Stream:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(keep=exc_type is None)

    def logger(self, name: str, method: str) -> TraceLogger:
        log = logger_for(method)(self.rec, self.images, self.next_step, name)
        self.images += 1
        return log

    def advance(self, log: TraceLogger) -> None:
        self.next_step = log.step + 1

    def _flush(self) -> None:
        """Flush in short waits: a signal (Ctrl-C, SIGTERM) is handled between them, not only
        once a slow reader (a FIFO, a viewer) has taken everything."""
        while True:
            try:
                self.rec.flush(timeout_sec=0.25)
                return
            except RuntimeError as e:
                if "timed out" not in str(e):
                    raise

    def close(self, keep: bool = True) -> Path | None:
        """Flush and finish the stream; the file appears under its final name only now.
        Only the first call does anything; it returns (and sets `written` to) the file kept.
        OSError when the file could not be written (disk full, ...): nothing is left of it."""
        if self.closed:
            return self.written
        self.closed = True
        if self.pipe and not keep:
            self.pipe.drop()
        try:
            self._flush()
            self.rec.disconnect()  # writes the footer: the file is complete only after this
            if self.pipe:
                self.pipe.finish()
            if keep and self.out:
                self.out.commit()
                self.written = self.save
        finally:
            if self.written is None:  # failed or interrupted (a signal while flushing): nothing stays
                if self.pipe:
                    self.pipe.drop()
                if self.out:
                    self.out.discard()
        return self.written

    def discard(self) -> None:
        self.close(keep=False)


_blueprints: dict = {}  # application id -> the one stream this process logs its blueprints to


def blueprint_stream(app_id: str = APP_ID) -> rr.RecordingStream:
    """The process's blueprint stream for `app_id`: give it a fresh sink (`memory_recording`)
    for each layout. `rr.RecordingStream.set_sinks(default_blueprint=bp)` makes a new blueprint
    stream each time, whose threads the SDK (0.41) never ends, even once dropped: `detect
    --record` of 500 images held 2000 threads."""
    if app_id not in _blueprints:
        native = rerun_bindings.new_blueprint(app_id, make_default=False, make_thread_default=False)
        _blueprints[app_id] = rr.RecordingStream._from_native(native)
        _blueprints[app_id].set_time("blueprint", sequence=0)
    return _blueprints[app_id]


def _blueprint_storage(blueprint):
    """`blueprint` logged into a fresh memory sink, for `set_sinks(default_blueprint=...)`."""
    stream = blueprint_stream()
    memory = stream.memory_recording()
    blueprint.to_blueprint()._log_to_stream(stream)
    return memory.storage


class ImageRecording:
    """What `detect` holds while one image runs: the trace, then the final result."""

    def __init__(self, stream: Stream, name: str, params, method: str, own_stream: bool):
        self.stream = stream
        self.trace = stream.logger(name, method)
        self.trace.log_params(params, method)
        self.own_stream = own_stream

    def finish(self, result) -> None:
        self.stream.advance(self.trace)
        if self.own_stream:
            path = self.stream.close()
            print(f"recording written: {path}", file=sys.stderr)

    def abandon(self) -> None:
        self.stream.advance(self.trace)
        if self.own_stream:
            self.stream.discard()


class Sinks:
    """The outputs chosen on the command line (`--save`, `--record`, `--serve`, `--spawn`,
    `--connect`). `begin` gives an ImageRecording for each image, or None when nothing records."""

    def __init__(
        self, params, method, save=None, record=False, serve=False, spawn=False, connect=None, bind="127.0.0.1"
    ):
        self.params, self.method, self.record = params, method, record
        self.viewer = None
        url = connect
        if serve or spawn:
            from tangle_viz.viz import webview

            if serve:
                self.viewer = webview.serve_live(bind=bind)
                url = self.viewer.grpc_url
                print(f"viewer: {self.viewer.url}", file=sys.stderr)
            else:
                if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
                    raise UsageError("--spawn opens the native viewer, which needs a display: use --serve")
                port = webview.free_ports("127.0.0.1", 1)[0]
                rr.spawn(port=port, connect=False)  # the native viewer, listening on loopback
                url = f"rerun+http://127.0.0.1:{port}/proxy"
        self.shared = Stream(save, url, blueprint_for(method)) if (save or url) else None

    def begin(self, index: int, path: str) -> ImageRecording | None:
        if self.record:
            out = RECORDINGS / (Path(path).stem + ".rrd")
            return ImageRecording(
                Stream(out, blueprint=blueprint_for(self.method)), str(path), self.params, self.method, own_stream=True
            )
        if self.shared:
            return ImageRecording(self.shared, str(path), self.params, self.method, own_stream=False)
        return None

    def discard(self) -> None:
        """The run was interrupted: drop the unfinished shared recording and stop any viewer."""
        if self.shared:
            self.shared.discard()
        if self.viewer:
            self.viewer.stop()

    def close(self, anything: bool = True) -> None:
        """Finish the shared recording and wait on any viewer; `anything`: whether an image got
        into it (when every image failed, no file is written: it would hold only the layout)."""
        if self.shared:
            path = self.shared.close(keep=anything)
            if path:
                print(f"recording written: {path}", file=sys.stderr)
            elif not anything and self.shared.save:
                print(f"no recording written to {self.shared.save}: every image failed", file=sys.stderr)
        if self.viewer:
            print(f"serving at {self.viewer.url} — press Ctrl-C to stop", file=sys.stderr)
            try:
                self.viewer.wait()
            except KeyboardInterrupt:
                pass
            finally:
                self.viewer.stop()


def sinks_from_args(args, params, method) -> Sinks:
    return Sinks(
        params,
        method,
        save=args.save,
        record=args.record,
        serve=args.serve,
        spawn=args.spawn,
        connect=args.connect,
        bind=args.bind,
    )


def write_recording(path, image, params, method=None, mask=None):
    """Run the detector on one image and save everything it computes to `path`; returns the Result."""
    import detector
    from tangle_viz import memory

    with Stream(Path(path), blueprint=blueprint_for(method)) as stream:
        rec = ImageRecording(stream, str(path), params, method or detector.DEFAULT_METHOD, own_stream=False)
        return detector.detect(image, params, rec.trace, method=method, mask=mask, workspace=memory.workspace())


class StreamOwner:
    """A recording made of one `Stream` (`self.stream`): a context manager as the stream is (kept
    when the block ends, dropped when it raises), `written` its file."""

    stream: Stream

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.stream.__exit__(exc_type, exc, tb)

    @property
    def written(self) -> Path | None:
        return self.stream.written
