"""The robot process: one pure controller behind Zenoh, and nothing else.

It needs only a router endpoint, the run id and its robot id; the run's
configuration comes from the orchestrator's queryable. Each tick the range
gate sends it one message (``robot/<id>/in``: its sense and its inbox of that
tick); it steps the controller and answers with one (``robot/<id>/out``: wheel
command, telemetry and broadcast). Malformed and stale messages are dropped
and counted; the count goes to the orchestrator when the run stops.
A controller that raises, or whose output breaks the contract (checked
here, core/strategies.output_problem), is reported at once on the robot's
status key (status "failed", the tick and the error) and stepped no more:
the orchestrator ends the run (orchestrator/running/emulator.py).
"""
from __future__ import annotations

import sys
import threading
import traceback

from subcdm.agent.controllers import controller_of
from subcdm.agent.identity import open_robot_session
from subcdm.core import protocol as P
from subcdm.core import strategies
from subcdm.core.messages import NOTHING_NEAR, Sense
from subcdm.core.node_main import ends_at_once_on_signals, node_parser, parse_conf, serve, undeclare_all
from subcdm.core.run_plan import RunPlan
from subcdm.core.zenoh_session import RouterUnreachable, blocking_publisher


def _with_inbox(msg):
    return msg, P.check_in(msg)


class RobotNode:
    def __init__(self, session, run: str, robot_id: int, config_msg: dict, life: int = 0):
        self.session, self.run, self.id = session, run, robot_id
        plan = RunPlan.of_message(config_msg)
        cfg = plan.cfg
        if not 0 <= robot_id < cfg.robots:
            raise ValueError(f"robot id {robot_id} is not in this run (0..{cfg.robots - 1})")
        self.lock = threading.Lock()
        self.last_tick = -1
        # the gate's inputs are for ticks 0..max_ticks-1: anything later is garbage
        self.max_ticks = cfg.max_ticks
        self.dropped = 0
        self.reported = self.failed = False
        self.stopped = threading.Event()   # set by ctl stop
        self.strategy = cfg.strategy
        self.status_pub = blocking_publisher(session, P.robot_key(run, robot_id, "status"))
        try:
            self.controller = controller_of(plan, robot_id, life=life)
        except Exception as exc:       # its constructor raised: say so, then exit
            self.fail(0, strategies.exception_line(exc))
            raise
        self.found = strategies.resolve(cfg.strategy)
        self.out_pub = blocking_publisher(session, P.robot_key(run, robot_id, "out"))
        self.handles = [
            session.declare_subscriber(P.robot_key(run, robot_id, "in"), self.on_in),
            session.declare_subscriber(P.key(run, "ctl"), self.on_ctl),
            # declared last: once it is seen, this robot's inputs reach it
            session.liveliness().declare_token(P.alive_key(run, "agent", robot_id)),
        ]

    def _drop(self, why: str):
        self.dropped += 1

    def on_in(self, sample):
        """One tick: this runs in Zenoh's receiving thread, one sample at a time."""
        got = P.receive(sample, "in", self.run, self._drop, _with_inbox)
        if got is None:
            return
        msg, inbox = got
        tick = msg["tick"]
        if tick <= self.last_tick or tick >= self.max_ticks:
            self.dropped += 1              # stale, repeated or beyond the run
            return
        self.last_tick = tick
        if self.failed:
            return                         # a broken controller is not stepped again
        try:
            out = self.controller.step(Sense(tick, msg["g"], msg["p"] or NOTHING_NEAR), inbox)
        except Exception as exc:
            traceback.print_exc()          # the whole of it in the robot's log
            self.fail(tick, strategies.exception_line(exc))
            return
        problem = strategies.output_problem(out, self.found)
        if problem:
            self.fail(tick, f"its output breaks the contract: {problem}")
            return
        self.out_pub.put(P.encode("out", self.run, tick, id=self.id, w=list(out.command),
                                  tel=list(out.telemetry), b=out.broadcast))

    def fail(self, tick: int, error: str):
        """Report a strategy error once, at once: the orchestrator ends the run."""
        with self.lock:
            if self.reported:
                return
            self.reported = self.failed = True
        print(f"python -m subcdm.agent: robot {self.id}: "
              f"{strategies.failure_message(self.strategy, self.id, tick, error)}",
              file=sys.stderr, flush=True)
        self.status_pub.put(P.encode("status", self.run, tick, kind="agent", status="failed",
                                     id=self.id, dropped=self.dropped, error=error))

    def on_ctl(self, sample):
        msg = P.receive(sample, "ctl", self.run, self._drop)
        if msg is None:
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

    def loop(self, stop: threading.Event):
        while not stop.wait(0.2) and not self.stopped.is_set():
            pass
        self.report()

    def close(self):
        undeclare_all(*self.handles)


def main(argv=None) -> int:
    ap = node_parser("python -m subcdm.agent", __doc__)
    ap.add_argument("--id", dest="robot_id", help="robot id: a number, 'hostname' (its "
                    "ordinal) or 'claim' (ask the orchestrator); $SUBCDM_ROBOT_ID")
    ap.add_argument("--life", type=int, default=0,
                    help="restart number after a crash (a fresh controller)")
    conf = parse_conf(ap, argv, extra=("robot_id", "life"))
    ends_at_once_on_signals()   # until the node runs (see core/node_main.serve)
    try:
        session, robot_id = open_robot_session(conf)   # agent/identity.py
    except RouterUnreachable as exc:     # one line in its log, not a traceback
        print(f"python -m subcdm.agent: {exc}", file=sys.stderr, flush=True)
        return 1
    except ValueError as exc:
        ap.error(str(exc))
    return serve(conf, None, lambda s, c, msg: RobotNode(s, c.run, robot_id, msg,
                                                         life=c.extra["life"]),
                 session=session)


if __name__ == "__main__":
    sys.exit(main())
