"""``subcdm view``: open a saved recording (.rrd) in Rerun's native viewer, or
serve it with Rerun's web viewer to a browser (``--web``: a headless lab
server, a cluster node behind an SSH tunnel).

Both run the viewer binary that ships with rerun-sdk (what the ``rerun``
script execs, so that the child we stop is the one that serves), in its own
process group and with die-with-parent: Ctrl-C, SIGTERM or our death leaves no
process behind. The web viewer's page and its wasm come from that binary, not
from the internet."""
from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import time

from subcdm.core.processes import set_on_signal

RRD_MAGIC = b"RRF2"        # the first bytes of every .rrd that rerun-sdk 0.41 writes
WEB_PORT = 9090            # the web viewer's page (HTTP)
GRPC_PORT = 9876           # the recording, to the page (gRPC over HTTP)
BIND = "127.0.0.1"
START_TIMEOUT_S = 30.0


class ViewError(Exception):
    """Bad input or a viewer that would not start: one line, exit 2."""


def check_recording(path: str) -> str:
    """``path`` as an absolute path if it is a readable .rrd recording."""
    if not path.endswith(".rrd"):
        raise ViewError(f"{path}: not a .rrd recording (the file name must end in .rrd)")
    if not os.path.isfile(path):
        raise ViewError(f"{path}: no such file")
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(RRD_MAGIC))
    except OSError as exc:
        raise ViewError(f"{path}: cannot read it ({exc.strerror})") from None
    if head != RRD_MAGIC:
        raise ViewError(f"{path}: not a Rerun recording (it does not start with {RRD_MAGIC.decode()})")
    return os.path.abspath(path)


def rerun_binary() -> str:
    from subcdm.orchestrator.observing.rerun_sinks import _rerun_binary
    return _rerun_binary()


def _family(host: str):
    return socket.AF_INET6 if ":" in host else socket.AF_INET


def _check_free(bind: str, port: int, flag: str) -> None:
    with socket.socket(_family(bind)) as sock:
        try:
            sock.bind((bind, port))
        except OSError as exc:
            raise ViewError(f"{flag} {port}: cannot listen on {bind}:{port} ({exc.strerror}; "
                            f"another viewer or run? pick another port with {flag})") from None


def _listening(host: str, port: int) -> bool:
    with socket.socket(_family(host)) as sock:
        sock.settimeout(1.0)
        return sock.connect_ex((host, port)) == 0


def _probe_host(bind: str) -> str:
    return {"0.0.0.0": "127.0.0.1", "": "127.0.0.1", "::": "::1"}.get(bind, bind)


def _url_host(bind: str) -> str:
    if bind in ("0.0.0.0", "::", ""):
        return socket.gethostname()
    return f"[{bind}]" if ":" in bind else bind


def web_urls(bind: str, web_port: int, grpc_port: int) -> tuple[str, str]:
    """(the page to open, the gRPC URL the page reads the recording from)."""
    host = _url_host(bind)
    grpc = f"rerun+http://{host}:{grpc_port}/proxy"
    return f"http://{host}:{web_port}/?url={grpc}", grpc


def _start(argv: list[str]) -> subprocess.Popen:
    from subcdm.core.processes import die_with_parent
    return subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, env=dict(os.environ, RUST_LOG="warn"),
                            start_new_session=True, preexec_fn=die_with_parent)


def _stop(proc: subprocess.Popen) -> None:
    """SIGTERM the viewer's process group, SIGKILL after 3 s; reap it."""
    from subcdm.core.processes import stop_group
    stop_group(proc, 3.0)


def _tail(proc: subprocess.Popen) -> str:
    err = proc.stderr.read().decode(errors="replace").strip() if proc.stderr else ""
    return err.splitlines()[-1] if err else "(no output)"


def serve_web(path: str, web_port: int, grpc_port: int, bind: str, stop_requested) -> int:
    """Serve ``path`` until ``stop_requested()`` or the server dies."""
    for port, flag in ((grpc_port, "--grpc-port"), (web_port, "--port")):
        _check_free(bind, port, flag)
    proc = _start([rerun_binary(), "--serve-web", "--bind", bind, "--port", str(grpc_port),
                   "--web-viewer-port", str(web_port), path])
    try:
        probe = _probe_host(bind)
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (_listening(probe, grpc_port) and _listening(probe, web_port)):
            if proc.poll() is not None:
                raise ViewError(f"rerun --serve-web exited with code {proc.returncode}: {_tail(proc)}")
            if stop_requested():
                return 0
            if time.monotonic() > deadline:
                raise ViewError(f"rerun --serve-web does not listen on {bind}:{web_port} "
                                f"after {START_TIMEOUT_S:.0f} s")
            time.sleep(0.05)
        url, _ = web_urls(bind, web_port, grpc_port)
        print(f"serving {path} with Rerun's web viewer: open {url}", flush=True)
        if bind not in ("0.0.0.0", "::", ""):
            print(f"from another machine: ssh -L {web_port}:{bind}:{web_port} "
                  f"-L {grpc_port}:{bind}:{grpc_port} {os.environ.get('USER') or 'you'}@"
                  f"{socket.gethostname()}, then open that URL there (Ctrl-C to stop)",
                  file=sys.stderr, flush=True)
        else:
            print("listening on every interface: anyone who can reach this host sees the "
                  "recording (Ctrl-C to stop)", file=sys.stderr, flush=True)
        while proc.poll() is None and not stop_requested():
            time.sleep(0.2)
        if proc.poll() is not None and not stop_requested():
            print(f"subcdm view: rerun --serve-web exited with code {proc.returncode}: "
                  f"{_tail(proc)}", file=sys.stderr)
            return 1
        return 0
    finally:
        if proc.poll() is None:
            _stop(proc)


def view_native(path: str, stop_requested) -> int:
    """The native viewer on ``path`` until it is closed or we are told to stop."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        raise ViewError("no display to open the native viewer on (DISPLAY and WAYLAND_DISPLAY "
                        "are unset): serve it to a browser with --web")
    proc = _start([rerun_binary(), path])
    try:
        while proc.poll() is None and not stop_requested():
            time.sleep(0.2)
        if proc.returncode not in (None, 0):
            print(f"subcdm view: rerun exited with code {proc.returncode}: {_tail(proc)}",
                  file=sys.stderr)
            return 1
        return 0
    finally:
        if proc.poll() is None:
            _stop(proc)


def cmd_view(args) -> int:
    import threading
    stop = threading.Event()
    old = {sig: signal.signal(sig, set_on_signal(stop)) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        path = check_recording(args.recording)
        if args.web:
            return serve_web(path, args.port, args.grpc_port, args.web_bind, stop.is_set)
        return view_native(path, stop.is_set)
    except ViewError as exc:
        print(f"subcdm view: {exc}", file=sys.stderr)
        return 2
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"not a port number (1-65535): {text!r}")
    return port


def register(sub):
    p = sub.add_parser(
        "view", help="open a recording (.rrd) in Rerun's viewer, native or in a browser (--web)",
        description="Open a saved recording in Rerun's native viewer, or with --web serve it "
                    "with Rerun's web viewer on a local port for a browser (a headless server, "
                    "or a cluster node behind an SSH tunnel). Serves until Ctrl-C.",
        epilog="examples:\n  subcdm view results/leader-b0.44-n100-s7-emulator.rrd\n"
               "  subcdm view results/leader-b0.44-n100-s7-emulator.rrd --web --port 9090\n"
               "  # from a laptop: ssh -L 9090:127.0.0.1:9090 -L 9876:127.0.0.1:9876 server,\n"
               "  # then open the URL it prints",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", metavar="PATH.rrd", help="a recording written by run or simulate")
    p.add_argument("--web", action="store_true",
                   help="serve it with Rerun's web viewer instead of opening the native one")
    p.add_argument("--port", type=_port, default=WEB_PORT,
                   help=f"--web: the web viewer's HTTP port (default {WEB_PORT})")
    p.add_argument("--grpc-port", type=_port, default=GRPC_PORT,
                   help=f"--web: the port the page reads the recording from (default {GRPC_PORT})")
    p.add_argument("--web-bind", metavar="ADDR", default=BIND,
                   help=f"--web: the address to listen on (default {BIND}; 0.0.0.0 = every "
                        "interface: anyone who can reach this host sees the recording)")
    p.set_defaults(func=cmd_view)
