"""Shared pieces of the deploy tests: the zenohd binary (built once by the
project's own script), routers running the deploy/ config, credentials."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from conftest import measured

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEPLOY = os.path.join(ROOT, "deploy")
ROUTER_CONFIG = os.path.join(DEPLOY, "zenoh", "router.json5")
BUILD_SCRIPT = os.path.join(DEPLOY, "build-zenohd.sh")




def zenohd_path() -> str:
    """The cached zenohd, built by deploy/build-zenohd.sh if missing (~8 min
    once). A machine without cargo fails the test with the fix: zenohd is a
    real part of these tests, not one to skip."""
    env = dict(os.environ, PYTHON=sys.executable)
    quick = subprocess.run([BUILD_SCRIPT, "--check"], env=env, capture_output=True, text=True)
    if quick.returncode == 0 and quick.stdout.strip():
        return quick.stdout.strip().splitlines()[-1]
    t0 = time.monotonic()
    r = subprocess.run([BUILD_SCRIPT], env=env, capture_output=True, text=True, timeout=3600)
    if r.returncode != 0:
        if "cargo not found" in r.stderr:
            pytest.fail("zenohd needs cargo to build (deploy/build-zenohd.sh): install Rust "
                        "(rustup, or Debian's cargo) and rerun")
        raise RuntimeError(f"deploy/build-zenohd.sh failed:\n{r.stderr[-3000:]}")
    measured("zenohd build (deploy/build-zenohd.sh)", f"{time.monotonic() - t0:.0f} s")
    return r.stdout.strip().splitlines()[-1]


@pytest.fixture(scope="session")
def zenohd():
    return zenohd_path()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_listening(host: str, port: int, proc, timeout_s=20.0, netns_run=None):
    """Until something accepts TCP on host:port (or the router process died)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise RuntimeError(f"the router exited with code {proc.returncode}")
        if netns_run is not None:
            r = netns_run(["ss", "-Hltn", f"( sport = :{port} )"])
            if r.stdout.strip():
                return
        else:
            with socket.socket() as s:
                s.settimeout(0.2)
                if s.connect_ex((host, port)) == 0:
                    return
        time.sleep(0.1)
    raise TimeoutError(f"nothing listens on {host}:{port} after {timeout_s} s")


def router_argv(kind: str, endpoint: str, dictionary: str, zenohd_bin=None) -> list:
    """A router running the deploy/ config (deploy/zenoh/router.json5), with
    only its listen endpoint and its dictionary file's path replaced."""
    if kind == "zenohd":
        return [zenohd_bin, "-c", ROUTER_CONFIG, "-l", endpoint,
                "--cfg", f'transport/auth/usrpwd/dictionary_file:"{dictionary}"']
    return [sys.executable, "-m", "subcdm.orchestrator.deployment.router", "-c", ROUTER_CONFIG, "-l", endpoint,
            "--dictionary", dictionary]


def exit_codes(procs: dict, timeout_s: float) -> dict:
    """name -> exit code of each process (None if it still runs), waiting up
    to ``timeout_s`` for each in turn."""
    codes = {}
    for name, p in procs.items():
        try:
            p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            pass
        codes[name] = p.poll()
    return codes


def stop(proc, grace_s=3.0):
    if proc is None or proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except (ProcessLookupError, PermissionError):
        proc.terminate()
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            proc.kill()
        proc.wait(3.0)


def credentials(tmp_path, robots=100) -> dict:
    """Fresh credentials for the deploy config's users; name -> file path."""
    from subcdm.orchestrator.deployment.acl import write_secrets
    d = tmp_path / "secrets"
    write_secrets(str(d), robots)
    return {p.stem: str(p) for p in d.iterdir()}


def subset(src: str, dst, users) -> str:
    lines = [l for l in open(src) if l.split(":", 1)[0] in set(users)]
    with open(dst, "w") as fh:
        fh.writelines(lines)
    os.chmod(dst, 0o600)
    return str(dst)


def run_flags() -> list:
    """``subcdm run`` flags that keep a test run lean (no Rerun recording)."""
    from subcdm.orchestrator.cli import build_parser
    p = build_parser()
    run = p._subparsers._group_actions[0].choices["run"]
    return ["--no-rrd"] if "--no-rrd" in run._option_string_actions else []


def refused(endpoint, user=None, password=None) -> bool:
    """Whether a Zenoh client with these credentials (none: anonymous) is
    refused at connect by the router at ``endpoint``."""
    import zenoh
    from subcdm.core.zenoh_session import make_config
    conf = make_config(mode="client", connect=[endpoint], user=user, password=password)
    conf.insert_json5("connect/timeout_ms", "1500")
    try:
        s = zenoh.open(conf)
    except Exception:
        return True
    s.close()
    return False
