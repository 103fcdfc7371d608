"""The world process: pymunk physics, tiles and sensors behind Zenoh.

It runs the world's side of the shared tick (world/stepper.py). Tick t: apply
the fault schedule, sense every robot and send the range gate one frame
(``world/frame``: poses, ground and proximity readings, who is down); wait for
the gate's batch of that tick (``gate/commands``: each robot's wheel command
and telemetry, or none); step physics; publish the tick's state for the
orchestrator (``world/state``). Malformed, stale and future messages are
dropped and counted.
"""
from __future__ import annotations

import sys
import threading
import time

from subcdm.core import protocol as P
from subcdm.core.messages import Telemetry
from subcdm.core.node_control import Control, Counters
from subcdm.core.node_main import node_parser, parse_conf, serve, undeclare_all
from subcdm.core.run_plan import RunPlan
from subcdm.core.zenoh_session import blocking_publisher
from subcdm.world.stepper import WorldStepper


class WorldNode:
    def __init__(self, session, run: str, config_msg: dict):
        self.session, self.run = session, run
        self.plan = RunPlan.of_message(config_msg)
        self.cfg = self.plan.cfg
        self.n = self.cfg.robots
        self.stepper = WorldStepper.of_plan(self.plan)
        self.counters = Counters()
        self.cond = threading.Condition()
        self.control = Control(run, self.counters, self.cond)
        self.tick = -1            # the tick whose commands are awaited
        self.commands = None
        self.frame_pub = blocking_publisher(session, P.key(run, "world/frame"))
        self.state_pub = blocking_publisher(session, P.key(run, "world/state"))
        self.status_pub = blocking_publisher(session, P.key(run, "world/status"))
        self.handles = [
            session.declare_subscriber(P.key(run, "gate/commands"), self.on_commands),
            session.declare_subscriber(P.key(run, "ctl"), self.control.on_ctl),
            session.liveliness().declare_token(P.alive_key(run, "world")),
        ]

    def on_commands(self, sample):
        msg = P.receive(sample, "commands", self.run, self.counters.drop,
                        lambda m: P.check_commands(m, self.n))
        if msg is None:
            return
        with self.cond:
            if msg["tick"] != self.tick or self.commands is not None:
                self.counters.drop("stale" if msg["tick"] <= self.tick else "future")
                return
            self.commands = msg
            self.cond.notify_all()

    def status(self, status: str, **extra):
        self.status_pub.put(P.encode("status", self.run, max(int(self.tick), 0), kind="world",
                                     status=status, **extra))

    def _frame(self, tick: int):
        poses, g, near, down = self.stepper.begin_readings(tick)
        flat = poses.ravel().tolist()
        with self.cond:
            self.tick, self.commands = tick, None
        self.frame_pub.put(P.encode("frame", self.run, tick, poses=flat, g=g, p=near,
                                    down=sorted(down)))
        return flat

    def loop(self, stop: threading.Event):
        cfg = self.cfg
        # the gate paces the ticks (lock-step deadline or real-time slots);
        # here only a stall is waited out
        stall = self.plan.stall_s
        self.status("ready")
        while not self.control.started.is_set() and not stop.is_set():
            self.control.started.wait(0.1)
        flat = self._frame(0) if cfg.max_ticks and not self.control.stopped(stop, 0) else None
        for tick in range(cfg.max_ticks):
            if flat is None:
                break
            end = time.monotonic() + stall
            with self.cond:
                while (self.commands is None and not self.control.stopped(stop, tick)
                       and time.monotonic() < end):
                    self.cond.wait(min(0.5, max(0.0, end - time.monotonic())))
                msg = self.commands
            if msg is None:
                break       # stopped, or the gate is gone: nobody reads this tick
            self.counters.late += len(msg["late"])
            reported = [None if t is None else Telemetry(*t) for t in msg["tel"]]
            wheels = [None if w is None else (w[0], w[1]) for w in msg["w"]]
            telemetry = self.stepper.finish(wheels, reported)
            # the next frame first: the gate waits for it, the orchestrator does not
            nxt = tick + 1
            poses = flat
            flat = (self._frame(nxt) if nxt < cfg.max_ticks
                    and not self.control.stopped(stop, nxt) else None)
            self.state_pub.put(P.encode("state", self.run, tick, poses=poses,
                                        tel=[list(t) for t in telemetry], late=msg["late"]))
        self.status("finished", dropped=self.counters.dropped, late=self.counters.late)

    def wake(self):
        """A stop: the loop's waits on the condition end now (core/node_main.py)."""
        with self.cond:
            self.cond.notify_all()

    def close(self):
        undeclare_all(*self.handles)


def main(argv=None) -> int:
    conf = parse_conf(node_parser("python -m subcdm.world", __doc__), argv)
    return serve(conf, "world", lambda s, c, msg: WorldNode(s, c.run, msg))


if __name__ == "__main__":
    sys.exit(main())
