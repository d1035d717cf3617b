"""OptiTrack Motive over NatNet: the handshake, the sockets, and frames to :class:`BodyFrame`.

The client binds a command socket (an ephemeral port) and a data socket (``data_port``, joined to
the ``multicast`` group unless unicast is configured), then sends ``NAT_CONNECT`` to the server's
command port until a ``NAT_SERVERINFO`` names the bitstream version, and asks for the data
descriptions (``NAT_REQUEST_MODELDEF``) — again whenever a frame says the models changed or holds
a body it has no name for (at most once per second). Frames are read from both sockets (a
unicast server sends them to the address the client connected from). A unicast client sends
``NAT_KEEPALIVE`` every ``keepalive_s``. A malformed packet is rejected with its reason and the source keeps reading.

Bodies: rigid bodies (tracked flag from their params), skeletons (the root bone's pose) and marker
sets (the centroid of their markers; a marker at exactly (0, 0, 0) or NaN is occluded). A body the
server has not described yet is named ``#<id>``. Unlabelled markers are never people: they are
counted as dropped.
"""

from __future__ import annotations

import logging
import math
import selectors
import socket
import struct
import threading
import time
from collections import Counter

from services.mocap.config import NatNetSettings
from services.mocap.frames import Body, BodyFrame
from services.mocap.natnet_frame import Frame, Models, parse_frame, parse_modeldef
from services.mocap.natnet_wire import (
    NAT_FRAMEOFDATA,
    NAT_MODELDEF,
    NAT_SERVERINFO,
    NatNetError,
    ServerInfo,
    Version,
    check_version,
    connect_request,
    keepalive,
    modeldef_request,
    parse_server_info,
    parse_version,
    split_packet,
)
from services.mocap.sources import Sink, SourceError

MAX_DATAGRAM = 65_535
#: Ask for the descriptions again at most this often (s).
MODELDEF_RETRY_S = 1.0

log = logging.getLogger("sm2ith.mocap.natnet")


def _centroid(markers: list[tuple[float, float, float]]) -> tuple[tuple[float, float, float] | None, int]:
    """Mean of the visible markers (finite, not exactly at the origin) and how many were occluded."""
    seen = [m for m in markers if all(math.isfinite(v) for v in m) and any(v != 0.0 for v in m)]
    if not seen:
        return None, len(markers)
    return tuple(sum(m[i] for m in seen) / len(seen) for i in range(3)), len(markers) - len(seen)  # type: ignore


def body_frame(frame: Frame, models: Models) -> BodyFrame:
    """The bodies of one NatNet frame, named from the data descriptions."""
    bodies: list[Body] = []
    dropped: Counter = Counter()
    for rb in frame.rigid_bodies:
        name = models.rigid_bodies.get(rb.body_id, f"#{rb.body_id}")
        bodies.append(Body(name, "rigid_body", rb.position, rb.orientation, rb.tracked, rb.body_id))
    for skeleton_id, bones in frame.skeletons.items():
        if not bones:
            dropped["skeleton without bones"] += 1
            continue
        root = bones[0]
        name = models.skeletons.get(skeleton_id, f"#{skeleton_id}")
        bodies.append(Body(name, "skeleton", root.position, root.orientation, root.tracked, skeleton_id))
    for name, markers in frame.markersets.items():
        centre, occluded = _centroid(markers)
        dropped["occluded marker"] += occluded
        if centre is not None:
            bodies.append(Body(name, "markerset", centre))
    dropped["unlabelled marker"] += frame.other_markers + sum(m.unlabeled for m in frame.labeled_markers)
    dropped["occluded marker"] += sum(m.occluded and not m.unlabeled for m in frame.labeled_markers)
    return BodyFrame(tuple(bodies), +dropped)


def _unknown_ids(frame: Frame, models: Models) -> bool:
    return any(rb.body_id not in models.rigid_bodies for rb in frame.rigid_bodies) or any(
        s not in models.skeletons for s in frame.skeletons
    )


class NatNetSource:
    kind = "natnet"

    def __init__(self, settings: NatNetSettings) -> None:
        self.settings = settings
        self.forced: Version | None = parse_version(settings.version) if settings.version else None
        self.version: Version | None = self.forced
        self.models = Models()
        self.info: ServerInfo | None = None
        self._last_modeldef_request = -math.inf
        self._server = (settings.server, settings.command_port)

    def describe(self) -> str:
        s = self.settings
        how = f"multicast {s.multicast}:{s.data_port}" if s.multicast else f"unicast, data port {s.data_port}"
        return f"NatNet server {s.server}:{s.command_port} ({how})"

    # ------------------------------------------------------------------ sockets
    def _open(self) -> tuple[socket.socket, socket.socket]:
        s = self.settings
        try:
            command = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            command.bind((s.local, 0))
            data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            data.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            data.bind(("" if s.multicast else s.local, s.data_port))
            if s.multicast:
                local = "0.0.0.0" if s.local in ("", "0.0.0.0") else s.local
                membership = struct.pack("4s4s", socket.inet_aton(s.multicast), socket.inet_aton(local))
                data.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, membership)
        except OSError as exc:
            raise SourceError(f"NatNet: cannot open the sockets (local {s.local}, data port {s.data_port}, "
                              f"multicast {s.multicast}): {exc}") from None  # fmt: skip
        return command, data

    def _send(self, command: socket.socket, payload: bytes) -> None:
        try:
            command.sendto(payload, self._server)
        except OSError as exc:
            log.warning("NatNet: cannot send to %s:%d: %s", *self._server, exc)

    def _request_models(self, command: socket.socket, why: str) -> None:
        now = time.monotonic()
        if now - self._last_modeldef_request >= MODELDEF_RETRY_S:
            self._last_modeldef_request = now
            log.info("NatNet: asking for the data descriptions (%s)", why)
            self._send(command, modeldef_request())

    # ------------------------------------------------------------------ packets
    def handle(self, packet: bytes, command: socket.socket, sink: Sink, where: str) -> None:
        """Dispatch one datagram; a malformed one is rejected with its reason."""
        try:
            message_id, payload = split_packet(packet)
            if message_id == NAT_SERVERINFO:
                self._on_server_info(payload, command, sink)
            elif message_id == NAT_MODELDEF and self.version is not None:
                self.models = parse_modeldef(payload, self.version)
                log.info("NatNet: %d rigid bod(ies), %d skeleton(s), %d marker set(s) described: %s",
                         len(self.models.rigid_bodies), len(self.models.skeletons), len(self.models.markersets),
                         ", ".join(sorted({*self.models.rigid_bodies.values(), *self.models.skeletons.values()}))
                         or "none")  # fmt: skip
            elif message_id == NAT_FRAMEOFDATA and self.version is not None:
                frame = parse_frame(payload, self.version)
                if frame.models_changed or _unknown_ids(frame, self.models):
                    self._request_models(command, "models changed" if frame.models_changed else "unnamed body")
                sink.frame(body_frame(frame, self.models))
            else:
                log.debug("NatNet: ignoring message %d from %s", message_id, where)
        except NatNetError as exc:
            sink.reject(where, str(exc))

    def _on_server_info(self, payload: bytes, command: socket.socket, sink: Sink) -> None:
        info = parse_server_info(payload)
        if self.forced is None:
            try:
                version = check_version(info.version)
            except NatNetError as exc:
                raise SourceError(f"{exc}; set natnet.version to one this parser reads if the server can "
                                  "stream it (Motive: Streaming > Bitstream version)") from None  # fmt: skip
        else:
            version = self.forced
        if self.info is None or (version, info) != (self.version, self.info):
            log.info("NatNet: server %s %s, NatNet %s, reading bitstream %d.%d", info.app_name,
                     ".".join(map(str, info.app_version)), ".".join(map(str, info.natnet_version)), *version)
        self.version, self.info = version, info
        sink.status(f"{info.app_name} NatNet {version[0]}.{version[1]} at {self._server[0]}")
        self._last_modeldef_request = -math.inf
        self._request_models(command, "connected")

    # --------------------------------------------------------------------- loop
    def run(self, stop: threading.Event, sink: Sink) -> None:
        command, data = self._open()
        selector = selectors.DefaultSelector()
        selector.register(command, selectors.EVENT_READ)
        selector.register(data, selectors.EVENT_READ)
        s = self.settings
        next_connect = next_keepalive = 0.0
        attempts = 0
        try:
            while not stop.is_set():
                now = time.monotonic()
                if self.info is None and now >= next_connect:
                    if attempts == 1:
                        log.warning("NatNet: no answer from %s:%d yet, retrying every %.1f s", *self._server,
                                    s.connect_timeout_s)  # fmt: skip
                    attempts += 1
                    self._send(command, connect_request())
                    next_connect = now + s.connect_timeout_s
                elif not s.multicast and self.info is not None and now >= next_keepalive:
                    self._send(command, keepalive())
                    next_keepalive = now + s.keepalive_s
                for key, _ in selector.select(timeout=0.1):
                    try:
                        packet, (host, port) = key.fileobj.recvfrom(MAX_DATAGRAM)  # type: ignore[union-attr]
                    except OSError as exc:  # e.g. ICMP port unreachable from a server that is not up yet
                        log.debug("NatNet: receive failed: %s", exc)
                        continue
                    self.handle(packet, command, sink, f"natnet/{host}:{port}")
        finally:
            selector.close()
            command.close()
            data.close()
