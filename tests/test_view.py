"""``subcdm view`` (issue 28, "Watch from anywhere"): a saved recording in
Rerun's web viewer, checked in a real headless Chromium (tests/browser.py):
the page loads the recording and a screenshot shows the arena (its floor
tiles in the recorder's own greys, in the run's black fraction, with robots
on it), not a blank canvas; bad input is one line and exit 2; Ctrl-C and
SIGTERM leave no process behind."""
from __future__ import annotations

import io
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest

from subcdm.orchestrator.observing.rerun_draw import FLOOR_GREY, OPINION_COLOURS
from subcdm.orchestrator.observing.rerun_sinks import RerunStream
from subcdm.orchestrator.running.inprocess import InProcessEngine

import browser
from conftest import cfg_for, measured
from proctable import descendants_of

SUBCDM = os.path.join(os.path.dirname(sys.executable), "subcdm")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A real recording: 20 robots, leader-based, 60 simulated s (in-process)."""
    cfg = cfg_for("leader", seed=7, robots=20, max_time=60.0)
    path = tmp_path_factory.mktemp("view") / "leader-b0.44-n20-s7.rrd"
    rec = RerunStream(cfg, "in-process", rrd_path=str(path))
    InProcessEngine(cfg, observers=[rec.observer]).run()
    rec.close()
    return cfg, path


def view(*args, timeout=30):
    return subprocess.run([SUBCDM, "view", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=dict(os.environ, DISPLAY="", WAYLAND_DISPLAY=""))


class Server:
    """``subcdm view PATH --web`` as a real process on free ports."""

    def __init__(self, path, *extra):
        self.web, self.grpc = free_port(), free_port()
        self.t0 = time.monotonic()
        self.proc = subprocess.Popen([SUBCDM, "view", str(path), "--web", "--port", str(self.web),
                                      "--grpc-port", str(self.grpc), *extra],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        # the URL, once both ports listen (subcdm view's own deadline is 30 s)
        ready, _, _ = select.select([self.proc.stdout], [], [], 60.0)
        if not ready:
            self.proc.kill()
            raise AssertionError("subcdm view --web printed no URL in 60 s")
        line = self.proc.stdout.readline()
        self.t_url = time.monotonic() - self.t0
        assert "open http://" in line, (line, self.proc.stderr.read() if self.proc.poll() else "")
        self.url = line.rsplit("open ", 1)[1].strip()
        self.children = descendants_of(self.proc.pid)

    def stop(self, sig=signal.SIGINT, timeout=10.0):
        self.proc.send_signal(sig)
        rc = self.proc.wait(timeout)
        return rc, self.proc.stderr.read()


def left_behind(pids) -> list:
    return [p for p in pids if os.path.exists(f"/proc/{p}")
            and open(f"/proc/{p}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"]


# -- bad input --------------------------------------------------------------------

def test_bad_recordings_are_one_line_exit_2(tmp_path):
    fake = tmp_path / "fake.rrd"
    fake.write_text("not a recording\n")
    text = tmp_path / "run.json"
    text.write_text("{}")
    for args, says in (([tmp_path / "missing.rrd"], "no such file"),
                       ([tmp_path / "missing.rrd", "--web"], "no such file"),
                       ([text, "--web"], "not a .rrd recording"),
                       ([fake, "--web"], "not a Rerun recording")):
        r = view(*args)
        assert r.returncode == 2, (args, r)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("subcdm view: ") and says in lines[0], r.stderr
        assert r.stdout == ""


def test_no_display_points_to_web(recording):
    r = view(recording[1])
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "--web" in r.stderr


def test_a_taken_port_is_one_line_exit_2(recording):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        for flag in ("--port", "--grpc-port"):
            r = view(recording[1], "--web", flag, port)
            assert r.returncode == 2, r
            lines = r.stderr.strip().splitlines()
            assert len(lines) == 1 and f"{flag} {port}" in lines[0], r.stderr


# -- serving, stopping --------------------------------------------------------------

@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_serves_locally_and_a_signal_leaves_no_process(recording, sig):
    s = Server(recording[1])
    try:
        assert s.url == (f"http://127.0.0.1:{s.web}/?url=rerun+http://127.0.0.1:{s.grpc}/proxy")
        assert s.children, "the server is a child of subcdm view"
        # the viewer's page and its wasm are served here, not fetched from the internet
        with urllib.request.urlopen(f"http://127.0.0.1:{s.web}/", timeout=10) as r:
            page = r.read().decode()
        assert "Rerun" in page
        with urllib.request.urlopen(f"http://127.0.0.1:{s.web}/re_viewer_bg.wasm", timeout=30) as r:
            assert r.read(4) == b"\0asm"
        with socket.create_connection(("127.0.0.1", s.grpc), timeout=5):
            pass
    finally:
        rc, err = s.stop(sig)
    assert rc == 0, err
    assert "ssh -L" in err
    assert left_behind(s.children) == []
    for port in (s.web, s.grpc):      # both ports free again
        with socket.socket() as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind(("127.0.0.1", port))


def test_a_killed_view_takes_its_server_along(recording):
    s = Server(recording[1])
    s.proc.kill()                     # SIGKILL: no handler runs; die-with-parent does it
    s.proc.wait(10)
    deadline = time.monotonic() + 10
    while left_behind(s.children) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert left_behind(s.children) == []


# -- the page in a real browser ---------------------------------------------------------

def arena_shown(png: bytes, black: float):
    """(True, facts) if the screenshot shows the arena: at least 10 % of it the
    recorder's two floor greys exactly, their ratio the run's black fraction
    (+-0.05), robots in the opinion colours on the floor, and many colours;
    else (False, facts)."""
    from PIL import Image
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    dark_v, light_v = FLOOR_GREY
    dark = (rgb == dark_v).all(axis=2)
    light = (rgb == light_v).all(axis=2)
    floor = dark | light
    facts = {"size": rgb.shape[:2], "colours": len(np.unique(rgb.reshape(-1, 3), axis=0)),
             "floor_share": round(float(floor.mean()), 3)}
    if floor.sum() == 0:
        return False, facts
    facts["black_share"] = round(float(dark.sum() / floor.sum()), 3)
    rows, cols = np.nonzero(floor)
    inside = rgb[rows.min():rows.max() + 1, cols.min():cols.max() + 1]
    robot_px = 0
    for packed in OPINION_COLOURS:
        want = np.array([(int(packed) >> s) & 0xFF for s in (24, 16, 8)])
        robot_px += int((np.abs(inside - want).sum(axis=2) < 60).sum())
    facts["robot_pixels"] = robot_px
    ok = (facts["floor_share"] >= 0.10 and abs(facts["black_share"] - black) <= 0.05
          and robot_px >= 100 and facts["colours"] >= 200)
    return ok, facts


@pytest.mark.slow
@pytest.mark.skipif(browser.unavailable() is not None, reason=f"chromium: {browser.unavailable()}")
def test_web_viewer_in_headless_chromium_shows_the_arena(recording, tmp_path):
    from browser import Chromium
    cfg, path = recording
    s = Server(path)
    try:
        chrome = Chromium(width=1400, height=900)
        try:
            t_browser = time.monotonic() - s.t0
            blank = chrome.screenshot()
            chrome.call("Page.navigate", url=s.url)
            last, ok = None, False
            deadline = time.monotonic() + 240      # SwiftShader on a loaded 2-core machine
            while time.monotonic() < deadline:
                png = chrome.screenshot()
                ok, facts = arena_shown(png, cfg.black)
                if ok:
                    t_arena = time.monotonic() - s.t0
                    break
                last = facts
                time.sleep(0.5)
            assert ok, f"no arena after 240 s: {last}; chromium: {chrome.log_tail()}"
            title = chrome.evaluate("document.title")
            time.sleep(2.0)       # the first frame that passed may still be filling in
            png = chrome.screenshot()
            assert arena_shown(png, cfg.black)[0]
            # the same check fails on what is not this arena (a check that cannot fail is
            # a defect): an empty page, the wrong floor, and the viewer with no recording
            assert not arena_shown(blank, cfg.black)[0]
            assert not arena_shown(png, 0.80)[0]
            chrome.call("Page.navigate", url="about:blank")     # so no frame of the arena is left
            for _ in range(150):
                if arena_shown(chrome.screenshot(), cfg.black)[1]["colours"] < 50:
                    break
                time.sleep(0.2)
            chrome.call("Page.navigate", url=s.url.split("?")[0])
            deadline = time.monotonic() + 120
            while True:
                empty = chrome.screenshot()
                shown, empty_facts = arena_shown(empty, cfg.black)
                if empty_facts["colours"] >= 50 or time.monotonic() > deadline:
                    break
                time.sleep(0.5)
            assert empty_facts["colours"] >= 50, f"the viewer did not draw itself: {empty_facts}"
            assert not shown, empty_facts
        finally:
            chrome.close()
        assert chrome._group() == [] and chrome.proc.poll() is not None
    finally:
        rc, err = s.stop(signal.SIGTERM)
    assert rc == 0, err
    assert left_behind(s.children) == []
    assert "Rerun" in title
    (tmp_path / "recording-web.png").write_bytes(png)
    (tmp_path / "no-recording.png").write_bytes(empty)
    if os.environ.get("SUBCDM_SAVE_WEB_SCREENSHOT"):
        shutil.copy(tmp_path / "recording-web.png", os.environ["SUBCDM_SAVE_WEB_SCREENSHOT"])
    measured("subcdm view --web: URL printed", f"{s.t_url:.2f} s after start")
    measured("subcdm view --web: headless Chromium up", f"{t_browser:.2f} s after start")
    measured("subcdm view --web: the arena on the page", f"{t_arena:.2f} s after start; {facts}")
