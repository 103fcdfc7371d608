"""A sweep's store: the results JSONL (one finished run per line, fsync'ed,
a torn last line cut on resume) and the summary CSV."""
from __future__ import annotations

import csv
import json
import os
from typing import Optional

from orchestrator.experiments.sweep_spec import fixed_s_of

CSV_FIELDS = ("key", "rep", "seed", "root_seed", "scenario", "strategy", "black",
              "black_white_ratio", "robots", "fixed_s", "decision", "correct",
              "decision_time_s", "dm_robots_steady", "final_s", "sim_time_s", "wall_time_s",
              "cpu_time_s", "status", "engine", "moran_i", "trace_sha256")


def read_rows(path: str, repair: bool = False) -> list:
    """The rows of a results JSONL (or .jsonl.gz). A torn last line (a writer killed mid-line)
    is skipped, and with ``repair`` cut off the file, so appending goes on at a
    line boundary. A bad line inside the file is skipped."""
    if not os.path.exists(path):
        return []
    if path.endswith(".gz"):                 # an archived sweep (read only)
        import gzip
        with gzip.open(path, "rb") as fh:
            data = fh.read()
        repair = False
    else:
        with open(path, "rb") as fh:
            data = fh.read()
    lines = data.split(b"\n")
    rows = []
    for line in lines[:-1]:
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                pass
    tail = lines[-1]
    if tail.strip():
        try:
            rows.append(json.loads(tail))
            if repair:                      # whole, only its newline is missing
                with open(path, "ab") as fh:
                    fh.write(b"\n")
        except json.JSONDecodeError:
            if repair:
                with open(path, "r+b") as fh:
                    fh.truncate(len(data) - len(tail))
    return rows


class JsonlWriter:
    def __init__(self, path: str):
        os.makedirs(os.path.dirname(os.path.abspath(path)) or ".", exist_ok=True)
        self.fh = open(path, "a", encoding="utf-8")

    def append(self, row: dict):
        self.fh.write(json.dumps(row, separators=(",", ":")) + "\n")
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self):
        self.fh.close()


def black_white_ratio(black) -> Optional[float]:
    if black is None or black >= 1:
        return None
    return round(black / (1 - black), 4)


def csv_row(row: dict, axis_keys: list) -> dict:
    out = {k: row.get(k) for k in CSV_FIELDS}
    out["black_white_ratio"] = black_white_ratio(row.get("black"))
    out["fixed_s"] = fixed_s_of(row)
    out["scenario"] = row.get("scenario") or "baseline"
    for k in axis_keys:
        out[f"axis:{k}"] = (row.get("axes") or {}).get(k)
    return out


def write_csv(rows: list, path: str) -> str:
    axis_keys = []
    for r in rows:
        for k in (r.get("axes") or {}):
            if k not in axis_keys:
                axis_keys.append(k)
    fields = list(CSV_FIELDS) + [f"axis:{k}" for k in axis_keys]
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow(csv_row(r, axis_keys))
    os.replace(tmp, path)
    return path
