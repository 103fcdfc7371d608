"""The functions and result types behind ``import subcdm`` (see subcdm/__init__.py).

Settings are the config's keys (docs/configuration.md): top-level ones as
keywords (``robots=30``, ``max_time=120``), section keys as a dict
(``comm={"drop": 0.5}``) or dotted (``**{"comm.drop": 0.5}``); ``scenario``
(a built-in name or a TOML file), ``config`` (a TOML file), ``profile``;
``strategy_params``: the strategy's ``[strategy.<name>]`` keys. They are
layered as on the command line: profile, file, scenario, the rest.
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence, Union

import numpy as np

from subcdm.core.config import Config, ConfigError, from_dict, layered

# the per-second series of a result, as numpy arrays (None -> NaN)
SERIES = ("dm_robots_per_s", "white_share_dm_per_s", "white_share_all_per_s",
          "robots_down_per_s")


def _series(values) -> np.ndarray:
    if values is None:
        return np.array([], dtype=float)
    return np.array([np.nan if v is None else v for v in values], dtype=float)


class LoadError(ConfigError):
    """Anything ``subcdm.load`` cannot read as a result or a sweep store (not
    there, a directory, not UTF-8 or JSON, not a result, a garbage store line):
    one type for every bad input, naming the file (and the line)."""


@dataclass
class Result:
    """One run. The scalar fields are the result JSON's keys (docs/usage.md);
    the ``*_per_s`` series are numpy arrays, one value per simulated second;
    ``raw`` is the whole result dict (detectors, events, the config, ...)."""
    strategy: str
    black: float
    robots: int
    seed: int
    decision: Optional[int]          # 0 black, 1 white, None: no decision
    correct: Optional[bool]
    decision_time_s: Optional[float]
    dm_robots_steady: Optional[float]
    sim_time_s: float
    wall_time_s: float
    trace_sha256: str
    status: str
    engine: str
    dm_robots_per_s: np.ndarray
    white_share_dm_per_s: np.ndarray
    white_share_all_per_s: np.ndarray
    robots_down_per_s: np.ndarray
    raw: dict = field(repr=False)
    path: Optional[str] = None       # the JSON file it was read from or written to

    @classmethod
    def of(cls, result: dict, path: Optional[str] = None) -> "Result":
        names = {f.name for f in dataclasses.fields(cls)} - set(SERIES) - {"raw", "path"}
        return cls(**{k: result.get(k) for k in names},
                   **{k: _series(result.get(k)) for k in SERIES}, raw=result, path=path)

    @property
    def config(self) -> Config:
        """The run's whole config."""
        return from_dict(self.raw["config"])

    def to_pandas(self):
        """The per-second series as a pandas DataFrame indexed by the second
        (needs pandas, which subcdm does not require)."""
        pd = _pandas()
        n = max((len(getattr(self, k)) for k in SERIES), default=0)
        cols = {k: np.pad(getattr(self, k), (0, n - len(getattr(self, k))),
                          constant_values=np.nan) for k in SERIES}
        return pd.DataFrame(cols, index=pd.RangeIndex(n, name="t_s"))


@dataclass
class Sweep:
    """A sweep's store: its complete rows (result dicts with the sweep's
    fields: key, rep, axes, point, ...) and what a run had as ``Result``."""
    rows: list = field(repr=False)
    path: Optional[str] = None
    # the rows of the runs that failed in the sweep call that returned this
    # (status "failed", "error", "traceback", key, rep, seed, axes, point):
    # a failed run is not stored (a rerun retries it), so a loaded store has none
    failed: list = field(default_factory=list, repr=False)
    # lines skipped on loading, each naming its file and line (a torn last
    # line: a writer killed mid-line, or one appending right now)
    warnings: list = field(default_factory=list, repr=False)

    @property
    def results(self) -> list:
        return [Result.of(r) for r in self.rows]

    def __len__(self) -> int:
        return len(self.rows)

    def to_pandas(self):
        """One row per run, its scalar values and its axes (needs pandas).

        Columns whose mean is what ``subcdm report`` says: ``decided`` (bool:
        the run reached a decision), ``correct`` (bool: it decided for the
        majority colour; False, not None, for an undecided run, so
        ``correct.mean()`` is the report's accuracy and ``decided &
        ~correct`` its "wrong"); ``decision_time_s`` is NaN for an undecided
        run, so its mean and median are of the runs that decided, as in the
        report. ``Result.correct`` and the stored rows keep None."""
        pd = _pandas()
        flat = []
        for r in self.rows:
            item = {k: v for k, v in r.items() if not isinstance(v, (dict, list))}
            item["decided"] = r.get("decision") is not None
            item["correct"] = r.get("correct") is True
            item.update({k: v for k, v in (r.get("axes") or {}).items() if k not in item})
            flat.append(item)
        frame = pd.DataFrame(flat)
        for k in ("decided", "correct"):        # bool even with no rows
            frame[k] = frame[k].astype(bool) if k in frame else pd.Series(dtype=bool)
        if "decision_time_s" in frame:
            frame["decision_time_s"] = pd.to_numeric(frame["decision_time_s"], errors="coerce")
        return frame


def _pandas():
    try:
        import pandas
    except ImportError:
        raise ImportError("to_pandas() needs pandas (pip install pandas); the series are "
                          "numpy arrays without it") from None
    return pandas


def config(strategy: Optional[str] = None, black: Optional[float] = None,
           seed: Optional[int] = None, *, config: Optional[str] = None,
           profile: Optional[str] = None, scenario: Optional[str] = None,
           strategy_params: Optional[dict] = None, **settings: Any) -> Config:
    """The checked Config of these settings (the layers of the command line:
    profile, the config file, the scenario, then the rest; core/config.layered).
    A bad key or value, or a broken strategy plugin, is a ``ConfigError``
    naming it and its file ("subcdm settings" for these keywords)."""
    data = dict(settings)
    for key, value in (("strategy", strategy), ("black", black), ("seed", seed),
                       ("profile", profile)):
        if value is not None:
            data[key] = value
    if scenario:
        from subcdm.orchestrator.experiments.scenarios import path_of
        scenario = path_of(scenario)
    return layered(config, scenario, [(data, "subcdm settings")], strategy_params)


def _check_name(name: Optional[str]) -> None:
    if name is not None:
        from subcdm.orchestrator.observing.results import check_name
        check_name(name, "name")


def _check_out(out: Optional[str]) -> None:
    """``out``: a results directory (made if missing), checked before the run
    (a file there was a raw OSError after the run, and the result lost)."""
    if out:
        try:
            os.makedirs(out, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"out={out!r}: cannot create the results directory "
                              f"({exc.strerror})") from None
        if not os.access(out, os.W_OK):
            raise ConfigError(f"out={out!r}: cannot write in it")


def _finish(result: dict, out: Optional[str], name: Optional[str],
            scenario: Optional[str] = None) -> Result:
    path = None
    if out:
        from subcdm.orchestrator.observing.results import RunClaim, check_name, run_name, write_json
        os.makedirs(out, exist_ok=True)
        # the CLI's rule: a name taken in ``out`` gets -2, -3, ... (``Result.path``)
        claim = RunClaim(out, check_name(name, "name") if name
                         else run_name(from_dict(result["config"]), result["engine"], scenario))
        try:
            result["run"] = claim.name
            path = write_json(os.path.join(out, f"{claim.name}.json"), result)
        finally:
            claim.release()
    return Result.of(result, path)


# strategy, black and seed default to None, "not given": a config= file's
# values then stand (the Config's own defaults are distributed, 0.44 and 7)
def simulate(strategy: Optional[str] = None, black: Optional[float] = None,
             seed: Optional[int] = None, *,
             out: Optional[str] = None, name: Optional[str] = None,
             trace: Optional[str] = None, observers: Sequence = (), **settings: Any) -> Result:
    """One run in the in-process engine (``subcdm simulate``). ``settings``:
    see the module's docstring (e.g. ``robots=30, max_time=300,
    scenario="noise-20"``). ``out``: also write ``<out>/<run>.json``;
    ``trace``: a per-tick trace JSONL path; ``observers``: callables
    (tick, poses, telemetry, monitor) after every tick."""
    from subcdm.orchestrator.running.inprocess import InProcessEngine
    _check_name(name)
    _check_out(out)
    cfg = config(strategy, black, seed, **settings)
    result = InProcessEngine(cfg, trace_path=trace, observers=observers).run()
    return _finish(result, out, name, settings.get("scenario"))


def run(strategy: Optional[str] = None, black: Optional[float] = None,
        seed: Optional[int] = None, *,
        out: Optional[str] = None, name: Optional[str] = None, trace: Optional[str] = None,
        connect: Optional[str] = None, secure: bool = True, log_dir: Optional[str] = None,
        observers: Sequence = (), **settings: Any) -> Result:
    """One run in the emulator (``subcdm run``): a world, a range gate and
    one OS process per robot over Zenoh, lock-step unless
    ``emulator={"clock": "realtime"}``. ``connect``: an external router;
    ``secure``: authentication and access control on the embedded router.
    A run that fails has ``status == "failed"`` and ``raw["error"]``."""
    from subcdm.orchestrator.running.emulator import Emulator
    from subcdm.orchestrator.running.processes import check_room_for_robots
    _check_name(name)
    _check_out(out)
    cfg = config(strategy, black, seed, **settings)
    check_room_for_robots(cfg.robots, embedded_router=not connect)
    em = Emulator(cfg, connect=connect, trace_path=trace, observers=observers,
                  log_dir=log_dir, secure=secure)
    return _finish(em.run(), out, name, settings.get("scenario"))


def sweep(spec_or_path: Union[str, dict, None] = None, *, out: str,
          reps: Optional[int] = None, seed0: Optional[int] = None, jobs: Optional[int] = None,
          engine: Optional[str] = None, quiet: bool = True, **settings: Any) -> Sweep:
    """Many runs (``subcdm sweep``): ``spec_or_path`` a sweep TOML or a dict
    of settings (a list is an axis), ``settings`` more of them (they replace
    the file's), e.g. ``sweep(strategy=["leader", "distributed"], black=0.44,
    reps=5, out="results/s.jsonl")``. Finished runs are appended to ``out``
    at once; calling it again resumes. Returns the store's rows."""
    from subcdm.orchestrator.experiments.sweep_runner import run_sweep
    from subcdm.orchestrator.experiments.sweep_spec import load_spec
    overrides = {}
    if isinstance(spec_or_path, dict):
        overrides.update(spec_or_path)
        spec_or_path = None
    overrides.update(settings)
    # a Python list is an axis: the spec's own comma-list form of its values
    overrides = {k: ",".join(map(str, v)) if isinstance(v, (list, tuple)) else v
                 for k, v in overrides.items()}
    spec = load_spec(spec_or_path, overrides,
                     {"reps": reps, "seed0": seed0, "engine": engine}, "subcdm settings")
    parent = os.path.dirname(out)
    if parent:
        os.makedirs(parent, exist_ok=True)
    summary = run_sweep(spec, out, None, jobs, quiet)
    got = load(out)
    got.failed = list(summary["failed_rows"])
    return got


def load(path: str) -> Union[Result, Sweep]:
    """A run's result JSON as a ``Result``, or a sweep store (``.jsonl``,
    ``.jsonl.gz``) as a ``Sweep`` of its complete rows. Every bad input is a
    ``LoadError`` naming the file; a torn last line of a store is skipped,
    counted in ``Sweep.warnings`` and warned about (``warnings.warn``)."""
    path = os.fspath(path)
    if path.endswith((".jsonl", ".jsonl.gz")):
        import warnings as _warnings
        from subcdm.orchestrator.experiments.sweep_store import read_rows
        if not os.path.lexists(path):
            raise LoadError(f"sweep store not found: {path}")
        skipped = []
        try:
            rows = read_rows(path, warn=skipped.append)
        except ConfigError as exc:
            raise LoadError(str(exc)) from None
        for text in skipped:
            _warnings.warn(text, stacklevel=2)
        return Sweep([r for r in rows if r.get("status") == "complete"], path,
                     warnings=skipped)
    import json
    from subcdm.orchestrator.observing.results import REQUIRED_KEYS
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except FileNotFoundError:
        raise LoadError(f"result file not found: {path}") from None
    except IsADirectoryError:
        raise LoadError(f"{path}: is a directory, not a result JSON") from None
    except OSError as exc:
        raise LoadError(f"{path}: cannot read it ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise LoadError(f"{path}: not a result JSON (not UTF-8 text: {exc.reason} at "
                        f"byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise LoadError(f"{path}: not a result JSON ({exc})") from None
    if not isinstance(data, dict):
        raise LoadError(f"{path}: not a result JSON (a JSON {type(data).__name__})")
    missing = [k for k in REQUIRED_KEYS + ("config",) if k not in data]
    if missing:
        raise LoadError(f"{path}: not a result JSON (no {', '.join(missing)})")
    return Result.of(data, path)
