"""Where a Rerun recording goes: a file, the native viewer, a running viewer,
or a gRPC server with Rerun's web viewer page (``--serve-web``), bound to
loopback unless told otherwise; the viewer's process dies with ours.
What is drawn: rerun_draw.py."""
from __future__ import annotations

import os
import sys
import time

from subcdm.orchestrator.observing.rerun_draw import APP_ID, RerunLogger, blueprint, recording_id

WEB_BIND = "127.0.0.1"     # --serve-web listens here unless --web-bind says otherwise

# A recording that meets a full disk mid-write is cut without its footer
# ("Missing RRD footer": no viewer opens it). So the recorder stops sending
# while there is still room for the footer: a batch goes out only if the disk
# holds twice the largest batch yet (or BYTES_PER_ROBOT_TICK for the first;
# measured 14-18 bytes at 100 robots; links draw many more) and FOOTER_ROOM.
BYTES_PER_ROBOT_TICK = 24
FOOTER_ROOM = 512 * 1024


class SpaceGuard:
    """``before_send`` of the recorder: False once the .rrd's disk is nearly full."""

    def __init__(self, path: str, links: bool = False):
        self.path = path
        self.per_cell = BYTES_PER_ROBOT_TICK * (8 if links else 1)
        self.last_size = 0
        self.max_growth = 0
        self.free = None

    def free_bytes(self) -> int:
        st = os.statvfs(os.path.dirname(os.path.abspath(self.path)))
        return st.f_bavail * st.f_frsize

    def __call__(self, cells: int) -> bool:
        try:
            size = os.path.getsize(self.path)
        except OSError:
            size = self.last_size
        self.max_growth = max(self.max_growth, size - self.last_size)
        self.last_size = size
        need = max(cells * self.per_cell, 2 * self.max_growth) + FOOTER_ROOM + size // 100
        self.free = self.free_bytes()
        return self.free >= need


class RerunStream:
    """A RecordingStream with its sinks, plus the recorder observer."""

    def __init__(self, cfg, engine: str, *, rrd_path=None, spawn=False, connect_url=None,
                 serve_web=False, links=False, batch_ticks=500, live_flush_s=0.25,
                 web_port=None, grpc_port=None, web_bind=WEB_BIND):
        import rerun as rr
        self.cfg = cfg
        self.rrd_path = rrd_path
        self.serve_web = serve_web
        self.web_url = None
        self.web_proc = None
        if serve_web:      # before anything is written: a taken port is bad input
            for port in (grpc_port or 9876, web_port or 9090):
                _check_free(web_bind, port)
        # send_properties=False: the default properties carry the wall-clock
        # start time, which would make two identical runs' recordings differ
        # batcher NEVER: the few rows logged one by one (the static content)
        # go out at one explicit flush, so the chunks do not depend on timing
        self.rec = rr.RecordingStream(APP_ID, recording_id=recording_id(cfg, engine),
                                      send_properties=False,
                                      batcher_config=rr.ChunkBatcherConfig.NEVER())
        sinks = []
        self.guard = None
        self.error = None
        if rrd_path:
            os.makedirs(os.path.dirname(os.path.abspath(rrd_path)), exist_ok=True)
            self.guard = SpaceGuard(rrd_path, links)
            if self.guard.free_bytes() < 2 * FOOTER_ROOM:
                from subcdm.core.config import ConfigError
                raise ConfigError(f"--rrd {rrd_path}: {self.guard.free_bytes() // 1024} KB "
                                  f"free on its disk, too little for a recording")
            sinks.append(rr.FileSink(rrd_path))
        if spawn:
            port = grpc_port or 9876
            exe = os.path.join(os.path.dirname(sys.executable), "rerun")
            rr.spawn(port=port, connect=False, recording=self.rec,
                     executable_path=exe if os.path.exists(exe) else None)
            sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy"))
        if connect_url:
            sinks.append(rr.GrpcSink(connect_url))
        if serve_web:
            # the run's data and the viewer's page only on ``web_bind``
            # (loopback unless --web-bind says otherwise)
            host = _url_host(web_bind)
            grpc_port = grpc_port or 9876
            sinks.append(rr.GrpcServerSink(bind_ip=web_bind, port=grpc_port))
            self.grpc_uri = f"rerun+http://{host}:{grpc_port}/proxy"
        bp = blueprint(cfg)
        self.rec.set_sinks(*sinks, default_blueprint=bp)
        if serve_web:
            port = web_port or 9090
            self.web_proc = _serve_web_viewer(web_bind, port, self.grpc_uri)
            self.web_url = f"http://{host}:{port}/?url={self.grpc_uri}"
        self.rec.send_recording_name(f"{cfg.strategy} b{cfg.black:.2f} n{cfg.robots} s{cfg.seed}")
        live = spawn or bool(connect_url) or serve_web
        self.recorder = RerunLogger(cfg, self.rec, links=links, batch_ticks=batch_ticks,
                                 live_flush_s=live_flush_s if live else None)
        self.recorder.before_send = self.guard

    @property
    def observer(self):
        return self.recorder

    def close(self):
        """Send the rest and close the file; ``self.error`` (one line) if the
        recording is not whole: stopped for a full disk, or cut short."""
        self.recorder.close()
        try:
            self.rec.flush(timeout_sec=30.0)
        except RuntimeError as exc:   # a live viewer gone: the file is still complete
            print(f"rerun: {exc}", file=sys.stderr)
            if "File-writer" in str(exc):   # the file sink itself failed (a full disk)
                self.error = f"the recording {self.rrd_path} is cut short ({exc})"
        if not self.serve_web:
            self.rec.disconnect()
        stopped = self.recorder.stopped_at
        if stopped is not None and self.error is None:
            self.error = (f"disk full: the recording {self.rrd_path} stops before tick "
                          f"{stopped} ({(self.guard.free or 0) // 1024} KB were left free on "
                          f"its disk; the rest of the run is not recorded)")
        return self.error

    def stop_serving(self):
        """The end of --serve-web: the gRPC server and the viewer's page go."""
        self.rec.disconnect()
        proc, self.web_proc = self.web_proc, None
        if proc is not None:
            from subcdm.core.processes import stop_group
            stop_group(proc, 3.0)


def _url_host(bind: str) -> str:
    """Where a browser on this host finds a server bound to ``bind``."""
    if bind in ("0.0.0.0", "::", ""):
        import socket
        return socket.gethostname()
    return f"[{bind}]" if ":" in bind else bind


def _check_free(bind: str, port: int):
    import socket
    from subcdm.core.config import ConfigError
    with socket.socket(socket.AF_INET6 if ":" in bind else socket.AF_INET) as sock:
        try:
            sock.bind((bind, port))
        except OSError as exc:
            raise ConfigError(f"--serve-web: cannot listen on {bind}:{port} "
                              f"({exc.strerror}; another run or viewer?)") from None


def _rerun_binary() -> str:
    """The viewer binary itself (the ``rerun`` script only wraps it in a child
    that would outlive us): so that die-with-parent reaches the server."""
    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    import rerun_cli
    return os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")


def _serve_web_viewer(bind: str, port: int, grpc_uri: str):
    """Rerun's web viewer page, served by the ``rerun`` binary of rerun-sdk
    bound to ``bind`` (the SDK's own serve_web_viewer binds every interface).
    Given the gRPC URL it serves only the page; it dies with this process."""
    import socket
    import subprocess
    from subcdm.core.processes import die_with_parent
    proc = subprocess.Popen([_rerun_binary(), "--serve-web",
                             "--bind", bind, "--web-viewer-port", str(port), grpc_uri],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, env=dict(os.environ, RUST_LOG="warn"),
                            start_new_session=True, preexec_fn=die_with_parent)
    probe = "127.0.0.1" if bind in ("0.0.0.0", "") else ("::1" if bind == "::" else bind)
    deadline = time.monotonic() + 30.0
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"rerun --serve-web exited with code {proc.returncode}: "
                               f"{proc.stderr.read().decode(errors='replace')[-500:]}")
        with socket.socket(socket.AF_INET6 if ":" in probe else socket.AF_INET) as sock:
            if sock.connect_ex((probe, port)) == 0 and proc.poll() is None:
                return proc
        if time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(f"rerun --serve-web does not listen on {bind}:{port}")
        time.sleep(0.1)
