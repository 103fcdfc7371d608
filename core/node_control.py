"""What the world and the range-gate processes share beside the tick: the
counters of what they dropped, and the orchestrator's start and stop."""
from __future__ import annotations

import threading

from subcdm.core import protocol as P


class Counters:
    """Messages a node dropped, by reason, and robot-ticks that came late."""

    def __init__(self):
        self.dropped = {}
        self.late = 0

    def drop(self, why: str):
        self.dropped[why] = self.dropped.get(why, 0) + 1


class Control:
    """ctl start/stop as seen by a node (the orchestrator's only say in a run),
    and how far the orchestrator has delivered its faults (ctl faults)."""

    def __init__(self, run: str, counters: Counters, cond: threading.Condition):
        self.run, self.counters, self.cond = run, counters, cond
        self.started = threading.Event()
        self.stop_tick = None
        self.faults_done = -1     # ctl faults: the orchestrator's faults are delivered to here

    def on_ctl(self, sample):
        msg = P.receive(sample, "ctl", self.run, self.counters.drop)
        if msg is None:
            return
        with self.cond:
            if msg["op"] == "faults":
                self.faults_done = max(self.faults_done, msg["tick"])
            else:
                if msg["op"] == "stop":
                    self.stop_tick = msg["tick"]
                self.started.set()
            self.cond.notify_all()

    def stopped(self, stop: threading.Event, tick: int) -> bool:
        return stop.is_set() or (self.stop_tick is not None and tick >= self.stop_tick)
