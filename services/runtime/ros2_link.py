"""ROS 2 topics on a Zenoh session, the way the robot's side puts them there (:class:`Ros2Transport`):

- ``bridge`` (default): zenoh-bridge-ros2dds — the key is the fully qualified topic without its leading
  ``/`` (``/r100_0000/cmd_vel`` -> ``r100_0000/cmd_vel``), the payload the CDR bytes;
- ``rmw_zenoh``: ROS 2 nodes on ``RMW_IMPLEMENTATION=rmw_zenoh_cpp`` — the keys, per-sample attachments
  and liveliness tokens of :mod:`services.runtime.rmw_zenoh`, the type hash of the configured distro.

:class:`Ros2Link` publishes and subscribes; under ``rmw_zenoh`` it announces itself to the ROS 2 graph as
one node (``ros2 node list``, ``ros2 topic info -v`` see it) and ignores samples without an attachment,
as rmw_zenoh does.
"""

from __future__ import annotations

import argparse
import itertools
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from services.runtime import rmw_zenoh as rz
from services.runtime.ros2_types import DEFAULT_DISTRO, DISTROS, check_type_hash, dds_type_name, type_hash

TRANSPORTS = ("bridge", "rmw_zenoh")
OnPayload = Callable[[bytes, str], None]
OnReject = Callable[[str, str], None]


@dataclass(frozen=True)
class Ros2Transport:
    kind: str = "bridge"
    domain_id: int = 0
    namespace: str = ""  # of the topics given relative: "" or "/r100_0000"
    distro: str = DEFAULT_DISTRO
    type_hashes: Mapping[str, str] = field(default_factory=dict)  # ROS type -> hash, over the distro's

    def __post_init__(self) -> None:
        if self.kind not in TRANSPORTS:
            raise ValueError(f"ROS 2 transport {self.kind!r}: one of {', '.join(TRANSPORTS)}")
        if not 0 <= self.domain_id <= 232:
            raise ValueError(f"ROS_DOMAIN_ID {self.domain_id} is not in 0..232")
        if self.distro not in DISTROS:
            raise ValueError(f"ROS 2 distro {self.distro!r}: one of {', '.join(DISTROS)}")
        object.__setattr__(self, "namespace", rz.check_namespace(self.namespace))
        for value in self.type_hashes.values():
            check_type_hash(value)

    def topic(self, name: str) -> str:
        return rz.fully_qualified(self.namespace, name)

    def type_hash(self, msgtype: str) -> str:
        return self.type_hashes.get(msgtype) or type_hash(msgtype, self.distro)

    def key(self, topic: str, msgtype: str) -> str:
        """The Zenoh key of ``topic`` (relative to :attr:`namespace` unless absolute) carrying ``msgtype``."""
        fq = self.topic(topic)
        if self.kind == "bridge":
            return fq.lstrip("/")
        return rz.data_key(self.domain_id, fq, dds_type_name(msgtype), self.type_hash(msgtype))


class Ros2Publisher:
    def __init__(self, publisher, key: str, gid: bytes | None) -> None:
        self.key, self.gid = key, gid
        self._publisher = publisher
        self._sequence = itertools.count(1)
        self._lock = threading.Lock()

    def put(self, payload: bytes) -> None:
        if self.gid is None:
            self._publisher.put(payload)
            return
        with self._lock:  # sequence numbers in publication order
            attachment = rz.Attachment(next(self._sequence), time.time_ns(), self.gid)
            self._publisher.put(payload, attachment=attachment.to_bytes())


class Ros2Link:
    """The ROS 2 endpoints of one service on ``session`` (``node`` names it in the ROS 2 graph)."""

    def __init__(self, session, transport: Ros2Transport, node: str) -> None:
        self.session, self.transport, self.node = session, transport, node
        self.tokens: list[str] = []
        self._entities: list = []
        self._ids = itertools.count(1)
        self._zid = str(session.info.zid())
        if transport.kind == "rmw_zenoh":
            self._announce(rz.node_token(transport.domain_id, self._zid, 0, transport.namespace, node))

    def _announce(self, token: str) -> None:
        self._entities.append(self.session.liveliness().declare_token(token))
        self.tokens.append(token)

    def _entity_token(self, kind: str, topic: str, msgtype: str, qos: rz.Qos) -> str:
        t = self.transport
        return rz.entity_token(t.domain_id, self._zid, 0, next(self._ids), kind, t.namespace, self.node,
                               t.topic(topic), dds_type_name(msgtype), t.type_hash(msgtype), qos)  # fmt: skip

    def publisher(self, topic: str, msgtype: str, qos: rz.Qos = rz.Qos()) -> Ros2Publisher:
        key = self.transport.key(topic, msgtype)
        gid = None
        if self.transport.kind == "rmw_zenoh":
            token = self._entity_token(rz.PUBLISHER, topic, msgtype, qos)
            gid = rz.gid_of(token)
        publisher = self.session.declare_publisher(key)
        self._entities.append(publisher)
        if gid is not None:
            self._announce(token)
        return Ros2Publisher(publisher, key, gid)

    def subscribe(self, topic: str, msgtype: str, on_payload: OnPayload, on_reject: OnReject | None = None,
                  qos: rz.Qos = rz.Qos()) -> str:  # fmt: skip
        """Call ``on_payload(payload, key)`` for each sample (``on_reject(key, reason)`` for a sample rmw_zenoh
        would drop); returns the key."""
        key = self.transport.key(topic, msgtype)
        checked = self.transport.kind == "rmw_zenoh"

        def on_sample(sample) -> None:
            where = str(sample.key_expr)
            if checked:
                raw = sample.attachment
                try:
                    if raw is None:
                        raise ValueError("no attachment (rmw_zenoh drops such samples)")
                    rz.Attachment.from_bytes(raw.to_bytes())
                except ValueError as exc:
                    if on_reject is not None:
                        on_reject(where, str(exc))
                    return
            on_payload(sample.payload.to_bytes(), where)

        self._entities.append(self.session.declare_subscriber(key, on_sample))
        if checked:
            self._announce(self._entity_token(rz.SUBSCRIPTION, topic, msgtype, qos))
        return key

    def publishers_seen(self, timeout_s: float = 0.5) -> list[str]:
        """rmw_zenoh: the publisher tokens on this domain (to tell why nothing arrives on a key)."""
        if self.transport.kind != "rmw_zenoh":
            return []
        replies = self.session.liveliness().get(f"{rz.LIVELINESS_PREFIX}/{self.transport.domain_id}/**",
                                                timeout=timeout_s)  # fmt: skip
        keys = [str(r.ok.key_expr) for r in replies if r.ok is not None]
        return sorted(k for k in keys if f"/{rz.PUBLISHER}/" in k)

    def close(self) -> None:
        for entity in reversed(self._entities):
            try:
                entity.undeclare()
            except Exception:  # the session may be closing
                pass
        self._entities.clear()


def add_transport_options(group) -> None:
    """``--ros2-transport``, ``--ros2-domain-id``, ``--ros2-namespace``, ``--ros2-distro``, ``--ros2-type-hash``."""
    group.add_argument("--ros2-transport", choices=TRANSPORTS, default="bridge",
                       help="how the robot's ROS 2 reaches Zenoh: zenoh-bridge-ros2dds (default) or rmw_zenoh_cpp")
    group.add_argument("--ros2-domain-id", type=int, default=0, metavar="ID",
                       help="rmw_zenoh: the robot's ROS_DOMAIN_ID (default 0)")
    group.add_argument("--ros2-namespace", default="", metavar="NS",
                       help="namespace of the topics given relative, e.g. /r100_0000 (default none)")
    group.add_argument("--ros2-distro", choices=tuple(DISTROS), default=DEFAULT_DISTRO,
                       help=f"rmw_zenoh: the robot's ROS 2 distro, whose type hashes the keys carry "
                            f"(default {DEFAULT_DISTRO}; humble: TypeHashNotSupported)")
    group.add_argument("--ros2-type-hash", action="append", default=[], metavar="TYPE=HASH",
                       help="rmw_zenoh: use this hash for a type, e.g. geometry_msgs/msg/Twist=RIHS01_<64 hex> "
                            "(what `ros2 topic info -v` prints on the robot); repeatable")  # fmt: skip


def transport_of_args(args: argparse.Namespace) -> Ros2Transport:
    """The :class:`Ros2Transport` of :func:`add_transport_options`' options; :class:`ValueError` if invalid."""
    hashes = {}
    for item in args.ros2_type_hash:
        msgtype, sep, value = item.partition("=")
        if not sep or not msgtype:
            raise ValueError(f"--ros2-type-hash {item!r}: give TYPE=HASH, e.g. geometry_msgs/msg/Twist=RIHS01_…")
        dds_type_name(msgtype)
        hashes[msgtype] = value
    return Ros2Transport(args.ros2_transport, args.ros2_domain_id, args.ros2_namespace, args.ros2_distro, hashes)
