"""Result files: one JSON per run, always written whole (atomic rename)."""
from __future__ import annotations

import json
import os
import platform
import socket

from core.config import to_dict
from core.strategies import safe_name

REQUIRED_KEYS = ("strategy", "black", "robots", "seed", "decision", "correct",
                 "decision_time_s", "dm_robots_steady", "sim_time_s", "wall_time_s",
                 "trace_sha256")


def run_name(cfg) -> str:
    return f"{safe_name(cfg.strategy)}-b{cfg.black:.2f}-n{cfg.robots}-s{cfg.seed}"


def build_result(cfg, monitor, *, engine: str, ticks: int, wall_time_s: float,
                 trace_sha256: str, status: str = "complete", extra=None) -> dict:
    result = {
        "strategy": cfg.strategy, "black": cfg.black, "robots": cfg.robots,
        "seed": cfg.seed, "profile": cfg.profile, "engine": engine, "status": status,
    }
    result.update(monitor.summary())
    result.update({
        "sim_time_s": ticks / cfg.tick_rate,
        "ticks": ticks,
        "wall_time_s": round(wall_time_s, 3),
        "real_time_factor": round(ticks / cfg.tick_rate / wall_time_s, 2) if wall_time_s > 0 else None,
        "trace_sha256": trace_sha256,
        "events": [{"tick": t, "text": text} for t, text in monitor.events],
        "host": {"hostname": socket.gethostname(), "python": platform.python_version(),
                 "cpus": os.cpu_count()},
        "config": to_dict(cfg),
    })
    if extra:
        result.update(extra)
    return result


def write_json(path: str, data: dict) -> str:
    """Write to a temporary file and rename, so a reader never sees half a file."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as fh:
        json.dump(data, fh, indent=1)
        fh.write("\n")
    os.replace(tmp, path)
    return path
