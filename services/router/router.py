"""The router service (see :mod:`services.router`)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import threading
from collections.abc import Sequence

import zenoh

from services.router import __doc__ as ROUTER_DOC
from services.router.exposure import open_endpoints, open_warning
from services.runtime import Node, ServiceConfig, run_node, service_parser, zenoh_config

SERVICE = "router"
#: How often the session list is reconciled with the transport events (s).
RECONCILE_S = 0.25


def describe_transport(transport: zenoh.Transport) -> str:
    """``client 1f3a...`` for a log line."""
    return f"{str(transport.whatami).lower()} {transport.zid}"


def router_node(config: ServiceConfig) -> Node:
    """A :class:`Node` whose session is a router, whatever mode the env or file asked for."""
    if config.mode != "router":
        config = dataclasses.replace(config, mode="router")
    return Node(config)


class SessionLog:
    """Logs each session that connects or leaves, once.

    Transport events are the fast path; a periodic comparison with ``info.transports()`` catches a
    session that connected while the event listener was being declared.
    """

    def __init__(self, node: Node) -> None:
        self.node = node
        self.known: dict[str, str] = {}
        self._lock = threading.Lock()

    def update(self, transport: zenoh.Transport, connected: bool) -> None:
        zid = str(transport.zid)
        with self._lock:
            if connected == (zid in self.known):
                return
            if connected:
                self.known[zid] = describe_transport(transport)
            description = self.known.pop(zid) if not connected else self.known[zid]
        self.node.log.info("session %s: %s", "connected" if connected else "disconnected", description)

    def on_event(self, event: zenoh.TransportEvent) -> None:
        self.update(event.transport, event.kind == zenoh.SampleKind.PUT)

    def reconcile(self) -> None:
        current = {str(t.zid): t for t in self.node.session.info.transports()}
        for transport in current.values():
            self.update(transport, True)
        with self._lock:
            gone = [zid for zid in self.known if zid not in current]
        for zid in gone:
            with self._lock:
                description = self.known.pop(zid, None)
            if description is not None:
                self.node.log.info("session disconnected: %s", description)


def serve(node: Node, _args: argparse.Namespace) -> int:
    """Log the listen endpoints, then every session that connects or leaves, until stopped."""
    config = zenoh_config(node.config)
    listen = json.loads(config.get_json("listen/endpoints"))
    node.log.info("router %s listening on %s", node.session.zid(), listen)
    exposed = open_endpoints(config, listen)
    if exposed:
        node.log.warning("%s", open_warning(exposed))
    sessions = SessionLog(node)
    listener = node.session.info.declare_transport_events_listener(sessions.on_event, history=True)
    node.set_state("running")
    try:
        while not node.wait(RECONCILE_S):
            sessions.reconcile()
    finally:
        listener.undeclare()
    node.log.info("router stopping (%d session(s) connected)", len(node.session.info.transports()))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = service_parser(SERVICE, ROUTER_DOC)
    return run_node(parser, SERVICE, serve, argv, node_factory=router_node, mode="router")
