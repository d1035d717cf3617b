"""A NatNet server for the tests: packets built from the NatNet spec, and a fake Motive on loopback UDP.

Written independently of ``services.mocap.natnet_*`` (it imports nothing from them), so that a
misreading of the spec in the parser is not mirrored here.
"""

from __future__ import annotations

import socket
import struct
import threading
from dataclasses import dataclass, field

CONNECT, SERVERINFO, REQUEST_MODELDEF, MODELDEF, FRAMEOFDATA, KEEPALIVE = 0, 1, 4, 5, 7, 10


@dataclass
class RB:
    id: int
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)  # x, y, z, w
    tracked: bool = True


@dataclass
class Marker:
    id: int
    pos: tuple[float, float, float]
    occluded: bool = False
    unlabeled: bool = False


@dataclass
class FrameSpec:
    number: int = 1
    rigid_bodies: list[RB] = field(default_factory=list)
    skeletons: dict[int, list[RB]] = field(default_factory=dict)
    markersets: dict[str, list[tuple[float, float, float]]] = field(default_factory=dict)
    other_markers: list[tuple[float, float, float]] = field(default_factory=list)
    labeled: list[Marker] = field(default_factory=list)
    force_plate_channels: list[list[float]] = field(default_factory=list)  # one force plate, if any
    timestamp: float = 12.5
    models_changed: bool = False


def cstr(text: str) -> bytes:
    return text.encode() + b"\x00"


def i32(*values: int) -> bytes:
    return struct.pack(f"<{len(values)}i", *values)


def f32(*values: float) -> bytes:
    return struct.pack(f"<{len(values)}f", *values)


def wrap(message_id: int, payload: bytes) -> bytes:
    return struct.pack("<HH", message_id, len(payload)) + payload


def _section(version: tuple[int, int], count: int, body: bytes) -> bytes:
    """A frame section: its count, (4.1+) its byte size, its items."""
    return i32(count) + (i32(len(body)) if version >= (4, 1) else b"") + body


def _rigid_body(rb: RB) -> bytes:
    return i32(rb.id) + f32(*rb.pos, *rb.quat, 0.0005) + struct.pack("<h", 1 if rb.tracked else 0)


def frame_payload(version: tuple[int, int], spec: FrameSpec) -> bytes:
    out = i32(spec.number)
    sets = b"".join(cstr(name) + i32(len(ms)) + b"".join(f32(*m) for m in ms) for name, ms in spec.markersets.items())
    out += _section(version, len(spec.markersets), sets)
    out += _section(version, len(spec.other_markers), b"".join(f32(*m) for m in spec.other_markers))
    out += _section(version, len(spec.rigid_bodies), b"".join(_rigid_body(rb) for rb in spec.rigid_bodies))
    skeletons = b"".join(i32(sid, len(bones)) + b"".join(map(_rigid_body, bones))
                         for sid, bones in spec.skeletons.items())  # fmt: skip
    out += _section(version, len(spec.skeletons), skeletons)
    if version >= (4, 1):
        out += _section(version, 0, b"")  # assets
    labeled = b""
    for m in spec.labeled:
        params = (0x01 if m.occluded else 0) | (0x10 if m.unlabeled else 0)
        labeled += i32(m.id) + f32(*m.pos, 0.014) + struct.pack("<h", params) + f32(0.0002)
    out += _section(version, len(spec.labeled), labeled)
    plates = b""
    if spec.force_plate_channels:
        plates = i32(1, len(spec.force_plate_channels)) + b"".join(
            i32(len(ch)) + f32(*ch) for ch in spec.force_plate_channels
        )
    out += _section(version, 1 if spec.force_plate_channels else 0, plates)
    out += _section(version, 0, b"")  # devices
    out += struct.pack("<IIdQQQ", 0, 0, spec.timestamp, 1, 2, 3)
    if version >= (4, 1):
        out += struct.pack("<II", 1_700_000_000, 0)
    out += struct.pack("<h", 0x02 if spec.models_changed else 0) + i32(0)
    return out


def frame_packet(version: tuple[int, int], spec: FrameSpec) -> bytes:
    return wrap(FRAMEOFDATA, frame_payload(version, spec))


def _rb_description(version: tuple[int, int], name: str, body_id: int, markers: int = 2) -> bytes:
    out = cstr(name) + i32(body_id, -1) + f32(0.0, 0.0, 0.0) + i32(markers)
    out += b"".join(f32(0.01 * k, 0.0, 0.0) for k in range(markers)) + i32(*range(markers))
    if version >= (4, 0):
        out += b"".join(cstr(f"{name}_m{k}") for k in range(markers))
    return out


def modeldef_payload(version: tuple[int, int], rigid_bodies: dict[int, str], skeletons: dict[int, str] | None = None,
                     markersets: dict[str, list[str]] | None = None, camera: bool = True) -> bytes:  # fmt: skip
    items: list[tuple[int, bytes]] = []
    for name, marker_names in (markersets or {}).items():
        items.append((0, cstr(name) + i32(len(marker_names)) + b"".join(map(cstr, marker_names))))
    for body_id, name in rigid_bodies.items():
        items.append((1, _rb_description(version, name, body_id)))
    for skeleton_id, name in (skeletons or {}).items():
        bones = [_rb_description(version, f"{name}_{bone}", (skeleton_id << 16) | k)
                 for k, bone in enumerate(("Hip", "Ab"), start=1)]
        items.append((2, cstr(name) + i32(skeleton_id, len(bones)) + b"".join(bones)))
    if camera:
        items.append((5, cstr("Prime13_1") + f32(1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0)))
    out = i32(len(items))
    for kind, body in items:
        out += i32(kind) + (i32(len(body)) if version >= (4, 1) else b"") + body
    return out


def server_info_packet(natnet: tuple[int, int, int, int] = (4, 1, 0, 0), app: str = "Motive",
                       data_port: int = 1511, multicast: bool = False) -> bytes:  # fmt: skip
    name = app.encode().ljust(256, b"\x00")
    payload = name + bytes((3, 1, 0, 0)) + bytes(natnet)
    payload += struct.pack("<QH?4B", 10_000_000, data_port, multicast, 239, 255, 42, 99)
    return wrap(SERVERINFO, payload)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class FakeMotive:
    """Answers NAT_CONNECT and NAT_REQUEST_MODELDEF on a loopback command port; sends frames on request."""

    def __init__(self, version: tuple[int, int], rigid_bodies: dict[int, str], skeletons: dict[int, str] | None = None,
                 markersets: dict[str, list[str]] | None = None) -> None:  # fmt: skip
        self.version = version
        self.modeldef = wrap(MODELDEF, modeldef_payload(version, rigid_bodies, skeletons, markersets))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.client: tuple[str, int] | None = None
        self.connected = threading.Event()
        self.described = threading.Event()
        self.received: list[int] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="fake-motive", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data, address = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            message_id = struct.unpack_from("<H", data)[0]
            self.received.append(message_id)
            if message_id == CONNECT:
                self.client = address
                self.sock.sendto(server_info_packet((*self.version, 0, 0)), address)
                self.connected.set()
            elif message_id == REQUEST_MODELDEF:
                self.sock.sendto(self.modeldef, address)
                self.described.set()

    def send(self, packet: bytes, to: tuple[str, int] | None = None) -> None:
        """To ``to``, or (unicast, as Motive does) to the client's command socket."""
        target = to or self.client
        assert target is not None, "no client has connected"
        self.sock.sendto(packet, target)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sock.close()
