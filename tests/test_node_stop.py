"""A node (world, range gate) hears a stop at once, not at the end of the
wait on its condition it is in (up to 0.5 s in world/node.py and
world/gate_node.py): core/node_main.serve wakes it (``node.wake()``). Found
measuring issue 26's "every process stopped within a second of a strategy
error": a world took 0.6 s from SIGTERM to exit, 0.2 s of it in that wait.
A real Zenoh session (peer, in this process) serves the run's config; the
node is the smallest that waits as the world does."""
from __future__ import annotations

import signal
import threading
import time

from subcdm.core import protocol as P
from subcdm.core.node_main import NodeConf, serve
from subcdm.core.zenoh_session import open_session

RUN = "nodestop"


class Waiting:
    """Waits on its condition as WorldNode.loop does, 5 s at a time."""

    def __init__(self):
        self.cond = threading.Condition()
        self.loop_ended = None

    def loop(self, stop):
        with self.cond:
            while not stop.is_set():
                self.cond.wait(5.0)
        self.loop_ended = time.monotonic()

    def wake(self):
        with self.cond:
            self.cond.notify_all()

    def close(self):
        pass


def test_serve_wakes_a_waiting_node_on_a_stop():
    session = open_session(mode="peer", listen=["tcp/127.0.0.1:0"])
    payload = P.encode("config", RUN, 0, config={})
    q = session.declare_queryable(P.key(RUN, "config"),
                                  lambda query: query.reply(query.key_expr, payload))
    node, stop = Waiting(), threading.Event()
    old = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    set_at = []

    def stop_soon():
        time.sleep(1.0)              # the node is in its wait by then
        set_at.append(time.monotonic())
        stop.set()
    threading.Thread(target=stop_soon, daemon=True).start()
    try:
        assert serve(NodeConf(run=RUN), "world", lambda s, c, msg: node, stop=stop,
                     session=session) == 0
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        del q
    assert node.loop_ended is not None
    latency = node.loop_ended - set_at[0]
    print(f"MEASURED stop to the node's loop end: {latency:.3f} s")
    assert latency < 0.5, latency        # not the 5 s of its wait
