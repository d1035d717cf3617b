"""Fixtures of the runtime tests."""

from __future__ import annotations

import pytest

from services.runtime import load_config, open_session


@pytest.fixture
def endpoint(free_port):
    """An in-process Zenoh router on a free loopback port."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = open_session(load_config("router", {"listen": (ep,)}, env={}, mode="router"))
    yield ep
    router.close()
