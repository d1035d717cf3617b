"""The viz hosting the Rerun web viewer: ``--serve-web``'s value, and a real viz process on loopback
whose web port serves the viewer (its page and its WebAssembly) and whose gRPC server streams what
the viz drew to a reader (the ``rerun`` CLI saving from ``rerun+http://.../proxy``, as a viewer reads)."""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest

from services.replay.synthetic import synthetic_session
from services.runtime import Node
from services.viz.__main__ import _sink_options, live_parser
from services.viz.web import WebSpec, viewer_url, web_spec
from tests.testkit import wait_for

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "recorder"))
from session_kit import HeartbeatWatch, Publisher, services, stop_service  # noqa: E402,F401 (services: fixture)

pytestmark = pytest.mark.timeout(120)
RERUN = Path(sys.executable).with_name("rerun")


@pytest.mark.parametrize(("text", "spec"), [
    ("off", WebSpec()), ("on", WebSpec(True)), ("9090", WebSpec(True, 9090)),
    ("9091:9877", WebSpec(True, 9091, 9877)),
])  # fmt: skip
def test_serve_web_takes_off_on_or_ports_in_one_word(text, spec):
    assert web_spec(text) == spec


@pytest.mark.parametrize("text", ["9090:", "x", "70000", "9090:grpc"])
def test_serve_web_rejects_a_bad_port(text):
    with pytest.raises(argparse.ArgumentTypeError):
        web_spec(text)


def test_the_default_serves_nothing_and_flags_fill_in_the_ports():
    parser = live_parser()
    assert _sink_options(parser.parse_args(["--save", "x.rrd"])).serve_web is False
    bare = _sink_options(parser.parse_args(["--serve-web", "--web-port", "9100"]))
    assert (bare.serve_web, bare.web_port, bare.grpc_port) == (True, 9100, None)
    assert _sink_options(parser.parse_args(["--serve-web", "9100:9200", "--grpc-port", "9200"])).grpc_port == 9200
    with pytest.raises(ValueError, match="contradicts"):
        _sink_options(parser.parse_args(["--serve-web", "9100:9200", "--grpc-port", "9300"]))


def test_the_url_to_open_names_the_grpc_server_encoded():
    assert viewer_url("robot", 9090, 9876) == "http://robot:9090/?url=rerun%2Bhttp%3A%2F%2Frobot%3A9876%2Fproxy"


def _get(url: str) -> tuple[int, bytes]:
    with urllib.request.urlopen(url, timeout=10) as answer:
        return answer.status, answer.read()


def test_live_viz_serves_the_web_viewer_and_streams_over_grpc(router_process, client_config, services, free_port,
                                                              tmp_path):  # fmt: skip
    _, endpoint = router_process()
    web, grpc = free_port(), free_port()
    rrd = tmp_path / "also-saved.rrd"
    proc = services("viz", "--connect", endpoint, "--serve-web", f"{web}:{grpc}", "--save", str(rrd),
                    "--heartbeat-s", "0.2", "--clock", "sim")  # fmt: skip
    with Node(client_config("testpub", endpoint), handle_signals=False) as node:
        watch = HeartbeatWatch(node, "viz")
        watch.wait(lambda hb: hb.state == "running", 30, proc)  # the sinks open before the first heartbeat
        published = Publisher(node).put_all(synthetic_session(steps=6))
        plan_key = next(k for k in published if k.endswith("/plan"))
        watch.wait(lambda hb: hb.rx_ok.get(plan_key, 0) >= published[plan_key] and "queued 0," in hb.detail, 20, proc)

        status, page = _get(f"http://127.0.0.1:{web}/")
        assert status == 200 and b"Rerun" in page, page[:300]
        wasm = re.search(rb'[\w./-]+\.wasm', page) or re.search(rb'[\w./-]+\.js', page)
        assert wasm, page[:2000]
        status, body = _get(f"http://127.0.0.1:{web}/{wasm.group().decode().lstrip('./')}")
        assert status == 200 and len(body) > 10_000  # the viewer itself, not an error page

        # A reader on the gRPC endpoint gets the recording the viz drew (RRD bytes), as a browser's viewer would.
        received = tmp_path / "from-grpc.rrd"
        reader = subprocess.Popen([str(RERUN), "--save", str(received), f"rerun+http://127.0.0.1:{grpc}/proxy"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                  start_new_session=True)  # fmt: skip
        try:  # the rerun entry point is a wrapper with the real client as its child: stop the group
            got = wait_for(lambda: received.exists() and received.stat().st_size > 20_000, 30, poll_s=0.2)
        finally:
            os.killpg(reader.pid, signal.SIGTERM)
            reader.wait(10)
        assert got, f"{received}: {received.stat().st_size if received.exists() else 'not written'}"
        assert received.read_bytes()[:4] == b"RRF2"
    code, out = stop_service(proc)
    assert code == 0, out
    assert "open http://" in out and f"localhost:{web}/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A{grpc}" in out, out
    assert rrd.stat().st_size > 20_000  # --save still writes alongside the served viewer
