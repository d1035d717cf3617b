"""ROS 2 message types without a ROS 2 installation, through ``rosbags``' type stores.

- CDR: :func:`serialize` / :func:`deserialize` (``rosbags.typesys`` ``serialize_cdr`` /
  ``deserialize_cdr``), little-endian CDR as ROS 2 sends it; anything else raises :class:`CdrError`.
- Names as rmw_zenoh puts them in its key expressions: the DDS type name (:func:`dds_type_name`,
  ``geometry_msgs/msg/Twist`` -> ``geometry_msgs::msg::dds_::Twist_``) and the REP-2016 type hash
  (:func:`type_hash`, ``RIHS01_<sha256>``, computed by rosbags from the distro's type definitions; Humble
  has no type hashes, its rmw_zenoh writes ``TypeHashNotSupported``).

``rosbags`` is imported on first use: a process that lacks it gets :class:`Ros2TypesUnavailable` saying
how to install it.
"""

from __future__ import annotations

import functools
import importlib
import re

#: ``--ros2-distro`` -> the rosbags store of that distro's message definitions.
DISTROS = {"humble": "ROS2_HUMBLE", "jazzy": "ROS2_JAZZY", "kilted": "ROS2_KILTED"}
DEFAULT_DISTRO = "jazzy"
#: What rmw_zenoh on a distro without type hashes (Humble) writes in place of the hash.
NO_TYPE_HASH = "TypeHashNotSupported"
TYPE_HASH_PATTERN = re.compile(rf"^(RIHS01_[0-9a-f]{{64}}|{NO_TYPE_HASH})$")
ROSBAGS_HINT = "pip install 'rosbags>=0.11,<0.12'"
CDR_LE = b"\x00\x01"  # encapsulation kind of little-endian plain CDR (then 2 option bytes)


class CdrError(ValueError):
    """A payload that is not the expected CDR message."""


class Ros2TypesUnavailable(RuntimeError):
    """``rosbags`` is not installed; the message says how to install it."""


@functools.lru_cache(maxsize=None)
def typestore(distro: str = DEFAULT_DISTRO):
    """The rosbags type store of ``distro`` (one of :data:`DISTROS`)."""
    if distro not in DISTROS:
        raise ValueError(f"unknown ROS 2 distro {distro!r}: one of {', '.join(DISTROS)}")
    try:
        typesys = importlib.import_module("rosbags.typesys")
    except ImportError as exc:
        raise Ros2TypesUnavailable(f"ROS 2 messages need rosbags ({exc}): {ROSBAGS_HINT}") from None
    return typesys.get_typestore(getattr(typesys.Stores, DISTROS[distro]))


def message(msgtype: str, distro: str = DEFAULT_DISTRO, **fields):
    """A rosbags message object of ``msgtype`` (e.g. ``geometry_msgs/msg/Vector3``)."""
    return typestore(distro).types[msgtype](**fields)


def serialize(msg, msgtype: str, distro: str = DEFAULT_DISTRO) -> bytes:
    return bytes(typestore(distro).serialize_cdr(msg, msgtype))


def deserialize(payload: bytes, msgtype: str, distro: str = DEFAULT_DISTRO):
    """The message in ``payload``; :class:`CdrError` if it is not a little-endian CDR ``msgtype``."""
    store = typestore(distro)
    data = bytes(payload)
    if len(data) < 4 or data[:2] != CDR_LE:
        raise CdrError(f"not little-endian CDR (header {data[:4].hex() or 'missing'})")
    try:
        return store.deserialize_cdr(data, msgtype)
    except Exception as exc:  # rosbags raises struct/index/assertion/unicode errors on a bad payload
        raise CdrError(f"{len(data)} bytes are not a {msgtype}: {type(exc).__name__}: {exc}") from None


def dds_type_name(msgtype: str) -> str:
    """``pkg/msg/Name`` -> ``pkg::msg::dds_::Name_``, the type name rmw_zenoh puts in its keys."""
    parts = msgtype.split("/")
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"a ROS 2 type is 'package/msg/Name', not {msgtype!r}")
    package, kind, name = parts
    return f"{package}::{kind}::dds_::{name}_"


def type_hash(msgtype: str, distro: str = DEFAULT_DISTRO) -> str:
    """The REP-2016 hash rmw_zenoh of ``distro`` puts in ``msgtype``'s keys."""
    if distro == "humble":
        typestore(distro)  # same error as the other distros when rosbags is missing
        return NO_TYPE_HASH
    return typestore(distro).hash_rihs01(msgtype)


def check_type_hash(value: str) -> str:
    """``value`` if it is a type hash as rmw_zenoh writes it, else :class:`ValueError` saying the form."""
    if not TYPE_HASH_PATTERN.match(value):
        raise ValueError(f"type hash {value!r} is neither RIHS01_ and 64 lowercase hex digits nor {NO_TYPE_HASH}")
    return value
