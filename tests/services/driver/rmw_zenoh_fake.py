"""A stand-in for a ROS 2 node on rmw_zenoh_cpp: a real Zenoh session putting on Zenoh what ros2/rmw_zenoh's
docs/design.md says such a node puts there — written out here from that document (f-strings and
``struct``), not with the code under test:

- data keys ``<domain>/<topic without '/'>/<pkg>::msg::dds_::<Name>_/<type hash>``;
- an attachment per sample: int64 LE sequence number, int64 LE source timestamp (ns), 1 byte GID length
  (16), the 16 GID bytes;
- liveliness tokens ``@ros2_lv/<domain>/<zid>/<nid>/<eid>/<NN|MP|MS>/<enclave>/<namespace>/<node>[/<topic>/
  <type>/<hash>/<qos>]``, names with ``/`` -> ``%``.

The type hashes are the Jazzy ones `ros2 topic info -v` prints (REP-2016, RIHS01).
"""

from __future__ import annotations

import struct
import threading
import time
from dataclasses import dataclass

import zenoh

JAZZY_HASHES = {
    "geometry_msgs/msg/Twist": "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "nav_msgs/msg/Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "geometry_msgs/msg/PoseArray": "RIHS01_af0cc36d190e104d546d168d6b39df04fa4b4ccecf59cb4c9ed328d3d5004aa0",
}
ATTACHMENT = struct.Struct("<qqB16s")


def dds_name(msgtype: str) -> str:
    package, _, name = msgtype.split("/")
    return f"{package}::msg::dds_::{name}_"


def data_key(topic: str, msgtype: str, domain: int = 0, type_hash: str | None = None) -> str:
    return f"{domain}/{topic.lstrip('/')}/{dds_name(msgtype)}/{type_hash or JAZZY_HASHES[msgtype]}"


def attachment(sequence: int, stamp_ns: int, gid: bytes) -> bytes:
    return ATTACHMENT.pack(sequence, stamp_ns, len(gid), gid)


@dataclass(frozen=True)
class Received:
    key: str
    payload: bytes
    attachment: bytes | None

    def parsed(self) -> tuple[int, int, int, bytes]:
        """(sequence, source timestamp ns, GID length byte, GID); struct.error unless it is 33 bytes."""
        assert self.attachment is not None, f"a sample on {self.key} without an attachment"
        return ATTACHMENT.unpack(self.attachment)


class FakeRos2Node:
    """One node (``name`` in ``namespace``) on domain ``domain``; closes its entities with :meth:`close`."""

    def __init__(self, session, name: str, namespace: str = "/", domain: int = 0) -> None:
        self.session, self.name, self.domain = session, name, domain
        self.ns = namespace.replace("/", "%") or "%"
        self.zid = str(session.info.zid())
        self._entities = [session.liveliness().declare_token(f"@ros2_lv/{domain}/{self.zid}/0/0/NN/%/{self.ns}/{name}")]
        self._eid = 10
        self.graph: set[str] = set()
        self._graph_changed = threading.Condition()
        self._entities.append(session.liveliness().declare_subscriber(f"@ros2_lv/{domain}/**", self._on_token,
                                                                      history=True))  # fmt: skip

    def _on_token(self, sample) -> None:
        with self._graph_changed:
            (self.graph.add if sample.kind == zenoh.SampleKind.PUT else self.graph.discard)(str(sample.key_expr))
            self._graph_changed.notify_all()

    def wait_graph(self, predicate, timeout_s: float = 10.0) -> bool:
        with self._graph_changed:
            return self._graph_changed.wait_for(lambda: predicate(self.graph), timeout_s)

    def _token(self, kind: str, topic: str, msgtype: str, type_hash: str | None, qos: str) -> str:
        self._eid += 1
        type_hash = type_hash or JAZZY_HASHES[msgtype]
        return (f"@ros2_lv/{self.domain}/{self.zid}/0/{self._eid}/{kind}/%/{self.ns}/{self.name}/"
                f"{topic.replace('/', '%')}/{dds_name(msgtype)}/{type_hash}/{qos}")  # fmt: skip

    def publisher(self, topic: str, msgtype: str, type_hash: str | None = None) -> FakePublisher:
        self._entities.append(self.session.liveliness().declare_token(self._token("MP", topic, msgtype, type_hash,
                                                                                  "::,7:,:,:,,")))  # fmt: skip
        publisher = self.session.declare_publisher(data_key(topic, msgtype, self.domain, type_hash))
        self._entities.append(publisher)
        return FakePublisher(publisher, bytes(range(100, 116)))

    def subscribe(self, topic: str, msgtype: str) -> Inbox:
        inbox = Inbox()
        self._entities.append(self.session.declare_subscriber(data_key(topic, msgtype, self.domain), inbox.on_sample))
        self._entities.append(self.session.liveliness().declare_token(self._token("MS", topic, msgtype, None,
                                                                                  "::,10:,:,:,,")))  # fmt: skip
        return inbox

    def close(self) -> None:
        for entity in reversed(self._entities):
            entity.undeclare()


class FakePublisher:
    def __init__(self, publisher, gid: bytes) -> None:
        self.publisher, self.gid, self.sequence = publisher, gid, 0

    def put(self, payload: bytes, with_attachment: bool = True) -> None:
        self.sequence += 1
        extra = {"attachment": attachment(self.sequence, time.time_ns(), self.gid)} if with_attachment else {}
        self.publisher.put(payload, **extra)

    def keep_publishing(self, payload: bytes, stop: threading.Event, period_s: float = 0.02) -> threading.Thread:
        """Publish ``payload`` every ``period_s`` until ``stop`` (a robot's odometry stream)."""

        def loop() -> None:
            while not stop.wait(period_s):
                self.put(payload)

        thread = threading.Thread(target=loop, daemon=True)
        thread.start()
        return thread


class Inbox:
    """Samples received, with their attachments."""

    def __init__(self) -> None:
        self.samples: list[Received] = []
        self._arrived = threading.Condition()

    def on_sample(self, sample) -> None:
        raw = sample.attachment.to_bytes() if sample.attachment is not None else None
        with self._arrived:
            self.samples.append(Received(str(sample.key_expr), sample.payload.to_bytes(), raw))
            self._arrived.notify_all()

    def wait(self, count: int, timeout_s: float = 10.0) -> bool:
        with self._arrived:
            return self._arrived.wait_for(lambda: len(self.samples) >= count, timeout_s)
