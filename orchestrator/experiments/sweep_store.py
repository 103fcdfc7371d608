"""A sweep's store: the results JSONL (one finished run per line, fsync'ed,
a torn last line cut on resume with a warning, a garbage line an error naming
it), its advisory lock (one sweep writes a store at a time) and the summary CSV."""
from __future__ import annotations

import csv
import json
import os
import sys
from typing import Optional

from subcdm.orchestrator.experiments.sweep_spec import fixed_s_of
from subcdm.orchestrator.observing.results import OutputError, replace_atomically

CSV_FIELDS = ("key", "rep", "seed", "root_seed", "scenario", "strategy", "black",
              "black_white_ratio", "robots", "fixed_s", "decision", "correct",
              "decision_time_s", "dm_robots_steady", "final_s", "sim_time_s", "wall_time_s",
              "cpu_time_s", "status", "engine", "moran_i", "trace_sha256")


class StoreError(OutputError):
    """A store that cannot be read or written: names the file (and the line)."""


def _warn(text: str) -> None:
    print(f"subcdm: warning: {text}", file=sys.stderr)


def _read_bytes(path: str) -> bytes:
    if os.path.isdir(path):
        raise StoreError(f"{path}: is a directory, not a sweep store (a .jsonl file)")
    try:
        if path.endswith(".gz"):                 # an archived sweep (read only)
            import gzip
            with gzip.open(path, "rb") as fh:
                return fh.read()
        with open(path, "rb") as fh:
            return fh.read()
    except OSError as exc:          # unreadable, or a .gz that is not one (or cut short)
        raise StoreError(f"{path}: cannot read the sweep store "
                         f"({exc.strerror or exc})") from None
    except EOFError:
        raise StoreError(f"{path}: the compressed store is cut short") from None


def _row(line: bytes):
    try:
        row = json.loads(line)
    except ValueError as exc:                   # not JSON, or not UTF-8
        return None, str(exc).split(":")[0]
    if not isinstance(row, dict):
        return None, f"a JSON {type(row).__name__}, not a row"
    return row, None


def read_rows(path: str, repair: bool = False, warn=None) -> list:
    """The rows of a results JSONL (or .jsonl.gz). A torn last line (a writer
    killed mid-line, or one appending right now) is skipped with a warning
    naming its line (``warn``: a callable, default stderr), and with
    ``repair`` cut off the file, so appending goes on at a line boundary. A
    bad line inside the file is no writer's doing (rows are appended whole):
    a StoreError naming the file and line, never skipped in silence."""
    warn = warn or _warn
    if not os.path.lexists(path):
        return []
    data = _read_bytes(path)
    if path.endswith(".gz"):
        repair = False
    lines = data.split(b"\n")
    rows = []
    for i, line in enumerate(lines[:-1], 1):
        if not line.strip():
            continue
        row, why = _row(line)
        if row is None:
            raise StoreError(_bad_line(path, data, i, why))
        rows.append(row)
    tail = lines[-1]
    if tail.strip():
        row, why = _row(tail)
        if row is not None:
            rows.append(row)
            if repair:                      # whole, only its newline is missing
                with open(path, "ab") as fh:
                    fh.write(b"\n")
        elif len(lines) == 1 and _whole_object(data):
            raise StoreError(_bad_line(path, data, 1, why))
        else:
            n = len(lines)
            warn(f"{path} line {n}: a torn last line ({len(tail)} bytes, {why}; a writer "
                 f"killed mid-line?) skipped" + (" and cut off" if repair else ""))
            if repair:
                with open(path, "r+b") as fh:
                    fh.truncate(len(data) - len(tail))
    return rows


def _whole_object(data: bytes) -> bool:
    try:
        return isinstance(json.loads(data), dict)
    except ValueError:
        return False


def _bad_line(path: str, data: bytes, line: int, why: str) -> str:
    if _whole_object(data):
        return (f"{path}: a run's result JSON, not a sweep store (JSONL, one run per line; "
                f"read a result with subcdm.load)")
    return (f"{path} line {line}: not a result row ({why}); a store's rows are appended "
            f"whole, so something else wrote into it: move that line out of the store")


def check_writable(path: str, what: str = "--out") -> None:
    """A store (or CSV) path that can be written: not a directory, in a
    directory that exists or can be made, not read-only."""
    if os.path.isdir(path):
        raise StoreError(f"{what} {path}: is a directory (a sweep's {what} is a file, "
                         f"e.g. {os.path.join(path, 'sweep' + ('.csv' if what == '--csv' else '.jsonl'))})")
    parent = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(parent, exist_ok=True)
    except OSError as exc:
        raise StoreError(f"{what} {path}: cannot create {parent} ({exc.strerror})") from None
    target = path if os.path.exists(path) else parent
    if not os.access(target, os.W_OK):
        why = "read-only file system" if _read_only(parent) else "permission denied"
        raise StoreError(f"{what} {path}: cannot write ({why})")


def _read_only(path: str) -> bool:
    try:
        return bool(os.statvfs(path).f_flag & os.ST_RDONLY)
    except OSError:
        return False


def lock_store(path: str):
    """The store's advisory lock (``<store>.lock``, held for the sweep): a
    second sweep on the same store is refused, naming the holder."""
    from subcdm.orchestrator.observing.locks import FileLock, LockHeld
    try:
        return FileLock(f"{path}.lock").acquire()
    except LockHeld as exc:
        raise StoreError(f"{path}: another sweep is writing this store ({exc.holder}); "
                         f"wait for it to end or give another --out") from None
    except OSError as exc:
        raise StoreError(f"{path}: cannot lock the store ({exc.strerror})") from None


class JsonlWriter:
    def __init__(self, path: str):
        os.makedirs(os.path.dirname(os.path.abspath(path)) or ".", exist_ok=True)
        self.path = path
        try:
            self.fh = open(path, "ab")
        except OSError as exc:
            raise StoreError(f"{path}: cannot append to the store ({exc.strerror})") from None

    def append(self, row: dict):
        """One row, whole or not at all: a write that fails (a full disk) is
        cut off again, so the store ends at a line boundary."""
        line = (json.dumps(row, separators=(",", ":")) + "\n").encode()
        size = self.fh.seek(0, 2)
        try:
            self.fh.write(line)
            self.fh.flush()
            os.fsync(self.fh.fileno())
        except OSError as exc:
            try:
                self.fh.close()           # the unwritten rest of the line goes with it
            except OSError:
                pass
            with open(self.path, "r+b") as fh:
                fh.truncate(size)
            self.fh = open(self.path, "ab")
            raise StoreError(f"{self.path}: cannot append run {row.get('key')} "
                             f"({exc.strerror}); the {'rows before it are' if size else 'store is'} "
                             f"kept, rerun the same command to resume") from None

    def close(self):
        try:
            self.fh.close()
        except OSError:
            pass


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

    def write(fh):
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow(csv_row(r, axis_keys))
    try:
        replace_atomically(path, write, newline="")
    except OSError as exc:
        raise StoreError(f"cannot write the summary {path} ({exc.strerror}); the runs are "
                         f"in the store") from None
    return path
