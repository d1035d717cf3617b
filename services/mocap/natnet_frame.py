"""NatNet ``NAT_FRAMEOFDATA`` and ``NAT_MODELDEF`` payloads, bitstream 3.0 to 4.1. Pure, no I/O.

A frame of data is, in order (counts are int32, floats float32, little endian):

- frame number;
- marker sets: count, then per set its name and count x (x, y, z);
- legacy "other" (unlabelled) markers: count x (x, y, z);
- rigid bodies: count x (id, x, y, z, qx, qy, qz, qw, mean error, int16 params; bit 0 = tracked);
- skeletons: count x (id, bone count, bones as rigid bodies);
- assets (4.1+): count x (id, rigid bodies, markers) — skipped by its byte size;
- labeled markers: count x (id, x, y, z, size, int16 params: 0x01 occluded, 0x10 unlabelled, residual);
- force plates, then devices: count x (id, channel count x (frame count x float));
- suffix: timecode, sub-timecode (uint32), timestamp (double), three uint64 camera timestamps,
  (4.1+) precision timestamp seconds and fraction (uint32), int16 params, int32 end-of-data 0.

From 4.1 on, every section's count is followed by the int32 byte size of the section, which is
checked. Rigid-body names are not in the frame: they come with ``NAT_MODELDEF`` (data descriptions:
count, then per description an int32 type, its byte size from 4.1, and the description).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from services.mocap.natnet_wire import NatNetError, Reader, Version, check_version

TRACKED = 0x01
MARKER_OCCLUDED = 0x01
MARKER_UNLABELED = 0x10
RIGID_BODY = "iffffffffh"  # id, x, y, z, qx, qy, qz, qw, mean error, params
RIGID_BODY_BYTES = 38


@dataclass(frozen=True)
class RigidBodyData:
    body_id: int
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]  # x, y, z, w
    tracked: bool


@dataclass(frozen=True)
class LabeledMarker:
    marker_id: int
    position: tuple[float, float, float]
    occluded: bool
    unlabeled: bool


@dataclass
class Frame:
    frame_number: int
    markersets: dict[str, list[tuple[float, float, float]]] = field(default_factory=dict)
    other_markers: int = 0
    rigid_bodies: list[RigidBodyData] = field(default_factory=list)
    skeletons: dict[int, list[RigidBodyData]] = field(default_factory=dict)
    labeled_markers: list[LabeledMarker] = field(default_factory=list)
    timestamp: float = 0.0
    models_changed: bool = False


@dataclass
class Models:
    """Names from the data descriptions: rigid bodies and skeletons by id, marker set names."""

    rigid_bodies: dict[int, str] = field(default_factory=dict)
    skeletons: dict[int, str] = field(default_factory=dict)
    markersets: list[str] = field(default_factory=list)


def _sized(version: Version) -> bool:
    return version >= (4, 1)


class _Section:
    """``with _Section(r, version, "rigid bodies", 38) as n:`` — the count, and (4.1+) the size check."""

    def __init__(self, r: Reader, version: Version, what: str, min_item_bytes: int) -> None:
        self.r, self.what = r, what
        self.n = r.count(what, min_item_bytes)
        self.size = r.int32() if _sized(version) else None
        self.start = r.pos

    def __enter__(self) -> int:
        return self.n

    def __exit__(self, exc_type, *_exc) -> None:
        if exc_type is None and self.size is not None and self.r.pos - self.start != self.size:
            raise NatNetError(f"{self.what}: section says {self.size} bytes, its {self.n} item(s) took "
                              f"{self.r.pos - self.start}")  # fmt: skip


def _rigid_body(r: Reader) -> RigidBodyData:
    body_id, x, y, z, qx, qy, qz, qw, _err, params = r.take(RIGID_BODY)
    return RigidBodyData(body_id, (x, y, z), (qx, qy, qz, qw), bool(params & TRACKED))


def _skip_channels(r: Reader, version: Version, what: str) -> None:
    with _Section(r, version, what, 8) as n:
        for _ in range(n):
            r.int32()  # id
            for _ in range(r.count(f"{what} channel", 4)):
                r.skip(4 * r.count(f"{what} channel frame", 4))


def _skip_sized(r: Reader, version: Version, what: str) -> None:
    if not _sized(version):
        raise NatNetError(f"{what} before NatNet 4.1 cannot be skipped")
    r.count(what, 0)
    r.skip(r.int32())


def parse_frame(payload: bytes, version: Version) -> Frame:
    """Decode a ``NAT_FRAMEOFDATA`` payload of bitstream ``version``; :class:`NatNetError` if malformed."""
    version = check_version(version)
    r = Reader(payload, "frame of data")
    frame = Frame(frame_number=r.int32())
    with _Section(r, version, "marker sets", 5) as n:
        for _ in range(n):
            name = r.string()
            count = r.count(f"marker set {name!r} markers", 12)
            frame.markersets[name] = [r.take("fff") for _ in range(count)]
    with _Section(r, version, "other markers", 12) as n:
        r.skip(12 * n)
        frame.other_markers = n
    with _Section(r, version, "rigid bodies", RIGID_BODY_BYTES) as n:
        frame.rigid_bodies = [_rigid_body(r) for _ in range(n)]
    with _Section(r, version, "skeletons", 8) as n:
        for _ in range(n):
            skeleton_id = r.int32()
            bones = r.count(f"skeleton {skeleton_id} bones", RIGID_BODY_BYTES)
            frame.skeletons[skeleton_id] = [_rigid_body(r) for _ in range(bones)]
    if _sized(version):
        _skip_sized(r, version, "assets")
    with _Section(r, version, "labeled markers", 26) as n:
        for _ in range(n):
            marker_id, x, y, z, _size, params, _residual = r.take("iffffhf")
            frame.labeled_markers.append(LabeledMarker(marker_id, (x, y, z), bool(params & MARKER_OCCLUDED),
                                                       bool(params & MARKER_UNLABELED)))  # fmt: skip
    _skip_channels(r, version, "force plates")
    _skip_channels(r, version, "devices")
    _timecode, _sub, frame.timestamp, _mid, _received, _transmit = r.take("IIdQQQ")
    if _sized(version):
        r.take("II")  # precision timestamp, seconds and fraction
    (params,) = r.take("h")
    frame.models_changed = bool(params & 0x02)
    (end,) = r.take("i")
    if end != 0:
        raise NatNetError(f"end-of-data tag is {end}, expected 0")
    if r.left:
        raise NatNetError(f"{r.left} byte(s) after the end-of-data tag")
    return frame


def _rigid_body_description(r: Reader, version: Version) -> tuple[str, int]:
    name = r.string()
    body_id, _parent, _ox, _oy, _oz = r.take("iifff")
    markers = r.count(f"rigid body {name!r} markers", 16)
    r.skip(16 * markers)  # positions (3 floats) and required active labels (int32)
    if version >= (4, 0):
        for _ in range(markers):
            r.string()
    return name, body_id


def _skip_description(r: Reader, kind: int) -> None:
    if kind == 3:  # force plate
        r.int32()
        r.string()  # serial number
        r.skip(4 * (2 + 3 + 144 + 12) + 8)  # size, origin, calibration matrix, corners, plate + channel type
        for _ in range(r.count("force plate channels", 1)):
            r.string()
    elif kind == 4:  # device
        r.int32()
        r.string()
        r.string()
        r.skip(8)  # device type, channel data type
        for _ in range(r.count("device channels", 1)):
            r.string()
    elif kind == 5:  # camera
        r.string()
        r.skip(4 * 7)
    else:
        raise NatNetError(f"data description of unknown type {kind}")


def parse_modeldef(payload: bytes, version: Version) -> Models:
    """Decode a ``NAT_MODELDEF`` payload: the names of rigid bodies, skeletons and marker sets."""
    version = check_version(version)
    r = Reader(payload, "data descriptions")
    models = Models()
    for _ in range(r.count("data descriptions", 4)):
        kind = r.int32()
        size = r.int32() if _sized(version) else None
        start = r.pos
        if kind == 0:
            name = r.string()
            for _ in range(r.count(f"marker set {name!r} marker names", 1)):
                r.string()
            models.markersets.append(name)
        elif kind == 1:
            name, body_id = _rigid_body_description(r, version)
            models.rigid_bodies[body_id] = name
        elif kind == 2:
            name = r.string()
            skeleton_id = r.int32()
            for _ in range(r.count(f"skeleton {name!r} bones", 25)):
                _rigid_body_description(r, version)
            models.skeletons[skeleton_id] = name
        elif size is not None:
            r.skip(size)
        else:
            _skip_description(r, kind)
        if size is not None and r.pos - start != size:
            raise NatNetError(f"data description of type {kind} says {size} bytes, took {r.pos - start}")
    if r.left:
        raise NatNetError(f"{r.left} byte(s) after the last data description")
    return models
