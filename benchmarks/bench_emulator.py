"""Emulator benchmark: lock-step ticks/s with one OS process per robot, the
in-process engine's figure beside it in the same run, and robot memory (PSS).

    python benchmarks/bench_emulator.py --robots 100 --seconds 30 --strategy distributed

Prints the machine, ticks/s over the run (first tick excluded), the
in-process ticks/s for the same config, start-up (spawn to first tick),
and per-robot private memory: PSS (proportional set size, shared pages
split among their users) and USS (pages only this process holds), from
/proc/<pid>/smaps_rollup, median and total over the robot processes.
No recording: this measures the emulator itself.
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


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


def cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated seconds")
    ap.add_argument("--strategy", default="distributed")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    from core.config import load
    from orchestrator.running.emulator import Emulator
    from orchestrator.running.inprocess import InProcessEngine
    cfg = load(None, {"strategy": args.strategy, "robots": args.robots, "seed": args.seed,
                      "max_time": args.seconds, "black": 0.44,
                      "decision": {"hold_s": 1e6}})   # no early stop: a fixed length
    stamps, mem = [], {}
    em = None

    def observer(tick, poses, telemetry, monitor):
        stamps.append(time.perf_counter())
        if tick == cfg.max_ticks // 2:
            for rid in range(cfg.robots):
                m = mem_kb(em.agent_pid(rid))
                if m:
                    mem[rid] = m
    em = Emulator(cfg, observers=[observer])
    res = em.run()
    emu = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    t0 = time.perf_counter()
    InProcessEngine(cfg).run()
    inproc = cfg.max_ticks / (time.perf_counter() - t0)
    pss = [m[0] / 1024 for m in mem.values()]
    uss = [m[1] / 1024 for m in mem.values()]
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"config: {args.strategy}, {cfg.robots} robots, {cfg.max_ticks} ticks, lock-step, "
          f"status {res['status']}")
    print(f"emulator:   {emu:7.1f} ticks/s  ({emu / cfg.tick_rate:5.2f}x real time); "
          f"spawn to first tick {res['timings'].get('spawn_to_first_tick_s')} s; "
          f"late robot-ticks {res['late_robot_ticks']}")
    print(f"in-process: {inproc:7.1f} ticks/s  ({inproc / cfg.tick_rate:5.2f}x real time); "
          f"ratio {inproc / emu:.1f}")
    if pss:
        print(f"robot memory: PSS median {statistics.median(pss):.1f} MB, total {sum(pss):.0f} MB; "
              f"USS (private) median {statistics.median(uss):.1f} MB, total {sum(uss):.0f} MB "
              f"over {len(pss)} robot processes")


if __name__ == "__main__":
    main()
