"""Screenshot of the native Rerun viewer on a recording, under Xvfb.

    apt-get install -y xvfb xdotool mesa-vulkan-drivers      # Debian's packages
    subcdm simulate --strategy leader --robots 100 --seed 7 --max-time 300 --rerun-links --out results/
    python docs/take_screenshot.py results/leader-b0.44-n100-s7.rrd docs/rerun-screenshot.png --at 240

It starts Xvfb on a free display, the viewer that ships with rerun-sdk (the
``rerun`` next to this Python) in a window of ``--size``, parks the pointer in
a corner (xdotool, so no hover tooltip covers the arena), opens the recording
through the viewer's control API (``rerun.experimental.ViewerClient``),
waits until it is loaded, puts the time cursor at ``--at`` simulated seconds
and saves the viewer's own screenshot. Every process it starts is stopped.
"""
from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import time


def free_display() -> int:
    for n in range(90, 200):
        if not os.path.exists(f"/tmp/.X11-unix/X{n}") and not os.path.exists(f"/tmp/.X{n}-lock"):
            return n
    raise SystemExit("no free X display")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("rrd")
    p.add_argument("png")
    p.add_argument("--at", type=float, help="simulated seconds for the time cursor "
                                            "(default: the end of the run)")
    p.add_argument("--size", default="1600x900")
    p.add_argument("--timeout", type=float, default=180.0)
    args = p.parse_args()
    from rerun.experimental import ViewerClient

    rerun = os.path.join(os.path.dirname(sys.executable), "rerun")
    width, height = args.size.split("x")
    display = free_display()
    env = dict(os.environ, DISPLAY=f":{display}", RUST_LOG="warn")
    env.pop("WAYLAND_DISPLAY", None)
    xvfb = subprocess.Popen(["Xvfb", f":{display}", "-screen", "0", f"{width}x{height}x24",
                             "-nolisten", "tcp"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    viewer = None
    try:
        deadline = time.monotonic() + 10
        while not os.path.exists(f"/tmp/.X11-unix/X{display}"):
            if time.monotonic() > deadline or xvfb.poll() is not None:
                raise SystemExit("Xvfb did not start")
            time.sleep(0.1)
        if shutil.which("xdotool"):
            subprocess.run(["xdotool", "mousemove", str(int(width) - 1), str(int(height) - 1)],
                           env=env, check=False)
        port = free_port()
        viewer = subprocess.Popen([rerun, "--window-size", args.size, "--port", str(port),
                                   "--hide-welcome-screen"], env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        deadline = time.monotonic() + args.timeout
        client = None
        while client is None:
            try:
                client = ViewerClient.connect(url)
                client.get_state()
            except Exception:
                client = None
                if time.monotonic() > deadline or viewer.poll() is not None:
                    raise SystemExit("the viewer did not answer")
                time.sleep(0.5)
        client.open(os.path.abspath(args.rrd))
        while True:
            state = client.get_state()
            rec = [r for r in state.recordings if r.store_id.startswith("Recording")]
            if not state.loading and rec and rec[0].timelines:
                break
            if time.monotonic() > deadline:
                raise SystemExit("the recording did not load in time")
            time.sleep(0.5)
        if args.at is not None:
            client.set_time("sim_time", duration=args.at, play_state="paused")
        else:
            client.set_time("sim_time", play_state="following")
        time.sleep(3.0)          # a few frames of the software rasterizer
        client.save_screenshot(os.path.abspath(args.png))
        print(args.png)
        try:
            client.quit(wait=True, timeout=5.0)
        except Exception:
            pass
    finally:
        for proc in (viewer, xvfb):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
