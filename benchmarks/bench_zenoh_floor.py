"""Zenoh's floor on this machine: N echo processes in lock-step, no controller.

Each tick a driver publishes ``--in`` messages to every echo process; each
echo process, once it has all of them, publishes ``--out`` messages back; the
driver waits for all of them. Prints ticks/s, so the emulator's figure can be
read against what the transport alone allows for the same message pattern.

    python benchmarks/bench_zenoh_floor.py --robots 100 --in 2 --out 2
"""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import threading
import time

ECHO = r"""
import sys, threading, zenoh, json, os
sys.path.insert(0, os.environ["SUBCDM_ROOT"])
from subcdm.core.zenoh_session import open_session, blocking_publisher
ep, rid, nin, nout = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
s = open_session(mode="client", connect=[ep])
pubs = [blocking_publisher(s, f"floor/out/{rid}/{k}") for k in range(nout)]
seen = {}
lock = threading.Lock()
def on(sample):
    msg = json.loads(sample.payload.to_bytes())
    with lock:
        t = msg["tick"]; seen[t] = seen.get(t, 0) + 1
        if seen[t] == nin:
            del seen[t]
            for p in pubs:
                p.put(json.dumps({"tick": t, "w": [0.1, 0.2]}).encode())
subs = [s.declare_subscriber(f"floor/{rid}/in{k}", on) for k in range(nin)]
tok = s.liveliness().declare_token(f"floor/alive/{rid}")
threading.Event().wait(float(sys.argv[5]))
s.close()
"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", type=int, default=100)
    ap.add_argument("--in", dest="nin", type=int, default=2)
    ap.add_argument("--out", dest="nout", type=int, default=2)
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--runtime", default="(app: (worker_threads: 1), rx: (handover: app), "
                    "tx: (handover: app), acc: (handover: app), net: (handover: app))",
                    help="ZENOH_RUNTIME for the echo processes ('' for Zenoh's default)")
    ap.add_argument("--transport", default="tcp", choices=("tcp", "unix"),
                    help="the router's endpoint: TCP on loopback or a Unix socket")
    args = ap.parse_args()
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    sys.path.insert(0, root)
    from subcdm.core.zenoh_session import blocking_publisher, open_session
    from subcdm.orchestrator.running.emulator import free_port
    if args.transport == "unix":
        import tempfile
        ep = f"unixsock-stream/{tempfile.mkdtemp(prefix='floor-')}/router.sock"
    else:
        ep = f"tcp/127.0.0.1:{free_port()}"
    s = open_session(mode="router", listen=[ep])
    n = args.robots
    alive = set()
    done = threading.Condition()
    got = {}
    s.liveliness().declare_subscriber("floor/alive/*", lambda smp: alive.add(str(smp.key_expr)))

    def on_out(sample):
        import json
        t = json.loads(sample.payload.to_bytes())["tick"]
        with done:
            got[t] = got.get(t, 0) + 1
            if got[t] == n * args.nout:
                done.notify_all()
    sub_out = s.declare_subscriber("floor/out/**", on_out)
    pubs = [[blocking_publisher(s, f"floor/{r}/in{k}") for k in range(args.nin)] for r in range(n)]
    env = dict(os.environ, SUBCDM_ROOT=root)
    if args.runtime:
        env["ZENOH_RUNTIME"] = args.runtime
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-c", ECHO, ep, str(r), str(args.nin), str(args.nout),
                               "600"], env=env) for r in range(n)]
    try:
        while len(alive) < n:
            time.sleep(0.01)
        start_s = time.perf_counter() - t0
        time.sleep(0.5)
        import json
        clk = os.sysconf("SC_CLK_TCK")

        def cpu(pid):
            try:
                f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
                return (int(f[11]) + int(f[12])) / clk
            except OSError:
                return 0.0
        e0, r0 = sum(cpu(p.pid) for p in procs), time.process_time()
        t1 = time.perf_counter()
        for t in range(args.ticks):
            body = json.dumps({"tick": t, "g": [1.0] * 4, "p": [0.0] * 24}).encode()
            for r in range(n):
                for p in pubs[r]:
                    p.put(body)
            with done:
                done.wait_for(lambda: got.get(t, 0) >= n * args.nout, timeout=10)
        rate = args.ticks / (time.perf_counter() - t1)
        echo_ms = 1000 * (sum(cpu(p.pid) for p in procs) - e0) / args.ticks
        hub_ms = 1000 * (time.process_time() - r0) / args.ticks
        print(f"{platform.processor() or platform.machine()} cores={os.cpu_count()} "
              f"{args.transport} robots={n} in={args.nin} out={args.nout} start={start_s:.2f}s "
              f"ticks/s={rate:.1f} cpu ms/tick: echoes {echo_ms:.1f}, driver+router "
              f"{hub_ms:.1f}; load {os.getloadavg()[0]:.1f}")
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()
        s.close()


if __name__ == "__main__":
    main()
