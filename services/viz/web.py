"""The hosted web viewer's settings: ``--serve-web``'s value and the URL a browser opens.

The viz's gRPC server keeps the recording (up to its memory limit) and streams it to every viewer
that connects; the web server only serves the viewer's page and its WebAssembly. The page learns
where the data is from its ``?url=`` parameter, so the URL to open names both ports.
"""

from __future__ import annotations

import argparse
import socket
from dataclasses import dataclass
from urllib.parse import quote

DEFAULT_WEB_PORT = 9090
DEFAULT_GRPC_PORT = 9876


@dataclass(frozen=True)
class WebSpec:
    """``--serve-web``'s value: off, on (ports from ``--web-port`` / ``--grpc-port`` or the defaults), or ports."""

    enabled: bool = False
    web_port: int | None = None
    grpc_port: int | None = None


def _port(text: str, what: str) -> int:
    if not text.isdigit() or not 0 < int(text) < 65536:
        raise argparse.ArgumentTypeError(f"{what} port {text!r} is not a number in 1..65535")
    return int(text)


def web_spec(text: str) -> WebSpec:
    """``off`` | ``on`` | ``WEB_PORT`` | ``WEB_PORT:GRPC_PORT`` (one word, so a scenario variable can hold it)."""
    word = text.strip().lower()
    if word in ("off", "no", "false", "0", ""):
        return WebSpec()
    if word in ("on", "yes", "true"):
        return WebSpec(enabled=True)
    web, colon, grpc = word.partition(":")
    return WebSpec(True, _port(web, "web viewer"), _port(grpc, "gRPC") if colon else None)


def grpc_url(host: str, grpc_port: int) -> str:
    return f"rerun+http://{host}:{grpc_port}/proxy"


def viewer_url(host: str, web_port: int, grpc_port: int) -> str:
    """What a browser opens: the viewer's page, told where the gRPC server is (both on ``host``)."""
    return f"http://{host}:{web_port}/?url={quote(grpc_url(host, grpc_port), safe='')}"


def this_host() -> str:
    """A name other machines may reach this one by (the host name; the user may know a better one)."""
    return socket.gethostname() or "localhost"
