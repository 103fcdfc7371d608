"""One entry for the run's Zenoh processes: the world, the range gate and a robot.

As in the zenoh-python examples, the command line becomes plain values
(``NodeConf``) and ``serve(conf, ...)`` knows nothing of argparse: it opens
the session, fetches the run's config from the orchestrator, builds the node,
runs it until it finishes or a signal arrives, and closes everything.

Shared flags: ``--mode``, ``--connect``/``-e``, ``--listen``/``-l``, ``--config``
(a Zenoh JSON5 file), ``--run`` (or $SUBCDM_RUN) and ``--lease-ms``.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

from subcdm.core.processes import set_on_signal
from subcdm.core import protocol as P
from subcdm.core.zenoh_session import RouterUnreachable, add_zenoh_flags, fetch_config, open_session


@dataclass(frozen=True)
class NodeConf:
    run: str
    mode: str = "client"
    connect: tuple = ()
    listen: tuple = ()
    zenoh_config: str | None = None
    lease_ms: int = 1000
    extra: dict = field(default_factory=dict)   # the node's own flags


def node_parser(prog: str, doc: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description=doc,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_zenoh_flags(ap)
    ap.add_argument("--run", default=os.environ.get("SUBCDM_RUN"), help="run id ($SUBCDM_RUN)")
    ap.add_argument("--lease-ms", type=int, default=1000,
                    help="Zenoh link lease: a silent peer is seen gone after about this")
    return ap


def parse_conf(ap: argparse.ArgumentParser, argv=None, extra=()) -> NodeConf:
    """The parsed flags as a NodeConf; ``extra`` names the node's own flags."""
    args = ap.parse_args(argv)
    if not args.run:
        ap.error("--run (or SUBCDM_RUN) is required")
    try:
        P.root(args.run)
    except ValueError as exc:
        ap.error(str(exc))
    return NodeConf(run=args.run, mode=args.mode, connect=tuple(args.connect),
                    listen=tuple(args.listen), zenoh_config=args.zenoh_config,
                    lease_ms=args.lease_ms, extra={k: getattr(args, k) for k in extra})


def ends_at_once_on_signals() -> None:
    """SIGTERM/SIGINT end the process at once (the default action). Used until
    a node runs: a Python handler cannot run while Zenoh blocks in open() or
    get() waiting for its router or the run's config, and a process with one
    ignored the signal (a launcher had to SIGKILL it)."""
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, signal.SIG_DFL)


def stop_on_signals(stop: threading.Event) -> threading.Event:
    """From now on SIGTERM/SIGINT set ``stop`` (the node ends cleanly, reports)."""
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, set_on_signal(stop))
    return stop


def open_node_session(conf: NodeConf, user: str):
    return open_session(mode=conf.mode, connect=conf.connect, listen=conf.listen,
                        config_file=conf.zenoh_config, lease_ms=conf.lease_ms, user=user)


def serve(conf: NodeConf, user: str, build, stop: threading.Event | None = None,
          session=None) -> int:
    """Run one node: ``build(session, conf, config_msg)`` returns an object
    with ``loop(stop)`` and ``close()``. ``session``: one already open (e.g. a
    robot that claimed its id), else one is opened as ``user``."""
    stop = stop or threading.Event()
    ends_at_once_on_signals()
    import zenoh
    zenoh.init_log_from_env_or("error")   # Zenoh's own errors in the log (RUST_LOG=debug etc.)
    if session is None:
        try:
            session = open_node_session(conf, user)
        except RouterUnreachable as exc:     # one line in its log, not a traceback
            print(f"subcdm {user or 'node'}: {exc}", file=sys.stderr, flush=True)
            return 1
    try:
        msg = P.decode(fetch_config(session, P.key(conf.run, "config")), "config", conf.run)
        node = build(session, conf, msg)
        stop_on_signals(stop)
        if hasattr(node, "wake"):
            # a node waiting on its condition (up to 0.5 s) hears a stop at
            # once: measured 0.2 s of a world's 0.6 s SIGTERM exit
            def wake_on_stop():
                stop.wait()
                node.wake()
            threading.Thread(target=wake_on_stop, daemon=True, name="wake-on-stop").start()
        try:
            node.loop(stop)
            time.sleep(0.2)   # let the last messages leave before the session closes
        finally:
            node.close()
    finally:
        session.close()
    return 0


def undeclare_all(*handles) -> None:
    """Undeclare subscribers, tokens and queryables, ignoring those already gone."""
    for h in handles:
        try:
            h.undeclare()
        except Exception:
            pass
