"""Result files: one JSON per run, always written whole (atomic rename), its
room on the disk reserved before the run, its name claimed for the run."""
from __future__ import annotations

import json
import os
import platform
import socket

from subcdm.core.config import ConfigError, to_dict
from subcdm.core.strategies import safe_name

REQUIRED_KEYS = ("strategy", "black", "robots", "seed", "decision", "correct",
                 "decision_time_s", "dm_robots_steady", "sim_time_s", "wall_time_s",
                 "trace_sha256")


ENGINE_TAGS = ("in-process", "emulator")      # the result's "engine"


def run_name(cfg, engine: str, scenario=None) -> str:
    """A run's default name: strategy-bBLACK-nROBOTS-sSEED[-SCENARIO]-ENGINE.
    The scenario and the engine are in it so that the tour's steps (the same
    seed in both engines, then a scenario) never meet in one --out; a name
    taken anyway gets -2, -3, ... (RunClaim)."""
    if engine not in ENGINE_TAGS:
        raise ValueError(f"engine {engine!r}: not one of {ENGINE_TAGS}")
    name = f"{safe_name(cfg.strategy)}-b{cfg.black:.2f}-n{cfg.robots}-s{cfg.seed}"
    if scenario:
        tag = os.path.splitext(os.path.basename(str(scenario)))[0]
        if tag != "baseline":
            name += f"-{safe_name(tag)}"
    return f"{name}-{engine}"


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


def replace_atomically(path: str, write, newline=None) -> None:
    """``write(fh)`` into a temporary file beside ``path``, then rename it
    over ``path``, so a reader never sees half a file; an OSError (a full
    disk) leaves no temporary file and is raised for the caller to name."""
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "w", newline=newline) as fh:
            write(fh)
        os.replace(tmp, path)
    except OSError:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def write_json(path: str, data: dict) -> str:
    """Write atomically (replace_atomically); a write that fails is an
    OutputError naming the file."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)

    def write(fh):
        json.dump(data, fh, indent=1)
        fh.write("\n")
    try:
        replace_atomically(path, write)
    except OSError as exc:
        raise OutputError(f"cannot write {path} ({exc.strerror})") from None
    return path

class OutputError(ConfigError):
    """A result or store that cannot be written (or read) where it was asked
    to be (a full disk, a read-only place, a corrupt store): one line, exit 2."""


def check_name(name: str, what: str = "--name") -> str:
    """A run name is one file name inside ``--out``: no directory part, so no
    run writes outside its results directory."""
    if (not name or name in (".", "..") or "/" in name or "\0" in name
            or (os.sep != "/" and os.sep in name)):
        raise ConfigError(f"{what} {name!r}: a run name is a file name inside --out "
                          f"(no '/', not '.' or '..')")
    return name


# the files of one run in --out, by name (the claim checks none is there)
OUTPUT_SUFFIXES = (".json", ".rrd", ".trace.jsonl")


class RunClaim:
    """A run's output names in ``out_dir``, held for the run (an advisory lock
    on ``.<name>.lock``): a second run of the same name, at the same time or
    later, gets ``<name>-2`` (then -3, ...) and ``renamed`` says so."""

    def __init__(self, out_dir: str, name: str, limit: int = 1000):
        from subcdm.orchestrator.observing.locks import FileLock, LockHeld
        self.out_dir = out_dir
        self.asked = name
        for i in range(1, limit + 1):
            cand = name if i == 1 else f"{name}-{i}"
            lock = FileLock(os.path.join(out_dir, f".{cand}.lock"))
            try:
                lock.acquire()
            except LockHeld:
                continue
            except OSError as exc:          # a read-only or full results directory
                raise OutputError(f"--out {out_dir}: cannot write in it "
                                  f"({exc.strerror})") from None
            _remove_stale_reservations(out_dir, cand)
            if any(os.path.lexists(os.path.join(out_dir, cand + s)) for s in OUTPUT_SUFFIXES):
                lock.release()
                continue
            self.name, self.lock = cand, lock
            return
        raise OutputError(f"{out_dir}: {name} and {limit - 1} numbered names after it are taken")

    @property
    def renamed(self) -> bool:
        return self.name != self.asked

    def note(self) -> str:
        return (f"{os.path.join(self.out_dir, self.asked)}.* exist or are being written "
                f"by another run: this run is {self.name}")

    def release(self) -> None:
        self.lock.release()


def _remove_stale_reservations(out_dir: str, name: str) -> None:
    """``<name>.json.tmpPID`` files of a run killed with -9 (the room it
    reserved, never filled): with the name's lock held, no one else writes
    them."""
    prefix = f"{name}.json.tmp"
    try:
        names = os.listdir(out_dir)
    except OSError:
        return
    for n in names:
        if n.startswith(prefix) and n[len(prefix):].isdigit():
            try:
                os.unlink(os.path.join(out_dir, n))
            except OSError:
                pass


def reserve_size(cfg) -> int:
    """Bytes to set aside for a run's result JSON (measured: 16 KB at 100
    robots over 600 s; the per-second series grow with the time, the events
    and lists with the robots)."""
    return 64 * 1024 + 4 * 16 * (int(cfg.max_time) + 1) + 256 * cfg.robots


class ResultFile:
    """A result JSON whose room on the disk is taken before the run
    (``posix_fallocate`` of a temporary file next to it), so a recording that
    fills the disk cannot leave the result with nowhere to go. ``write``
    fills it and renames it into place; if even that fails, the result goes
    to a fallback file in the system's temporary directory."""

    def __init__(self, path: str, size: int):
        self.path = path
        self.tmp = f"{path}.tmp{os.getpid()}"
        self.size = size
        try:
            fd = os.open(self.tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            try:
                os.posix_fallocate(fd, 0, size)
            finally:
                os.close(fd)
        except OSError as exc:
            self.discard()
            raise OutputError(f"{os.path.dirname(path) or '.'}: no room for the result "
                              f"({exc.strerror})") from None

    def write(self, data: dict) -> tuple:
        """(path written, None) or (fallback path or None, the one-line problem)."""
        body = (json.dumps(data, indent=1) + "\n").encode()
        try:
            fd = os.open(self.tmp, os.O_WRONLY)
            try:
                os.pwrite(fd, body, 0)
                os.ftruncate(fd, len(body))
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(self.tmp, self.path)
            return self.path, None
        except OSError as exc:
            self.discard()
            why = f"cannot write {self.path} ({exc.strerror})"
        import tempfile
        alt = None
        try:
            fd, alt = tempfile.mkstemp(prefix=os.path.basename(self.path)[:-5] + "-",
                                       suffix=".json")
            try:
                os.write(fd, body)
                os.fsync(fd)
            finally:
                os.close(fd)
            return alt, f"{why}; the result is in {alt} instead"
        except OSError as exc:
            if alt is not None:
                try:
                    os.unlink(alt)
                except OSError:
                    pass
            return None, f"{why}, nor in {tempfile.gettempdir()} ({exc.strerror}): the result is lost"

    def discard(self) -> None:
        try:
            os.unlink(self.tmp)
        except FileNotFoundError:
            pass
