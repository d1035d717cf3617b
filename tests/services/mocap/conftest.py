"""Fixtures of the mocap tests: an in-process Zenoh router on loopback and nodes connected to it."""

from __future__ import annotations

import pytest

from services.runtime import Node, load_config, open_session


@pytest.fixture
def router_endpoint(free_port):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session(load_config("router", {"listen": (endpoint,)}, env={}, mode="router"))
    yield endpoint
    router.close()


@pytest.fixture
def nodes(router_endpoint):
    """``nodes(service, **config_fields)``: a Node connected only to the test router (closed at the end)."""
    made: list[Node] = []

    def make(service: str, **fields) -> Node:
        node = Node(load_config(service, {"connect": (router_endpoint,)}, env={}, **fields), handle_signals=False)
        made.append(node)
        return node

    yield make
    for node in made:
        node.close()
