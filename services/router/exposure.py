"""Whether the router is open to the network: listening beyond this host with nobody authenticated.

A router is *authenticated* when its config checks user/passwords (``transport/auth/usrpwd``
dictionary) or client certificates (``transport/link/tls/enable_mtls``); an endpoint is *local*
when it is loopback or a Unix socket. An unauthenticated router with a non-local endpoint lets any
host that reaches the port join, read everything and command the robot: :func:`open_endpoints`
names those endpoints so the router can say so at start-up.
"""

from __future__ import annotations

import ipaddress
import json

import zenoh

SECURED_VARIANT = "deploy/SECURITY.md; containers: -f deploy/compose/secure.yml"
LOCAL_HOSTS = {"localhost"}


def host_of(endpoint: str) -> str | None:
    """``tcp/0.0.0.0:7447`` -> ``0.0.0.0``, ``tls/[::1]:7447#iface=lo`` -> ``::1``; None for a Unix socket."""
    proto, _, address = endpoint.partition("/")
    if proto.startswith("unixsock") or proto == "unixpipe":
        return None
    address = address.split("?", 1)[0].split("#", 1)[0]
    host = address.rpartition(":")[0] if ":" in address else address
    return host.strip("[]")


def is_local(endpoint: str) -> bool:
    host = host_of(endpoint)
    if host is None or host.lower() in LOCAL_HOSTS:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: assume it resolves to a network interface


def _value(config: zenoh.Config, key: str) -> object:
    return json.loads(config.get_json(key))


def is_authenticated(config: zenoh.Config) -> bool:
    return bool(_value(config, "transport/auth/usrpwd/dictionary_file")) or \
        _value(config, "transport/link/tls/enable_mtls") is True  # fmt: skip


def open_endpoints(config: zenoh.Config, listen: list[str]) -> list[str]:
    """The endpoints of ``listen`` that anyone on the network may join (see the module docstring)."""
    if is_authenticated(config):
        return []
    return [endpoint for endpoint in listen if not is_local(endpoint)]


def open_warning(endpoints: list[str]) -> str:
    return (f"listening on {', '.join(endpoints)} WITHOUT authentication or encryption: any host that reaches "
            f"it can join, read every topic and command the robot. Listen on loopback only (--listen "
            f"tcp/127.0.0.1:7447) or use the secured configuration ({SECURED_VARIANT})")  # fmt: skip
