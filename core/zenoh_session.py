"""Opening a Zenoh session the same way in every process of the emulator.

Flags follow the zenoh-python examples: ``--mode``, ``--connect``/``-e``,
``--listen``/``-l`` and ``--config`` (a Zenoh JSON5 config file).

Environment (for containers and remote hosts; flags win):
  SUBCDM_CONNECT        router endpoint(s), comma-separated, e.g. tcp/10.0.0.5:7447
  SUBCDM_ZENOH_CONFIG   a Zenoh JSON5 config file (e.g. TLS settings)
  SUBCDM_CREDENTIALS    a ``user:password`` file (Zenoh's dictionary format); the
                        process uses the line of its own user name
  SUBCDM_PASSWORD       the password of this process's user (if no file line)
  SUBCDM_USER           the user of a process that has no fixed role (orchestrator)
  SUBCDM_CONFIG_TIMEOUT_S  how long a process waits for the run's config (30 s)
  SUBCDM_CONNECT_TIMEOUT_S how long a client keeps trying to reach its router
                        (default: SUBCDM_CONFIG_TIMEOUT_S, else 30 s)
  SUBCDM_ROUTER_MAX_SESSIONS  how many sessions a router built here admits (4096;
                        Zenoh's own default, 1000, is below a 1000-robot run)
User names are fixed by role: ``orchestrator``, ``world``, ``gate``,
``robot-<id>`` and ``claim`` (see deploy/README.md and orchestrator/deployment/acl.py).
Give credentials only for a router that asks for them: a Zenoh 1.10 client
that presents a user/password to a router without authentication is refused.
"""
from __future__ import annotations

import json
import os

import zenoh

DEFAULT_LEASE_MS = 1000

# A robot process needs one Zenoh runtime thread, not Zenoh's default pools:
# with 100 processes on 2 cores the idle threads' wake-ups dominated (measured).
AGENT_ZENOH_RUNTIME = ("(app: (worker_threads: 1), rx: (handover: app), tx: (handover: app), "
                       "acc: (handover: app), net: (handover: app))")


# A router admits at most this many client sessions ($SUBCDM_ROUTER_MAX_SESSIONS):
# Zenoh's default (transport/unicast/max_sessions 1000) refuses the 1001st
# client at the handshake, and a client that retries forever (connect timeout
# -1) then waits in silence.
DEFAULT_ROUTER_MAX_SESSIONS = 4096
# What a client that never authenticates can hold (issue 26): a TCP link is
# "pending" from accept to the end of its handshake, and once accept_pending
# links are pending Zenoh closes every new link at once, a robot's included
# (zenoh-transport 1.10 unicast/manager.rs handle_new_link_unicast); a pending
# link is dropped after accept_timeout. Measured (tests/test_faults.py
# test_idle_connections_*): with Zenoh's 10 s and our former 1024, 1,100 idle
# sockets held from the run's start kept the crash scenario's 5 respawned
# robots out for 12 s, past their return deadline. 8192 pending links cost the
# router ~8192 descriptors (it raises its limit to the hard one, below) and a
# few KB each; 5 s is 100x a handshake on loopback, and a client whose
# handshake is cut off retries. Zenoh 1.10 has no per-source limit.
ROUTER_ACCEPT_PENDING = 8192
ROUTER_ACCEPT_TIMEOUT_MS = 5000


def router_max_sessions() -> int:
    raw = os.environ.get("SUBCDM_ROUTER_MAX_SESSIONS")
    if not raw:
        return DEFAULT_ROUTER_MAX_SESSIONS
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"SUBCDM_ROUTER_MAX_SESSIONS must be a positive number, got {raw!r}")
    return n


def router_limits() -> dict:
    """The unicast limits every router built here gets (zenoh transport/unicast)."""
    return {"max_sessions": router_max_sessions(), "accept_pending": ROUTER_ACCEPT_PENDING,
            "accept_timeout": ROUTER_ACCEPT_TIMEOUT_MS}


def raise_open_files(need=None) -> tuple:
    """Raise this process's soft RLIMIT_NOFILE to ``need`` (None: to the hard
    limit): a router holds one socket per client. Returns (soft, hard) after;
    never lowers it. A ValueError naming the limit if ``need`` is above the
    hard limit."""
    import resource
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    inf = resource.RLIM_INFINITY
    if need is not None and hard != inf and need > hard:
        raise ValueError(f"needs ~{need} open files, more than this process may have "
                         f"(RLIMIT_NOFILE: soft {soft}, hard {hard}; raise the hard limit, "
                         f"e.g. `ulimit -Hn`, podman --ulimit nofile=N:N, or systemd "
                         f"LimitNOFILE)")
    want = hard if need is None else need
    if soft != inf and (want == inf or want > soft):
        resource.setrlimit(resource.RLIMIT_NOFILE, (want, hard))
        soft = want
    return soft, hard


# Robot processes run without Zenoh's shared-memory extension. With it (on by
# default in zenoh 1.10), every transport a process accepts leases one SHM
# counter per priority (8) from that process's single auth segment of 2810
# counters (zenoh-transport 1.10.2, unicast/establishment/ext/shm/segment.rs):
# a router admits at most 351 SHM-capable clients and refuses the rest at the
# handshake ("No available SHM counters", a DEBUG line), which retry forever.
# That was the ~350-robot ceiling of issue 21. Robot messages are small and
# never SHM buffers; world, gate and orchestrator keep it (large frames).
ROBOT_SHM = False


def robot_user(robot_id: int) -> str:
    """Robot k's Zenoh user: every process's user is fixed by its role
    (orchestrator, world, gate, recorder, claim, robot-<k>)."""
    return f"robot-{robot_id}"


class RouterUnreachable(RuntimeError):
    """A client that did not get a session with its router by its deadline."""


def connect_timeout_s() -> float:
    """How long a client keeps trying to reach its router: $SUBCDM_CONNECT_TIMEOUT_S,
    else $SUBCDM_CONFIG_TIMEOUT_S (the emulator sets it to the run's start
    timeout for its children), else 30 s. Never forever: a client retrying
    without end (Zenoh's timeout -1) hung a run whose router was down or
    refused its credentials."""
    for var in ("SUBCDM_CONNECT_TIMEOUT_S", "SUBCDM_CONFIG_TIMEOUT_S"):
        raw = os.environ.get(var)
        if raw:
            try:
                value = float(raw)
            except ValueError:
                value = -1.0
            if not value > 0:
                raise ValueError(f"{var} must be a positive number of seconds, got {raw!r}")
            return value
    return 30.0


def _reachable(endpoint: str) -> bool | None:
    """Whether a TCP connection to a ``tcp/HOST:PORT`` endpoint opens within
    a second (None: not a tcp endpoint): tells an absent router from one that
    refused the session (credentials, access control, its session limit)."""
    import socket
    proto, _, addr = str(endpoint).partition("/")
    if proto != "tcp" or ":" not in addr:
        return None
    host, _, port = addr.split("#")[0].rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=1.0):
            return True
    except (OSError, ValueError):
        return False


def unreachable_message(endpoints, user, timeout_s: float) -> str:
    """One line: which router, for how long, and the likely cause."""
    eps = ", ".join(map(str, endpoints)) or "(no endpoint)"
    probes = [_reachable(e) for e in endpoints]
    who = f"user {user!r}" if user else "no credentials"
    if any(probes):
        why = (f"it accepts TCP connections but refused this process's session ({who}): "
               f"wrong or missing credentials (SUBCDM_CREDENTIALS, SUBCDM_PASSWORD, "
               f"SUBCDM_USER), or the router is full")
    elif probes and all(p is False for p in probes):
        why = "nothing accepts connections there (router down, wrong address or port)"
    else:
        why = f"unreachable, or it refused this process's session ({who})"
    return f"no Zenoh session with the router at {eps} within {timeout_s:g} s: {why}"


def add_zenoh_flags(parser, config_flag: str = "--config"):
    parser.add_argument("--mode", choices=("client", "peer", "router"), default="client")
    parser.add_argument("-e", "--connect", action="append", default=[],
                        help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 "
                             "(default: $SUBCDM_CONNECT)")
    parser.add_argument("-l", "--listen", action="append", default=[])
    parser.add_argument(config_flag, dest="zenoh_config", help="Zenoh JSON5 config file")


def password_for(user: str):
    """The password of ``user`` from $SUBCDM_CREDENTIALS, else $SUBCDM_PASSWORD, else None."""
    path = os.environ.get("SUBCDM_CREDENTIALS")
    if path:
        with open(path, encoding="utf-8") as fh:
            for line in fh:
                name, sep, password = line.rstrip("\r\n").partition(":")
                if sep and name == user:
                    return password
        if not os.environ.get("SUBCDM_PASSWORD"):
            import sys
            print(f"subcdm: no password for user {user!r} in {path}", file=sys.stderr)
    return os.environ.get("SUBCDM_PASSWORD") or None


def add_auth(conf: zenoh.Config, user=None, password=None) -> None:
    """User/password authentication (Zenoh usrpwd) if a password is given or
    known for ``user`` (default $SUBCDM_USER)."""
    user = user or os.environ.get("SUBCDM_USER")
    if password is None and user:
        password = password_for(user)
    if user and password is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))


def make_config(mode="client", connect=(), listen=(), config_file=None,
                lease_ms=DEFAULT_LEASE_MS, user=None, password=None,
                shm=True, connect_timeout=None) -> zenoh.Config:
    """The one way every process builds its Zenoh config: the file's (if any),
    then mode, endpoints, no scouting, the lease (None: the file's), for a
    router the session limits of ``router_limits()`` (without a file; a file
    has its own) and, for a client, its credentials. ``shm=False`` turns off
    Zenoh's shared-memory extension (robots: see ``ROBOT_SHM``). A router
    ignores $SUBCDM_CONNECT and $SUBCDM_ZENOH_CONFIG (the clients' variables).
    ``connect_timeout``: seconds a client keeps trying to reach its router
    (default ``connect_timeout_s()``); then open() fails."""
    router = mode == "router"
    if not router:
        config_file = config_file or os.environ.get("SUBCDM_ZENOH_CONFIG") or None
    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    connect = list(connect) or ([] if router else
                                [e for e in os.environ.get("SUBCDM_CONNECT", "").split(",") if e])
    conf.insert_json5("mode", json.dumps(mode))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        # A client started before its router keeps trying (Zenoh's retry
        # periods, 1 s growing to 4 s) until its deadline, then open() fails
        if mode == "client":
            limit = connect_timeout_s() if connect_timeout is None else connect_timeout
            conf.insert_json5("connect/timeout_ms", str(max(1, int(limit * 1000))))
            conf.insert_json5("connect/exit_on_failure", "true")
        else:
            conf.insert_json5("connect/timeout_ms", "0")
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if not config_file:
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
    if lease_ms is not None:
        conf.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
        conf.insert_json5("transport/link/tx/keep_alive", "4")
    if router and not config_file:
        for key, value in router_limits().items():
            conf.insert_json5(f"transport/unicast/{key}", str(value))
    if not shm:
        conf.insert_json5("transport/shared_memory/enabled", "false")
    if router:
        raise_open_files()
    else:
        add_auth(conf, user, password)
    return conf


def open_router(listen, lease_ms=DEFAULT_LEASE_MS, dictionary=None, access_control=None):
    """A router in this process, listening on ``listen``; with ``dictionary``
    (a usrpwd ``user:password`` file) every client must authenticate, with
    ``access_control`` (an ACL section, orchestrator/deployment/acl.py) each
    user may do only what its rules allow."""
    conf = make_config(mode="router", listen=listen, lease_ms=lease_ms)
    if dictionary:
        conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(dictionary))
    if access_control:
        conf.insert_json5("access_control", json.dumps(access_control))
    return zenoh.open(conf)


def open_session(args=None, mode=None, connect=(), listen=(), config_file=None,
                 lease_ms=DEFAULT_LEASE_MS, user=None, password=None,
                 shm=True, connect_timeout=None, stop=None, check=None) -> zenoh.Session:
    """A session as ``make_config`` builds it. A client that gets none by its
    deadline raises RouterUnreachable (one line: the router, the wait, the
    likely cause). ``stop`` (a threading.Event): open in a worker thread while
    this one waits, so the caller's signal handlers run (Python runs them only
    in the main thread, which Zenoh's open() holds in native code for the
    whole wait); KeyboardInterrupt once ``stop`` is set, the worker left to
    close whatever it opens later. ``check()``: called while waiting, e.g. to
    raise if the process hosting the router died."""
    if args is not None:
        mode, connect, listen = args.mode, args.connect, args.listen
        config_file = args.zenoh_config
    mode = mode or "client"
    conf = make_config(mode, connect, listen, config_file, lease_ms, user, password, shm,
                       connect_timeout)
    limit = connect_timeout_s() if connect_timeout is None else connect_timeout
    endpoints = list(connect) or [e for e in os.environ.get("SUBCDM_CONNECT", "").split(",") if e]
    who = user or os.environ.get("SUBCDM_USER")

    def failed(exc):
        if mode == "client" and "Unable to connect" in str(exc):
            return RouterUnreachable(unreachable_message(endpoints, who, limit))
        return exc
    if stop is None and check is None:
        try:
            return zenoh.open(conf)
        except zenoh.ZError as exc:
            raise failed(exc) from None
    import threading
    box, done, lock = {}, threading.Event(), threading.Lock()

    def worker():
        try:
            session = zenoh.open(conf)
        except BaseException as exc:       # noqa: BLE001 (handed to the waiting thread)
            box["error"] = exc
        else:
            with lock:
                if box.get("abandoned"):
                    session.close()
                else:
                    box["session"] = session
        done.set()
    threading.Thread(target=worker, name="zenoh-open", daemon=True).start()

    def abandon():
        with lock:
            box["abandoned"] = True
            late = box.pop("session", None)
        if late is not None:
            late.close()
    while not done.wait(0.05):
        if stop is not None and stop.is_set():
            abandon()
            raise KeyboardInterrupt
        if check is not None:
            try:
                check()
            except BaseException:
                abandon()
                raise
    if "error" in box:
        exc = box["error"]
        raise (failed(exc) if isinstance(exc, zenoh.ZError) else exc) from None
    return box["session"]


def blocking_publisher(session, key_expr):
    """Lock-step traffic must not be dropped under load (put drops by default)."""
    return session.declare_publisher(key_expr, congestion_control=zenoh.CongestionControl.BLOCK)


def fetch_config(session, key_expr, timeout_s=None) -> bytes:
    """Ask the orchestrator's queryable for the run's configuration, retrying
    until it answers (it may start after us; $SUBCDM_CONFIG_TIMEOUT_S, 30 s)."""
    import time
    if timeout_s is None:
        timeout_s = float(os.environ.get("SUBCDM_CONFIG_TIMEOUT_S") or 30.0)
    deadline = time.monotonic() + timeout_s
    last_error = "no reply"
    wait = 2.0
    while time.monotonic() < deadline:
        # each try waits longer (2, 4, 8, 10 s): a loaded orchestrator still
        # answers, and a thousand robots do not re-ask every 2 s meanwhile
        for reply in session.get(key_expr, timeout=max(0.5, min(wait, deadline - time.monotonic()))):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
            last_error = str(reply.err.payload.to_string()) if reply.err else last_error
        wait = min(2 * wait, 10.0)
        time.sleep(0.2)
    raise TimeoutError(f"no configuration at {key_expr} after {timeout_s} s ({last_error})")
