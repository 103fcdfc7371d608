"""The robot process: one pure controller behind Zenoh, and nothing else.

It needs only a router endpoint, the run id and its robot id; the run's
configuration comes from the orchestrator's queryable. Each tick it waits for
its sense (from the world) and its inbox (from the range gate) of the same
tick, steps the controller and publishes its command (with telemetry) and its
broadcast. Malformed messages are dropped and counted.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

from core import protocol as P
from agent.controllers import make_controller
from agent.identity import open_robot_session
from core.messages import Sense
from core.params import controller_params_from_dict
from core.initial import initial_opinions
from core.zenoh_session import add_zenoh_flags, blocking_publisher, fetch_config, open_session


class RobotNode:
    def __init__(self, session, run: str, robot_id: int, config_msg: dict, life: int = 0,
                 stopped=None):
        self.session, self.run, self.id = session, run, robot_id
        cfg = config_msg["config"]
        params = controller_params_from_dict(cfg["controller"])
        if not 0 <= robot_id < cfg["robots"]:
            raise ValueError(f"robot id {robot_id} is not in this run (0..{cfg['robots'] - 1})")
        opinion = initial_opinions(cfg["seed"], cfg["robots"])[robot_id]
        self.controller = make_controller(cfg["strategy"], robot_id, params, cfg["seed"],
                                          opinion, config_msg.get("leader_id"), life=life)
        self.lock = threading.Lock()
        self.senses = {}
        self.inboxes = {}
        self.last_tick = -1
        # the world senses ticks 0..max_ticks-1; the gate's inbox after the
        # last tick is max_ticks: anything later is garbage, not early
        self.max_ticks = int(round(cfg["max_time"] * cfg["controller"]["tick_rate"]))
        self.dropped = 0
        self.reported = False
        self.stopped = stopped or threading.Event()   # set by ctl stop (and main's signals)
        self.cmd_pub = blocking_publisher(session, P.robot_key(run, robot_id, "cmd"))
        self.tx_pub = blocking_publisher(session, P.robot_key(run, robot_id, "tx"))
        self.status_pub = blocking_publisher(session, P.robot_key(run, robot_id, "status"))
        self.subs = [
            session.declare_subscriber(P.robot_key(run, robot_id, "sense"), self.on_sense),
            session.declare_subscriber(P.robot_key(run, robot_id, "inbox"), self.on_inbox),
            session.declare_subscriber(P.key(run, "ctl"), self.on_ctl),
        ]
        self.token = session.liveliness().declare_token(P.alive_key(run, "agent", robot_id))

    def on_sense(self, sample):
        try:
            msg = P.decode(sample.payload.to_bytes(), "sense", self.run)
            P.check_sense(msg)
        except P.ProtocolError:
            self.dropped += 1
            return
        if msg["tick"] >= self.max_ticks:
            self.dropped += 1              # beyond the run
            return
        self._offer(msg["tick"], self.senses, Sense(msg["tick"], msg["g"], msg["p"]))

    def on_inbox(self, sample):
        try:
            msg = P.decode(sample.payload.to_bytes(), "inbox", self.run)
            items = P.check_inbox(msg)
        except P.ProtocolError:
            self.dropped += 1
            return
        if msg["tick"] > self.max_ticks:
            self.dropped += 1              # beyond the run
            return
        self._offer(msg["tick"], self.inboxes, items)

    def on_ctl(self, sample):
        try:
            msg = P.decode(sample.payload.to_bytes(), "ctl", self.run)
        except P.ProtocolError:
            self.dropped += 1
            return
        if msg["op"] == "stop":
            self.report()
            self.stopped.set()

    def report(self):
        """Tell the orchestrator, once, how many messages were dropped."""
        with self.lock:
            if self.reported:
                return
            self.reported = True
        self.status_pub.put(P.encode("status", self.run, max(self.last_tick, 0), kind="agent",
                                     status="finished", id=self.id, dropped=self.dropped))

    def _offer(self, tick, store, value):
        with self.lock:
            if tick <= self.last_tick:
                self.dropped += 1          # stale
                return
            store[tick] = value
            if tick in self.senses and tick in self.inboxes:
                self._step(tick)

    def _step(self, tick):
        sense = self.senses.pop(tick)
        inbox = self.inboxes.pop(tick)
        for store in (self.senses, self.inboxes):   # anything older is stale now
            for t in [t for t in store if t < tick]:
                del store[t]
        self.last_tick = tick
        out = self.controller.step(sense, inbox)
        # tx first: the gate must have it before the world can start tick+1
        self.tx_pub.put(P.encode("tx", self.run, tick, id=self.id, b=out.broadcast))
        self.cmd_pub.put(P.encode("cmd", self.run, tick, id=self.id, w=list(out.command),
                                  tel=list(out.telemetry)))

    def close(self):
        try:
            self.token.undeclare()
            for s in self.subs:
                s.undeclare()
        except Exception:
            pass


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m agent", description=__doc__)
    add_zenoh_flags(ap)
    ap.add_argument("--run", default=os.environ.get("SUBCDM_RUN"), help="run id ($SUBCDM_RUN)")
    ap.add_argument("--id", dest="robot_id", help="robot id: a number, 'hostname' (its "
                    "ordinal) or 'claim' (ask the orchestrator); $SUBCDM_ROBOT_ID")
    ap.add_argument("--lease-ms", type=int, default=1000)
    ap.add_argument("--life", type=int, default=0,
                    help="restart number after a crash (a fresh controller)")
    args = ap.parse_args(argv)
    if not args.run:
        ap.error("--run (or SUBCDM_RUN) is required")
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    try:
        session, robot_id = open_robot_session(args, open_session)   # agent/identity.py
    except ValueError as exc:
        ap.error(str(exc))
    try:
        msg = P.decode(fetch_config(session, P.key(args.run, "config")), "config", args.run)
        node = RobotNode(session, args.run, robot_id, msg, life=args.life, stopped=stop)
        while not stop.wait(0.5):    # a signal or ctl stop ends the wait at once
            pass
        node.report()
        node.close()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
