"""The router service: routes between clients, logs sessions, stops cleanly, fails clearly."""

from __future__ import annotations

import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from services.router.exposure import is_local, open_endpoints
from services.runtime import Node, load_config

REPO = Path(__file__).resolve().parents[3]
ROBOT_CONFIG = REPO / "deploy" / "zenoh" / "robot.json5"


def line_reader(proc: subprocess.Popen) -> queue.Queue:
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True).start()
    return lines


def wait_line(lines: queue.Queue, needle: str, seen: list[str], timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=0.1)
        except queue.Empty:
            continue
        seen.append(line)
        if needle in line:
            return True
    return False


def test_router_logs_sessions_and_stops_on_sigterm(router_process):
    proc, endpoint = router_process()
    lines, seen = line_reader(proc), []
    with Node(load_config("probe", {"connect": (endpoint,)}, env={}), handle_signals=False) as node:
        assert node.wait_for_services({"router", "probe"}, 10), "the router has a liveliness token too"
        assert wait_line(lines, "session connected: client", seen), seen
    assert wait_line(lines, "session disconnected: client", seen), seen
    proc.send_signal(signal.SIGTERM)
    assert wait_line(lines, "router stopping", seen), seen
    assert proc.wait(10) == 0
    out = "".join(seen)
    assert f"listening on ['{endpoint}']" in out
    assert out.count("session connected") == 1 and "SIGTERM received, stopping" in out
    assert "WITHOUT authentication" not in out, "a loopback-only router is not open to the network"


def test_an_open_router_listening_beyond_loopback_warns_naming_the_endpoint(router_process, free_port):
    exposed = f"tcp/0.0.0.0:{free_port()}"
    proc, loopback = router_process("--zenoh-config", str(ROBOT_CONFIG), "--listen", exposed)
    lines, seen = line_reader(proc), []
    assert wait_line(lines, "WITHOUT authentication", seen), seen
    warning = seen[-1]
    assert "WARNING" in warning and exposed in warning and loopback not in warning
    assert "deploy/SECURITY.md" in warning and "deploy/compose/secure.yml" in warning


@pytest.mark.parametrize(("endpoint", "local"), [
    ("tcp/127.0.0.1:7447", True), ("tcp/127.0.0.2:7447", True), ("tls/localhost:7447", True),
    ("tcp/[::1]:7447", True), ("unixsock-stream//tmp/z.sock", True), ("tcp/0.0.0.0:7447", False),
    ("tcp/[::]:7447", False), ("tcp/192.168.1.10:7447#iface=eth0", False), ("tls/robot.local:7447", False),
])  # fmt: skip
def test_which_endpoints_are_local(endpoint, local):
    assert is_local(endpoint) is local


def test_only_an_unauthenticated_config_has_open_endpoints():
    listen = ["tcp/127.0.0.1:7447", "tcp/0.0.0.0:7447"]
    assert open_endpoints(zenoh.Config.from_file(str(ROBOT_CONFIG)), listen) == ["tcp/0.0.0.0:7447"]
    secure = zenoh.Config.from_file(str(REPO / "deploy/zenoh/secure/router.json5"))  # mTLS + user/password
    assert open_endpoints(secure, ["tls/0.0.0.0:7447"]) == []
    mtls_only = zenoh.Config()
    mtls_only.insert_json5("transport/link/tls/enable_mtls", "true")
    assert open_endpoints(mtls_only, listen) == []


def test_router_on_a_taken_port_exits_with_a_clear_error(router_process):
    _first, endpoint = router_process()
    second = subprocess.run([sys.executable, "-m", "services.router", "--listen", endpoint],
                            capture_output=True, text=True, timeout=30)  # fmt: skip
    assert second.returncode == 2
    assert "could not open a Zenoh router session" in second.stderr and endpoint in second.stderr
