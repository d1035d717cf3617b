"""Headless Chromium driven over the DevTools protocol, enough to open a page and screenshot it.

``chromium --screenshot`` returns before the Rerun viewer has loaded (see STACK-NOTES), so the
browser is started with ``--remote-debugging-port`` and told over a websocket (a minimal RFC 6455
client on the standard library: text frames out, masked; frames in, reassembled) to navigate and
capture. WebGPU finds no adapter headless; the viewer falls back to WebGL2 on SwiftShader.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import tempfile
import time
import urllib.request
from urllib.parse import urlparse


def free_port() -> int:
    """A currently free loopback TCP port."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class CdpError(RuntimeError):
    """The browser did not start, answer, or do what it was asked."""


class WebSocket:
    """One client connection: ``send(text)``, ``recv() -> text`` (pings answered, close raises)."""

    def __init__(self, url: str, timeout_s: float = 30.0) -> None:
        parts = urlparse(url)
        self.sock = socket.create_connection((parts.hostname, parts.port or 80), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET {parts.path or '/'} HTTP/1.1\r\nHost: {parts.netloc}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
                           ).encode())  # fmt: skip
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise CdpError(f"{url}: connection closed during the websocket handshake")
            head += chunk
        status = head.split(b"\r\n", 1)[0]
        if b" 101 " not in status + b" ":
            raise CdpError(f"{url}: websocket handshake refused: {status.decode(errors='replace')}")
        self._buffer = head.split(b"\r\n\r\n", 1)[1]

    def _read(self, n: int) -> bytes:
        while len(self._buffer) < n:
            chunk = self.sock.recv(max(65536, n - len(self._buffer)))
            if not chunk:
                raise CdpError("the browser closed the DevTools connection")
            self._buffer += chunk
        data, self._buffer = self._buffer[:n], self._buffer[n:]
        return data

    def _send_frame(self, opcode: int, payload: bytes) -> None:
        n = len(payload)
        length = bytes([0x80 | n]) if n < 126 else (
            struct.pack("!BH", 0x80 | 126, n) if n < 65536 else struct.pack("!BQ", 0x80 | 127, n))
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(bytes([0x80 | opcode]) + length + mask + masked)

    def send(self, text: str) -> None:
        self._send_frame(0x1, text.encode())

    def recv(self) -> str:
        message = b""
        while True:
            first, second = self._read(2)
            n = second & 0x7F
            if n == 126:
                n = struct.unpack("!H", self._read(2))[0]
            elif n == 127:
                n = struct.unpack("!Q", self._read(8))[0]
            mask = self._read(4) if second & 0x80 else None
            payload = self._read(n)
            if mask:
                payload = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
            opcode = first & 0x0F
            if opcode == 0x9:  # ping
                self._send_frame(0xA, payload)
                continue
            if opcode == 0x8:
                raise CdpError("the browser closed the DevTools connection")
            if opcode in (0x0, 0x1, 0x2):
                message += payload
                if first & 0x80:  # the last fragment
                    return message.decode()

    def close(self) -> None:
        try:
            self._send_frame(0x8, b"")
        except OSError:
            pass
        self.sock.close()


class HeadlessChromium:
    """``with HeadlessChromium() as browser: browser.navigate(url); browser.screenshot(path)``."""

    def __init__(self, width: int = 1600, height: int = 1000, executable: str | None = None) -> None:
        self.executable = executable or shutil.which("chromium") or shutil.which("chromium-browser")
        if self.executable is None:
            raise CdpError("no chromium found: install it (Debian: apt-get install -y chromium fonts-dejavu-core)")
        self.size = (width, height)
        self.proc: subprocess.Popen | None = None
        self.ws: WebSocket | None = None
        self._next_id = 0
        self._profile = tempfile.TemporaryDirectory(prefix="sm2ith-chromium-")

    def start(self, timeout_s: float = 30.0) -> None:
        port = free_port()  # for the DevTools endpoint
        self.proc = subprocess.Popen(
            [self.executable, "--headless=new", "--no-sandbox", f"--remote-debugging-port={port}",
             f"--user-data-dir={self._profile.name}", f"--window-size={self.size[0]},{self.size[1]}",
             "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-first-run", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
        deadline = time.monotonic() + timeout_s
        while True:
            if self.proc.poll() is not None:
                raise CdpError(f"chromium exited with {self.proc.returncode} before its DevTools port opened")
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as answer:
                    pages = [t for t in json.load(answer) if t.get("type") == "page"]
                if pages:
                    break
            except OSError:
                pass
            if time.monotonic() > deadline:
                raise CdpError(f"chromium's DevTools port {port} did not answer within {timeout_s:g} s")
            time.sleep(0.2)
        self.ws = WebSocket(pages[0]["webSocketDebuggerUrl"])

    def call(self, method: str, timeout_s: float = 120.0, **params: object) -> dict:
        """Send one command and wait for its answer (events in between are skipped)."""
        assert self.ws is not None, "start() first"
        self._next_id += 1
        self.ws.sock.settimeout(timeout_s)
        self.ws.send(json.dumps({"id": self._next_id, "method": method, "params": params}))
        while True:
            try:
                reply = json.loads(self.ws.recv())
            except TimeoutError as exc:
                raise CdpError(f"{method}: no answer within {timeout_s:g} s") from exc
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise CdpError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def navigate(self, url: str) -> None:
        result = self.call("Page.navigate", url=url)
        if result.get("errorText"):
            raise CdpError(f"cannot open {url}: {result['errorText']}")

    def evaluate(self, expression: str) -> object:
        return self.call("Runtime.evaluate", expression=expression, returnByValue=True).get("result", {}).get("value")

    def screenshot(self, path: str, timeout_s: float = 180.0) -> int:
        """Write a PNG of the page (the viewer may block while it ingests: a long timeout); its size in bytes."""
        data = base64.b64decode(self.call("Page.captureScreenshot", timeout_s=timeout_s, format="png")["data"])
        with open(path, "wb") as out:
            out.write(data)
        return len(data)

    def stop(self) -> None:
        if self.ws is not None:
            self.ws.close()
            self.ws = None
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)  # chromium's own process group (start_new_session)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self._profile.cleanup()

    def __enter__(self) -> HeadlessChromium:
        self.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.stop()
