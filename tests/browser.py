"""A real headless Chromium for the tests (Debian's ``chromium``), driven over
the DevTools protocol with a small stdlib websocket client: open a page, take
screenshots (tests/test_view.py; imported like conftest's helpers).

``--virtual-time-budget`` with ``--screenshot`` does not wait for network
fetches (Rerun's web viewer loads a ~30 MB wasm bundle), so the test polls
screenshots over the protocol until the page shows what it must, or a deadline.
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

CHROMIUM = "/usr/bin/chromium"
# No sandbox (root), no GPU, nothing fetched from the internet, a fresh
# profile. WebGL on SwiftShader, the CPU rasteriser: Chromium 156 here falls
# back to it by itself (the viewer drew the arena with and without these two
# flags, 21 s either way), but that automatic WebGL fallback is being phased
# out upstream, so the flags ask for it explicitly.
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
         "--disable-dev-shm-usage", "--mute-audio", "--hide-scrollbars"]


def unavailable():
    """None if Chromium is here or can be installed, else why not (the test skips)."""
    if os.path.exists(CHROMIUM):
        return None
    if not shutil.which("apt-get"):
        return "needs /usr/bin/chromium, or apt-get (Debian) to install it"
    if os.geteuid() != 0:
        return "needs /usr/bin/chromium, or root to apt-get install chromium"
    return None


def chromium() -> str:
    """The browser, installed first with apt-get if missing (as root on Debian,
    as deploy/containers.sh installs podman; the package pulls its libraries).
    A failed install is an error, not a skip."""
    if not os.path.exists(CHROMIUM):
        env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
        lock = ["-o", "DPkg::Lock::Timeout=600"]      # another apt-get on the machine: wait
        for cmd in (["apt-get", *lock, "update", "-q"],
                    ["apt-get", *lock, "install", "-y", "-q", "--no-install-recommends", "chromium"]):
            r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1800)
            if r.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd)} failed: {r.stderr.strip()[-500:]}")
    if not os.path.exists(CHROMIUM):
        raise RuntimeError("apt-get install chromium installed no /usr/bin/chromium")
    return CHROMIUM


class WebSocket:
    """Just enough of RFC 6455 for the DevTools protocol: text frames, masked
    from the client, fragmented and large ones read back whole."""

    def __init__(self, url: str, timeout: float = 30.0):
        assert url.startswith("ws://"), url
        hostport, _, path = url[5:].partition("/")
        host, _, port = hostport.rpartition(":")
        self.sock = socket.create_connection((host, int(port)), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET /{path} HTTP/1.1\r\nHost: {hostport}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                           "Sec-WebSocket-Version: 13\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("websocket handshake: connection closed")
            head += chunk
        head, _, self.buf = head.partition(b"\r\n\r\n")
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise ConnectionError(f"websocket handshake refused: {head[:200]!r}")

    def _exact(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(max(65536, n - len(self.buf)))
            if not chunk:
                raise ConnectionError("websocket closed")
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def send(self, text: str) -> None:
        data = text.encode()
        n = len(data)
        head = bytes([0x81])
        if n < 126:
            head += bytes([0x80 | n])
        elif n < 1 << 16:
            head += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            head += bytes([0x80 | 127]) + struct.pack(">Q", n)
        mask = os.urandom(4)
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def recv(self) -> str:
        parts = []
        while True:
            b0, b1 = self._exact(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._exact(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._exact(8))[0]
            payload = self._exact(n)     # the server does not mask
            op = b0 & 0x0F
            if op == 0x8:
                raise ConnectionError("websocket closed by the browser")
            if op in (0x9, 0xA):         # ping/pong: not used by DevTools
                continue
            parts.append(payload)
            if b0 & 0x80:
                return b"".join(parts).decode()

    def close(self):
        self.sock.close()


class Chromium:
    """A headless Chromium with a fresh profile; ``call`` speaks DevTools to its page."""

    def __init__(self, width=1400, height=900, start_timeout=60.0):
        path = chromium()
        self.profile = tempfile.mkdtemp(prefix="subcdm-chromium-")
        self.log = open(os.path.join(self.profile, "chromium.log"), "w+b")
        self.proc = subprocess.Popen(
            [path, *FLAGS, f"--user-data-dir={self.profile}", f"--window-size={width},{height}",
             "--remote-debugging-port=0", "about:blank"],
            stdin=subprocess.DEVNULL, stdout=self.log, stderr=self.log, start_new_session=True)
        self.ws = None
        self.next_id = 0
        try:
            port_file = os.path.join(self.profile, "DevToolsActivePort")
            deadline = time.monotonic() + start_timeout
            while not (os.path.exists(port_file) and open(port_file).read().count("\n") >= 1):
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"chromium did not start: {self.log_tail()}")
                time.sleep(0.1)
            port = int(open(port_file).read().split()[0])
            page = None
            while page is None:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
                    targets = json.load(r)
                page = next((t for t in targets if t.get("type") == "page"), None)
                if page is None:
                    if time.monotonic() > deadline:
                        raise RuntimeError("chromium has no page target")
                    time.sleep(0.1)
            self.ws = WebSocket(page["webSocketDebuggerUrl"])
            self.call("Page.enable")
        except BaseException:
            self.close()
            raise

    def log_tail(self, n=800) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read().decode(errors="replace")[-n:]

    def call(self, method: str, **params):
        """One DevTools command; events that arrive meanwhile are dropped."""
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def screenshot(self, timeout=30.0) -> bytes:
        """The page as PNG (retried while the page is still being attached)."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
            except RuntimeError as exc:
                if "Not attached" not in str(exc) or time.monotonic() > deadline:
                    raise
                time.sleep(0.2)

    def evaluate(self, expression: str):
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return r.get("result", {}).get("value")

    def _group(self) -> list:
        """Live (not zombie) processes of the browser's process group: its
        zygote, GPU and renderer processes outlive the main one briefly."""
        out = []
        for pid in os.listdir("/proc"):
            try:
                with open(f"/proc/{pid}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue
            if int(fields[3]) == self.proc.pid and fields[0] != "Z":
                out.append(int(pid))
        return out

    def close(self):
        if self.ws is not None:
            self.ws.close()
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            deadline = time.monotonic() + 10.0
            while (self.proc.poll() is None or self._group()) and time.monotonic() < deadline:
                time.sleep(0.1)
            if self.proc.poll() is not None and not self._group():
                break
        self.proc.wait()
        self.log.close()
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
