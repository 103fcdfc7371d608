"""Throw-away "machines" for multi-host tests: Linux network namespaces joined
by veth pairs to a bridge that lives in its own namespace (nothing is added to
the caller's namespace). Addresses come from 198.18.0.0/15 (RFC 2544,
benchmarking) only. Everything created is removed on exit, even on failure.

    with Network(["core", "hosta", "hostb"]) as net:
        net.popen("core", [...])              # a process inside "core"
        net.addr("core")                      # "198.18.0.1"
        net.cut("hostb"); net.restore("hostb")  # take its link down / up
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
import uuid

SUBNET = "198.18.0"        # /24 inside 198.18.0.0/15


def available() -> str | None:
    """None if namespaces can be made here, else the reason: only what a
    developer's machine may lack by design (root, iproute2). A root that then
    fails to make a namespace is a failing test, not a skipped one."""
    if os.geteuid() != 0:
        return "needs root (ip netns)"
    if not shutil.which("ip"):
        return "needs iproute2 (ip)"
    return None


def _ip(*args, check=True):
    r = subprocess.run(["ip", *args], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip()}")
    return r


class Network:
    def __init__(self, hosts):
        self.tag = uuid.uuid4().hex[:6]
        self.hosts = list(hosts)
        self.switch = f"scdm-{self.tag}-sw"
        self.ns = {h: f"scdm-{self.tag}-{h}" for h in self.hosts}
        self._addr = {h: f"{SUBNET}.{i + 1}" for i, h in enumerate(self.hosts)}
        # interface names <= 15 characters
        self._sw_if = {h: f"s{self.tag}{i}" for i, h in enumerate(self.hosts)}
        self.procs = []
        self.created = []

    # -- set-up / tear-down ------------------------------------------------
    def __enter__(self):
        try:
            self._create()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc):
        self.close()

    def _create(self):
        _ip("netns", "add", self.switch)
        self.created.append(self.switch)
        _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.switch, "link", "set", "br0", "up")
        _ip("-n", self.switch, "link", "set", "lo", "up")
        for h in self.hosts:
            ns, sw_if = self.ns[h], self._sw_if[h]
            _ip("netns", "add", ns)
            self.created.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
            # the pair is born in the host namespace; one end moves to the switch
            _ip("-n", ns, "link", "add", "eth0", "type", "veth", "peer", "name", sw_if)
            _ip("-n", ns, "link", "set", sw_if, "netns", self.switch)
            _ip("-n", self.switch, "link", "set", sw_if, "master", "br0")
            _ip("-n", self.switch, "link", "set", sw_if, "up")
            _ip("-n", ns, "addr", "add", f"{self._addr[h]}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")

    def close(self):
        self.stop_all()
        for ns in reversed(self.created):
            _ip("netns", "del", ns, check=False)
        self.created = []

    # -- use ----------------------------------------------------------------
    def addr(self, host) -> str:
        return self._addr[host]

    def exec_argv(self, host, argv):
        return ["ip", "netns", "exec", self.ns[host], *argv]

    def popen(self, host, argv, **kw):
        """A process inside ``host`` (``ip netns exec`` execs it: the pid is the program's)."""
        kw.setdefault("stdin", subprocess.DEVNULL)
        kw.setdefault("start_new_session", True)
        p = subprocess.Popen(self.exec_argv(host, argv), **kw)
        self.procs.append(p)
        return p

    def run(self, host, argv, **kw):
        return subprocess.run(self.exec_argv(host, argv), capture_output=True, text=True, **kw)

    def cut(self, host):
        """Unplug ``host``: its switch port goes down (packets are lost, no reset)."""
        _ip("-n", self.switch, "link", "set", self._sw_if[host], "down")

    def restore(self, host):
        _ip("-n", self.switch, "link", "set", self._sw_if[host], "up")

    def tcp_established(self, host, peer_port) -> int:
        """Established TCP connections from ``host`` to port ``peer_port``."""
        r = self.run(host, ["ss", "-Htn", "state", "established", f"( dport = :{peer_port} )"])
        return len([line for line in r.stdout.splitlines() if line.strip()])

    def stop_all(self, grace_s=3.0):
        """SIGTERM every process started here (its whole session), then SIGKILL."""
        live = [p for p in self.procs if p.poll() is None]
        for p in live:
            for sig in (signal.SIGCONT, signal.SIGTERM):
                try:
                    os.killpg(p.pid, sig)
                except (ProcessLookupError, PermissionError):
                    pass
        end = time.monotonic() + grace_s
        for p in live:
            try:
                p.wait(max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
                try:
                    p.wait(3.0)
                except subprocess.TimeoutExpired:
                    pass
        self.procs = []


def leftover_namespaces() -> list:
    r = _ip("netns", "list", check=False)
    return [line.split()[0] for line in r.stdout.splitlines() if line.startswith("scdm-")]
