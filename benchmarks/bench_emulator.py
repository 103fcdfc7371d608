"""Emulator benchmark: lock-step ticks/s with one OS process per robot, where
the CPU goes (per process role), the Zenoh floor of the same message pattern
and the in-process engine, in one run; robot memory (PSS/USS).

    python benchmarks/bench_emulator.py --robots 100 --seconds 30
    python benchmarks/bench_emulator.py --router both --reps 3     # router placements, alternating
    python benchmarks/bench_emulator.py --security both --reps 3   # auth + ACL on against off
    python benchmarks/bench_emulator.py --robots 100,300,1000 --seconds 3 --no-inprocess
                                                  # swarm sizes in one sitting, same density

Prints the machine and its load, then per configuration the median ticks/s
over the run (the first 10 ticks excluded: start-up), the real-time factor,
CPU milliseconds per tick of each role (orchestrator with its embedded router
if it has one, world, gate, all robots together; from /proc/<pid>/stat over
the same ticks: less sensitive to other load than ticks/s), spawn to first
tick and late robot-ticks. Several ``--robots`` counts run one after the
other; the arena grows with the swarm to the paper's density (8 m for 100
robots) unless ``--arena`` fixes it. ``--floor`` adds benchmarks/bench_zenoh_floor.py
with the emulator's pattern (1 message in and 1 out per robot per tick);
the in-process engine's ticks/s for the same config comes last. No
recording: this measures the emulator itself.
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
CLK = os.sysconf("SC_CLK_TCK")


def mem_kb(pid: int):
    pss = uss = 0
    try:
        with open(f"/proc/{pid}/smaps_rollup") as fh:
            for line in fh:
                if line.startswith("Pss:"):
                    pss = int(line.split()[1])
                elif line.startswith(("Private_Clean:", "Private_Dirty:")):
                    uss += int(line.split()[1])
    except OSError:
        return None
    return pss, uss


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (0 if it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / CLK
    except (OSError, IndexError, ValueError):
        return 0.0


def cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


class Probe:
    """An emulator observer: tick times, CPU per role at tick 10 and at the end,
    robot memory at mid-run."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.em = None
        self.stamps = []
        self.cpu = {}
        self.mem = {}

    def pids(self) -> dict:
        em = self.em
        out = {"orchestrator": [os.getpid()], "world": [em.procs.pid("world")],
               "gate": [em.procs.pid("gate")],
               "robots": [em.agent_pid(r) for r in range(self.cfg.robots)]}
        return out

    def sample(self) -> dict:
        out = {}
        for role, pids in self.pids().items():
            if role == "orchestrator":
                out[role] = time.process_time()
            else:
                out[role] = sum(cpu_s(p) for p in pids)
        return out

    def __call__(self, tick, poses, telemetry, monitor):
        self.stamps.append(time.perf_counter())
        if tick == 10:
            self.cpu["start"] = (tick, self.sample())
        if tick == self.cfg.max_ticks - 1:
            self.cpu["end"] = (tick, self.sample())
        if tick == self.cfg.max_ticks // 2:
            for rid in range(self.cfg.robots):
                m = mem_kb(self.em.agent_pid(rid))
                if m:
                    self.mem[rid] = m


def run_emulator(cfg, router: str, secure: bool = True) -> dict:
    from subcdm.orchestrator.running.emulator import Emulator
    probe = Probe(cfg)
    em = Emulator(cfg, observers=[probe], router=router, secure=secure,
                  log_dir=os.environ.get("BENCH_LOG_DIR"))
    probe.em = em
    res = em.run()
    if res["status"] != "complete":
        print(f"  run {res['status']}: {res.get('error')}", flush=True)
    s = probe.stamps[10:]
    rate = (len(s) - 1) / (s[-1] - s[0]) if len(s) > 1 else float("nan")
    (t0, c0), (t1, c1) = probe.cpu.get("start", (0, {})), probe.cpu.get("end", (0, {}))
    per_tick = {k: 1000.0 * (c1[k] - c0[k]) / max(1, t1 - t0) for k in c0} if c0 and c1 else {}
    return {"router": router, "rate": rate, "status": res["status"], "cpu_ms": per_tick,
            "spawn_s": res["timings"].get("spawn_to_first_tick_s"),
            "late": res["late_robot_ticks"], "mem": probe.mem}


def realtime(cfg, router: str, speeds: list, reps: int, secure: bool = True) -> None:
    """The real-time clock at each speed: late robot-ticks (a robot that missed
    its tick's wall-clock slot stands still for it) and the pace kept."""
    import dataclasses
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f}; {cfg.robots} robots, {cfg.max_ticks} ticks, router {router}")
    for speed in speeds:
        for _ in range(reps):
            c = dataclasses.replace(cfg, emulator=dataclasses.replace(
                cfg.emulator, clock="realtime", speed=speed))
            x = run_emulator(c, router, secure)
            late = x["late"]["gate"] or 0
            print(f"  speed {speed:g} ({10 * speed:g} ticks/s): {x['rate']:6.1f} ticks/s kept, "
                  f"late robot-ticks {late} of {cfg.robots * cfg.max_ticks} "
                  f"({100 * late / (cfg.robots * cfg.max_ticks):.2f} %), [{x['status']}], "
                  f"load {os.getloadavg()[0]:.1f}", flush=True)


def floor(robots: int, ticks: int) -> str:
    out = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "bench_zenoh_floor.py"),
                          "--robots", str(robots), "--in", "1", "--out", "1", "--ticks", str(ticks)],
                         capture_output=True, text=True, timeout=600)
    return (out.stdout.strip().splitlines() or [out.stderr.strip()[-200:]])[-1]


def arena_for(robots: int, tile: float = 0.2) -> float:
    """The arena edge that keeps the paper's density (100 robots on 8 m x 8 m),
    in whole tiles: 17.8 m for 500 robots, 25.2 m for 1000."""
    return round(round(8.0 * (robots / 100.0) ** 0.5 / tile) * tile, 6)


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", default="100",
                    help="robot processes; several, comma-separated, run one after the other")
    ap.add_argument("--arena", type=float,
                    help="arena edge in m (default: the paper's density, 8 m per 100 robots)")
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated seconds")
    ap.add_argument("--strategy", default="distributed")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--router", default="gate", choices=("orchestrator", "gate", "both"),
                    help="where the run's Zenoh router lives (both: alternate the two)")
    ap.add_argument("--security", default="on", choices=("on", "off", "both"),
                    help="authentication and ACL on the run's router (both: alternate on/off)")
    ap.add_argument("--reps", type=int, default=1, help="repetitions (median)")
    ap.add_argument("--clock", default="lockstep", choices=("lockstep", "realtime"))
    ap.add_argument("--speed", default="1", help="realtime: multiples of 10 ticks/s, e.g. 1,2,4")
    ap.add_argument("--floor", action="store_true", help="also the Zenoh floor, 1 in + 1 out")
    ap.add_argument("--no-inprocess", action="store_true")
    ap.add_argument("--start-timeout", type=float, default=600.0,
                    help="seconds for every process to join (emulator.start_timeout_s)")
    args = ap.parse_args()
    import zenoh
    zenoh.init_log_from_env_or("error")   # this process hosts the orchestrator's session
    for n in [int(x) for x in args.robots.split(",") if x.strip()]:
        bench(args, n)


def bench(args, robots: int):
    from subcdm.core.config import load
    from subcdm.orchestrator.running.inprocess import InProcessEngine
    from subcdm.orchestrator.running.processes import check_room_for_robots
    arena = args.arena or arena_for(robots)
    cfg = load(None, {"strategy": args.strategy, "robots": robots, "seed": args.seed,
                      "max_time": args.seconds, "black": 0.44, "arena": {"size": arena},
                      "emulator": {"start_timeout_s": args.start_timeout},
                      "decision": {"hold_s": 1e6}})   # no early stop: a fixed length
    check_room_for_robots(robots)    # memory, and the router's sessions and open files
    routers = ("orchestrator", "gate") if args.router == "both" else (args.router,)
    secure = args.security != "off"
    if args.clock == "realtime":
        return realtime(cfg, routers[0], [float(s) for s in args.speed.split(",")], args.reps,
                        secure)
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.1f} at start")
    print(f"config: {args.strategy}, {cfg.robots} robots, arena {arena:g} m, {cfg.max_ticks} "
          f"ticks, lock-step, {args.reps} rep(s), routers {', '.join(routers)}")
    secures = {"on": (True,), "off": (False,), "both": (True, False)}[args.security]
    # Alternate the configurations within each repetition, so a change in the
    # machine's load falls on all of them alike.
    runs = {(r, sec): [] for r in routers for sec in secures}
    for _ in range(args.reps):
        for r, sec in runs:
            runs[r, sec].append(run_emulator(cfg, r, sec))
            x = runs[r, sec][-1]
            print(f"  {r:12s} auth {'on ' if sec else 'off'} {x['rate']:7.1f} ticks/s  "
                  f"[{x['status']}]  load {os.getloadavg()[0]:.1f}", flush=True)
    for (r, sec), xs in runs.items():
        rate = statistics.median(x["rate"] for x in xs)
        roles = xs[0]["cpu_ms"].keys()
        cpu = {k: statistics.median(x["cpu_ms"][k] for x in xs) for k in roles}
        cpu_txt = ", ".join(f"{k} {v:.2f}" for k, v in cpu.items())
        print(f"emulator, {cfg.robots} robots, router in {r}, auth+ACL {'on' if sec else 'off'}: "
              f"{rate:7.1f} ticks/s ({rate / cfg.tick_rate:5.2f}x real "
              f"time, {rate * cfg.robots:,.0f} robot-ticks/s, median of {len(xs)}); CPU ms/tick: "
              f"{cpu_txt} (total {sum(cpu.values()):.1f}); spawn to first tick "
              f"{xs[0]['spawn_s']} s; late robot-ticks {xs[0]['late']}")
        mem = xs[0]["mem"]
        if mem:
            pss = [m[0] / 1024 for m in mem.values()]
            uss = [m[1] / 1024 for m in mem.values()]
            print(f"  robot memory: PSS median {statistics.median(pss):.1f} MB, total "
                  f"{sum(pss):.0f} MB; USS (private) median {statistics.median(uss):.1f} MB "
                  f"over {len(pss)} robot processes")
    if args.floor:
        print(f"zenoh floor, 1 in + 1 out: {floor(robots, 300)}")
    if not args.no_inprocess:
        t0 = time.perf_counter()
        InProcessEngine(cfg).run()
        inproc = cfg.max_ticks / (time.perf_counter() - t0)
        print(f"in-process: {inproc:7.1f} ticks/s ({inproc / cfg.tick_rate:5.2f}x real time)")
    print(f"load average {os.getloadavg()[0]:.1f} at end", flush=True)


if __name__ == "__main__":
    main()
