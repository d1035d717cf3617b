"""NatNet (OptiTrack Motive streaming) wire format: packet header, handshake messages, a bounded reader.

Written from the NatNet SDK's packet description. Every packet, little endian, is::

    uint16 message id | uint16 payload bytes | payload

Message ids used here: ``NAT_CONNECT`` (0, client -> server, answered by ``NAT_SERVERINFO`` 1),
``NAT_REQUEST_MODELDEF`` (4, answered by ``NAT_MODELDEF`` 5: names of the rigid bodies, skeletons
and marker sets), ``NAT_FRAMEOFDATA`` (7, streamed on the data port), ``NAT_KEEPALIVE`` (10, a
unicast client's keep-alive). The layouts of frames and descriptions depend on the bitstream
version, which the server reports in ``NAT_SERVERINFO`` (see :mod:`services.mocap.natnet_frame`).

Pure: no sockets. Anything malformed raises :class:`NatNetError` with the reason.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST = 2
NAT_RESPONSE = 3
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_REQUEST_FRAMEOFDATA = 6
NAT_FRAMEOFDATA = 7
NAT_MESSAGESTRING = 8
NAT_DISCONNECT = 9
NAT_KEEPALIVE = 10
NAT_UNRECOGNIZED_REQUEST = 100

HEADER = struct.Struct("<HH")
#: sSender: a 256-byte NUL-terminated name, then the app's and the NatNet version (4 bytes each).
SENDER_NAME_BYTES = 256
SENDER = struct.Struct(f"<{SENDER_NAME_BYTES}s4B4B")
#: What NatNet 3+ servers add to sSender in NAT_SERVERINFO: clock frequency, data port, multicast, group.
SERVER_EXTRA = struct.Struct("<QH?4B")
#: Longest name a NatNet string may have (MAX_NAMELENGTH, NUL included).
MAX_NAME = 256
#: Bitstream versions this parser reads.
SUPPORTED = ((3, 0), (3, 1), (4, 0), (4, 1))


class NatNetError(ValueError):
    """A packet that is not what the NatNet spec says it should be."""


Version = tuple[int, int]


def check_version(version: Version) -> Version:
    if tuple(version) not in SUPPORTED:
        known = ", ".join(f"{a}.{b}" for a, b in SUPPORTED)
        raise NatNetError(f"NatNet {version[0]}.{version[1]} is not supported (this parser reads {known})")
    return (int(version[0]), int(version[1]))


def parse_version(text: str) -> Version:
    major, _, minor = text.partition(".")
    return check_version((int(major), int(minor)))


_STRUCTS: dict[str, struct.Struct] = {}


class Reader:
    """Reads little-endian fields from a payload, refusing to run past its end."""

    def __init__(self, data: bytes, what: str = "payload") -> None:
        self.data = data
        self.pos = 0
        self.what = what

    @property
    def left(self) -> int:
        return len(self.data) - self.pos

    def take(self, fmt: str):
        layout = _STRUCTS.get(fmt) or _STRUCTS.setdefault(fmt, struct.Struct("<" + fmt))
        if layout.size > len(self.data) - self.pos:
            raise NatNetError(f"{self.what} ends at byte {len(self.data)}, needed {self.pos + layout.size}")
        values = layout.unpack_from(self.data, self.pos)
        self.pos += layout.size
        return values

    def int32(self) -> int:
        return self.take("i")[0]

    def count(self, what: str, min_item_bytes: int) -> int:
        """An int32 element count, checked against the bytes left (each element needs ``min_item_bytes``)."""
        n = self.int32()
        if n < 0 or n * min_item_bytes > self.left:
            raise NatNetError(f"{what} count {n} does not fit the {self.left} bytes left of the {self.what}")
        return n

    def skip(self, n: int) -> None:
        if n < 0 or n > self.left:
            raise NatNetError(f"cannot skip {n} bytes, {self.left} left of the {self.what}")
        self.pos += n

    def string(self) -> str:
        """A NUL-terminated string of at most :data:`MAX_NAME` bytes (NUL included)."""
        end = self.data.find(b"\x00", self.pos, self.pos + MAX_NAME)
        if end < 0:
            raise NatNetError(f"string at byte {self.pos} of the {self.what} has no NUL within {MAX_NAME} bytes")
        raw = self.data[self.pos : end]
        self.pos = end + 1
        return raw.decode("utf-8", errors="replace")


def split_packet(packet: bytes) -> tuple[int, bytes]:
    """(message id, payload) of one datagram; the payload length must be what the header says."""
    if len(packet) < HEADER.size:
        raise NatNetError(f"packet of {len(packet)} bytes is shorter than the 4-byte header")
    message_id, size = HEADER.unpack_from(packet)
    if size != len(packet) - HEADER.size:
        raise NatNetError(f"header says {size} payload bytes, the datagram has {len(packet) - HEADER.size}")
    return message_id, packet[HEADER.size :]


def packet(message_id: int, payload: bytes = b"") -> bytes:
    if len(payload) > 0xFFFF:
        raise NatNetError(f"payload of {len(payload)} bytes does not fit a NatNet packet")
    return HEADER.pack(message_id, len(payload)) + payload


def connect_request(app_name: str = "sm2ith-mocap", natnet_version: Version = (4, 1)) -> bytes:
    """``NAT_CONNECT`` carrying an sSender (the client's name and the bitstream version it reads)."""
    name = app_name.encode()[: SENDER_NAME_BYTES - 1]
    return packet(NAT_CONNECT, SENDER.pack(name, 0, 0, 0, 0, natnet_version[0], natnet_version[1], 0, 0))


def modeldef_request() -> bytes:
    return packet(NAT_REQUEST_MODELDEF)


def keepalive() -> bytes:
    return packet(NAT_KEEPALIVE)


@dataclass(frozen=True)
class ServerInfo:
    """What ``NAT_SERVERINFO`` says about the server."""

    app_name: str
    app_version: tuple[int, int, int, int]
    natnet_version: tuple[int, int, int, int]
    data_port: int | None = None
    multicast: bool | None = None
    multicast_group: str | None = None

    @property
    def version(self) -> Version:
        return (self.natnet_version[0], self.natnet_version[1])


def parse_server_info(payload: bytes) -> ServerInfo:
    """Decode a ``NAT_SERVERINFO`` payload (sSender, optionally followed by the NatNet 3+ server fields)."""
    if len(payload) < SENDER.size:
        raise NatNetError(f"server info of {len(payload)} bytes is shorter than an sSender ({SENDER.size})")
    raw_name, *versions = SENDER.unpack_from(payload)
    name = raw_name.split(b"\x00", 1)[0].decode("utf-8", errors="replace")
    info = dict(app_name=name, app_version=tuple(versions[:4]), natnet_version=tuple(versions[4:]))
    if len(payload) >= SENDER.size + SERVER_EXTRA.size:
        _clock, port, is_multicast, *group = SERVER_EXTRA.unpack_from(payload, SENDER.size)
        info.update(data_port=port, multicast=bool(is_multicast), multicast_group=".".join(map(str, group)))
    return ServerInfo(**info)
