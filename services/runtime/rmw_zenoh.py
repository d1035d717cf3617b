"""What a ROS 2 node on ``rmw_zenoh_cpp`` (ROS 2's Zenoh RMW) puts on Zenoh, per ros2/rmw_zenoh's
``docs/design.md`` ("Topic and Service name mapping to Zenoh key expressions", "Graph Cache",
"Publishers") and ``liveliness_utils.cpp`` / ``attachment_helpers.cpp`` / ``qos.cpp``:

- data key: ``<domain_id>/<fully qualified topic without its leading '/'>/<DDS type name>/<type hash>``,
  e.g. ``0/robot1/chatter/std_msgs::msg::dds_::String_/RIHS01_df66…`` (:func:`data_key`);
- each sample's attachment (:class:`Attachment`): int64 sequence number (from 1), int64 source timestamp
  (ns since the UNIX epoch), the 16-byte publisher GID, in Zenoh's own serialization
  (``zenoh::ext::Serializer``: 8 + 8 little-endian bytes, a LEB128 length 16, the 16 bytes) — an
  rmw_zenoh subscription drops a sample without one;
- liveliness tokens announcing the graph (:func:`node_token`, :func:`entity_token`):
  ``@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS>/<enclave>/<namespace>/<node>``, then for a
  publisher or subscription ``/<topic>/<DDS type>/<type hash>/<QoS>``, names "mangled" (``/`` -> ``%``,
  empty -> ``%``), the QoS compact (:meth:`Qos.keyexpr`: only what differs from rmw_zenoh's default
  RELIABLE, VOLATILE, KEEP_LAST 42, infinite deadline/lifespan/lease).

rmw_zenoh derives an entity's GID from the XXH3-128 hash of its token; :func:`gid_of` uses BLAKE2b-128
(no xxhash here): the GID only has to be unique and stable per entity.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass

from zenoh import ZBytes
from zenoh.ext import Int64, ZDeserializeError, z_deserialize, z_serialize

LIVELINESS_PREFIX = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION = "NN", "MP", "MS"
GID_BYTES = 16
#: One ROS 2 name token (REP 144 / design article "Topic and Service names").
_TOKEN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
# rmw enum values (rmw/types.h)
_RELIABLE, _BEST_EFFORT = 1, 2
_TRANSIENT_LOCAL, _VOLATILE = 1, 2
_KEEP_LAST = 1
_DEFAULT_DEPTH = 42


def fully_qualified(namespace: str, topic: str) -> str:
    """``/ns/topic`` from a namespace (``""``, ``/`` or ``/ns``) and a relative or absolute topic name."""
    if not topic:
        raise ValueError("empty ROS 2 topic name")
    ns = namespace.strip("/")
    name = topic if topic.startswith("/") else "/" + "/".join(p for p in (ns, topic.strip("/")) if p)
    for part in name[1:].split("/"):
        if not _TOKEN.match(part):
            raise ValueError(f"ROS 2 name {name!r} (namespace {namespace!r}, topic {topic!r}): {part!r} is not "
                             "a name token (letters, digits, '_', not starting with a digit)")  # fmt: skip
    return name


def check_namespace(namespace: str) -> str:
    """``namespace`` as ``/a/b`` (``""`` for none); :class:`ValueError` if it is not a ROS 2 namespace."""
    if namespace.strip("/"):
        return fully_qualified("", "/" + namespace.strip("/"))
    return ""


def mangle(name: str) -> str:
    """A name as one key chunk: each ``/`` -> ``%``; an empty name is ``%``."""
    return name.replace("/", "%") or "%"


def data_key(domain_id: int, topic: str, dds_type: str, type_hash: str) -> str:
    """The key rmw_zenoh publishes ``topic`` (fully qualified) on."""
    return f"{domain_id}/{topic.lstrip('/')}/{dds_type}/{type_hash}"


@dataclass(frozen=True)
class Qos:
    """The QoS an endpoint announces (only what the driver and mocap use)."""

    reliable: bool = True
    transient_local: bool = False
    depth: int = 10

    def keyexpr(self) -> str:
        """rmw_zenoh's ``qos_to_keyexpr``: ``reliability:durability:history,depth:deadline:lifespan:liveliness``
        with a field left empty when it is rmw_zenoh's default."""
        reliability = "" if self.reliable else str(_BEST_EFFORT)
        durability = str(_TRANSIENT_LOCAL) if self.transient_local else ""
        depth = "" if self.depth == _DEFAULT_DEPTH else str(self.depth)
        return f"{reliability}:{durability}:,{depth}:,:,:,,"


def node_token(domain_id: int, zid: str, node_id: int, namespace: str, node: str, enclave: str = "") -> str:
    return "/".join([LIVELINESS_PREFIX, str(domain_id), zid, str(node_id), str(node_id), NODE, mangle(enclave),
                     mangle(namespace), node])  # fmt: skip


def entity_token(domain_id: int, zid: str, node_id: int, entity_id: int, kind: str, namespace: str, node: str,
                 topic: str, dds_type: str, type_hash: str, qos: Qos, enclave: str = "") -> str:  # fmt: skip
    """The token of a publisher (:data:`PUBLISHER`) or subscription (:data:`SUBSCRIPTION`) on ``topic``."""
    if kind not in (PUBLISHER, SUBSCRIPTION):
        raise ValueError(f"entity kind {kind!r}: {PUBLISHER} or {SUBSCRIPTION}")
    return "/".join([LIVELINESS_PREFIX, str(domain_id), zid, str(node_id), str(entity_id), kind, mangle(enclave),
                     mangle(namespace), node, mangle(topic), dds_type, type_hash, qos.keyexpr()])  # fmt: skip


def gid_of(token: str) -> bytes:
    return hashlib.blake2b(token.encode(), digest_size=GID_BYTES).digest()


@dataclass(frozen=True)
class Attachment:
    sequence: int
    source_timestamp_ns: int
    gid: bytes

    def to_bytes(self) -> bytes:
        if len(self.gid) != GID_BYTES:
            raise ValueError(f"a GID has {GID_BYTES} bytes, not {len(self.gid)}")
        return z_serialize((Int64(self.sequence), Int64(self.source_timestamp_ns), bytes(self.gid))).to_bytes()

    @classmethod
    def from_bytes(cls, raw: bytes) -> Attachment:
        """Parse an attachment; :class:`ValueError` saying why if it is not rmw_zenoh's."""
        try:
            sequence, stamp, gid = z_deserialize(tuple[Int64, Int64, bytes], ZBytes(bytes(raw)))
        except (ZDeserializeError, ValueError, TypeError) as exc:
            raise ValueError(f"not an rmw_zenoh attachment ({len(raw)} bytes: {exc})") from None
        if len(gid) != GID_BYTES:
            raise ValueError(f"rmw_zenoh attachment with a {len(gid)}-byte GID (expected {GID_BYTES})")
        return cls(int(sequence), int(stamp), bytes(gid))
