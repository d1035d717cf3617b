"""Where the viz's Rerun recording goes: a spawned viewer, a running viewer, a hosted web viewer, a file."""

from __future__ import annotations

import logging
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import rerun as rr

from services.viz.blueprint import default_blueprint
from services.viz.web import DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT, grpc_url, this_host, viewer_url

log = logging.getLogger(__name__)

APPLICATION_ID = "sm2ith"
DEFAULT_VIEWER_PORT = DEFAULT_GRPC_PORT
#: Size of a ``--save`` part before the next one starts (see :class:`FileRotation`), MB.
DEFAULT_ROTATE_MB = 20.0


@dataclass(frozen=True)
class SinkOptions:
    """Any combination of sinks; at least one is needed."""

    spawn: bool = False
    connect: str | None = None
    serve_web: bool = False
    web_port: int | None = None
    grpc_port: int | None = None
    save: str | None = None

    def check(self) -> None:
        if self.spawn and sys.platform.startswith("linux") and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        ):
            raise ValueError("--spawn needs a display (DISPLAY is not set): use --serve-web or --save FILE.rrd")
        if not (self.spawn or self.connect or self.serve_web or self.save):
            raise ValueError("no sink chosen: give --spawn, --connect-viewer URL, --serve-web or --save FILE.rrd")
        if self.connect is not None and not self.connect.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            raise ValueError(
                f"viewer URL {self.connect!r} is invalid: expected rerun+http://HOST:PORT/proxy "
                "(or rerun://, rerun+https://)"
            )
        if self.save is not None:
            parent = Path(self.save).resolve().parent
            if not parent.is_dir():
                raise ValueError(f"--save {self.save!r}: directory {parent} does not exist")


def unused_path(path: str) -> str:
    """``path`` if nothing is there yet, else ``<stem>.<n><suffix>`` with the first free ``n`` (from 1):
    a restarted viz must not truncate the recording of the process before it."""
    target = Path(path)
    n = 1
    while target.exists():
        target = Path(path).with_name(f"{Path(path).stem}.{n}{Path(path).suffix}")
        n += 1
    return str(target)


def open_recording(options: SinkOptions, recording_name: str | None = None) -> rr.RecordingStream:
    """A recording streaming to the chosen sinks, with the default blueprint."""
    options.check()
    recording = rr.RecordingStream(APPLICATION_ID)
    sinks: list = []
    if options.save:
        sinks.append(rr.FileSink(options.save))
    if options.spawn:
        port = options.grpc_port or DEFAULT_VIEWER_PORT
        rr.spawn(port=port, connect=False)
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy"))
    if options.connect:
        sinks.append(rr.GrpcSink(options.connect))
    if options.serve_web:  # binds every interface: a browser on the workstation reaches a headless robot
        sinks.append(rr.GrpcServerSink(port=options.grpc_port or DEFAULT_VIEWER_PORT))
    recording.set_sinks(*sinks, default_blueprint=default_blueprint())
    if options.serve_web:
        web, grpc = options.web_port or DEFAULT_WEB_PORT, options.grpc_port or DEFAULT_VIEWER_PORT
        rr.serve_web_viewer(web_port=web, open_browser=False, connect_to=grpc_url("localhost", grpc))
        log.info("Rerun web viewer on port %d, its data on gRPC port %d: open %s (or, on this machine, %s)",
                 web, grpc, viewer_url(this_host(), web, grpc), viewer_url("localhost", web, grpc))  # fmt: skip
    if recording_name:
        recording.send_recording_name(recording_name)
    return recording


#: How long closing waits for a slow or unreachable viewer, s.
CLOSE_TIMEOUT_S = 5.0


def close_recording(recording: rr.RecordingStream) -> None:
    """Flush everything to the sinks (the file gets its footer); an unreachable viewer is logged, not raised."""
    try:
        recording.flush(timeout_sec=CLOSE_TIMEOUT_S)
    except RuntimeError as exc:
        log.warning("not everything reached the viewer: %s", exc)
    finally:
        recording.disconnect()


class FileRotation:
    """Cuts a ``--save`` file into parts of about ``max_mb``: ``viz.rrd``, ``viz.1.rrd``, ``viz.2.rrd``...

    A Rerun file sink keeps an index entry for every chunk it wrote until the file is closed (the
    footer's manifest): memory grows with the file (measured: +58 MB for a 68 MB file over a 10 minute
    soak). Closing a part and opening the next bounds it. The parts are one recording (one recording
    id), so ``rerun viz*.rrd`` shows the session whole; each part is a complete file with its footer.
    Only for a recording whose one sink is the file (replacing the sinks would rebind a served viewer).
    """

    def __init__(self, recording: rr.RecordingStream, path: str, max_mb: float, recording_name: str | None = None,
                 check_every: int = 200) -> None:  # fmt: skip
        if not max_mb > 0:
            raise ValueError(f"max_mb must be > 0, got {max_mb!r}")
        self.recording, self.path, self.recording_name = recording, path, recording_name
        self.max_bytes = int(max_mb * 1e6)
        self.check_every = check_every
        self.parts = [path]
        self._since_check = 0

    def after_log(self) -> None:
        """Called after each logged message (on the logging thread): every ``check_every``, cut if full."""
        self._since_check += 1
        if self._since_check < self.check_every:
            return
        self._since_check = 0
        try:
            size = os.path.getsize(self.path)
        except OSError:
            return
        if size >= self.max_bytes:
            self.rotate()

    def rotate(self) -> str:
        """Close the current part (its footer is written) and continue in the next free ``<stem>.<n>.rrd``."""
        self.recording.flush(timeout_sec=CLOSE_TIMEOUT_S)
        self.path = unused_path(self.parts[0])
        self.recording.set_sinks(rr.FileSink(self.path), default_blueprint=default_blueprint())
        if self.recording_name:
            self.recording.send_recording_name(self.recording_name)
        self.parts.append(self.path)
        log.info("Rerun recording continues in %s (part %d)", self.path, len(self.parts))
        return self.path
