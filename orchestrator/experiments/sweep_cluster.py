"""A sweep's runs on a Dask cluster (``subcdm sweep --cluster``; the extra ``subcdm[cluster]``):
the ``ClusterRunner`` executor (the interface: orchestrator/experiments/executors.py).

Every run is one Dask task that calls ``run_task`` (sweep_task.py) on a worker; its row comes
back to this process, which appends it to the sweep's JSONL store as it
arrives (the caller's ``handle``, as for the local pool), so the store, the
resume and the progress bar are those of a local sweep. What Dask gives:

- a worker that dies (kill -9, a lost host): the scheduler gives its tasks to
  other workers; after ``distributed.scheduler.allowed-failures`` (3) deaths
  with the same task it gives up on that run (KilledWorker), reported here as
  a failed run;
- a run that raises is no task failure: run_task returns a failed row, which
  is reported as in a local sweep and not retried (``retries=0``);
- the scheduler gone: every pending task is cancelled at once on the client
  side; that is a ClusterError here (the finished rows are already on disk, a
  rerun against a new scheduler resumes).

``--engine emulator``: each task asks for the worker resource ``emulator=1``,
so a worker started with ``--resources emulator=1`` (one per host) runs one
whole emulator run (all its processes) at a time.

Dask is imported only here and only when a cluster is used: the base install
does not need it.
"""
from __future__ import annotations

import hashlib
import importlib
import os
import uuid
from typing import Callable, Optional

from subcdm.orchestrator.experiments.executors import Executor, ExecutorError, default_jobs
from subcdm.orchestrator.experiments.sweep_task import failed_row, run_task

EXTRA = "subcdm[cluster]"
ENV = "SUBCDM_CLUSTER"
EMULATOR_RESOURCE = "emulator"
# how long to wait for the first worker to join before saying there is none
# (workers of a batch queue, dask-jobqueue, may take a while to start)
WAIT_FOR_WORKERS_S = float(os.environ.get("SUBCDM_CLUSTER_WAIT", "60"))


class ClusterError(ExecutorError):
    """The cluster cannot run the sweep (no scheduler, no worker, the scheduler lost)."""


def _distributed():
    try:
        import distributed
    except ImportError as exc:
        raise ClusterError(
            f"--cluster needs Dask distributed, which is not installed here ({exc}); "
            f"install the extra: pip install '{EXTRA}' (from a clone: pip install -e '.[cluster]')"
        ) from None
    return distributed


def parse_target(text: str):
    """``local`` / ``local:N`` -> ("local", N or None); a scheduler address
    (``tcp://HOST:8786``, ``tls://...``, or ``HOST:PORT``, taken as tcp) -> ("address", it)."""
    from subcdm.core.config import ConfigError
    t = (text or "").strip()
    if t == "local" or t.startswith("local:"):
        n = t.partition(":")[2]
        if not n:
            return "local", None
        if not n.isdigit() or int(n) < 1:
            raise ConfigError(f"--cluster local:N needs N >= 1 worker processes, got {text!r}")
        return "local", int(n)
    if "://" in t:
        return "address", t
    host, _, port = t.rpartition(":")
    if host and port.isdigit():
        return "address", f"tcp://{t}"
    raise ConfigError(f"--cluster expects a scheduler address (tcp://HOST:8786) or local[:N], "
                      f"got {text!r}")


# ------------------------------------------------------------- on the worker

_FINGERPRINT = None
PACKAGES = ("subcdm", "subcdm.core", "subcdm.agent", "subcdm.world", "subcdm.orchestrator")


def code_fingerprint() -> str:
    """A hash of the project's code (its .py and .toml files) as this process
    imports it. A run is bit-for-bit the same only with the same code, so a
    worker with other code (an older install) is refused, not silently used."""
    global _FINGERPRINT
    if _FINGERPRINT is None:
        h = hashlib.sha256()
        for pkg in PACKAGES:
            # subcdm's own files only (its sub-packages are walked apart): an
            # editable install maps them to the repository's folders, a wheel
            # nests them, and both hash the same
            root = os.path.dirname(importlib.import_module(pkg).__file__)
            for dirpath, dirs, files in os.walk(root):
                dirs[:] = ([] if pkg == "subcdm"
                           else sorted(d for d in dirs if d != "__pycache__"))
                for f in sorted(files):
                    if f.endswith((".py", ".toml")):
                        path = os.path.join(dirpath, f)
                        rel = os.path.join(pkg.replace(".", "/"), os.path.relpath(path, root))
                        h.update(rel.encode() + b"\0")
                        with open(path, "rb") as fh:
                            h.update(fh.read() + b"\0")
        _FINGERPRINT = h.hexdigest()[:16]
    return _FINGERPRINT


def plugin_codes(names: list, fresh: bool = True) -> dict:
    """On a worker: each plugin strategy's code hash (subcdm.core.strategies.plugin_code),
    or why it cannot be loaded there. ``fresh``: import it anew first (a
    version sent since may have reloaded only its top module)."""
    from subcdm.core.strategies import StrategyError, forget, plugin_code
    out = {}
    for name in names:
        try:
            if fresh:
                forget(name)
            out[name] = plugin_code(name)
        except StrategyError as exc:
            out[name] = f"error: {exc}"
        except Exception as exc:     # its source unreadable here: say so, do not crash the check
            out[name] = f"error: reading its code: {type(exc).__name__}: {exc}"
    return out


def cluster_task(task: dict, fingerprint: str, plugins: Optional[dict] = None) -> dict:
    """One run on a worker: ``run_task``, if this worker has the client's code
    (the project's, and each plugin's: a worker that joined after the check
    at connect time is checked here)."""
    import socket
    mine = code_fingerprint()
    if mine != fingerprint:
        return failed_row(task, f"worker on {socket.gethostname()} has other SubCDM code "
                                f"(fingerprint {mine}, the client's {fingerprint}): install "
                                f"the same version on every worker")
    if plugins:
        theirs = plugin_codes(sorted(plugins), fresh=False)
        for name, code in sorted(plugins.items()):
            if theirs.get(name) != code:
                return failed_row(task, f"worker on {socket.gethostname()}: strategy {name!r}: "
                                        f"{theirs.get(name)} (the client's code {code}): "
                                        f"{PLUGIN_HOW}")
    return run_task(task)


PLUGIN_HOW = ("install it on every worker host (pip install PATH), or build the image with "
              "it: deploy/containers.sh build --with PATH")

# ------------------------------------------------------------- on the client

class ClusterRunner(Executor):
    """The connection to a scheduler (or a LocalCluster started here) for one sweep."""

    def __init__(self, target: str, engine: str, stream=None, quiet: bool = False,
                 strategies: tuple = ()):
        self.kind, self.arg = parse_target(target)
        self.strategies = tuple(strategies)   # the sweep's: plugins among them are checked
        self.engine = engine
        self.stream = stream
        self.quiet = quiet
        self.dist = _distributed()
        self.client = None
        self.local = None
        self.address = None
        # task keys unique to this client: a rerun never shares a task of an
        # earlier, cancelled client that the scheduler may still be forgetting
        self.token = uuid.uuid4().hex[:8]
        self.resources = {EMULATOR_RESOURCE: 1} if engine == "emulator" else None
        self.plugins = {}                        # plugin strategy -> the client's code hash

    def _say(self, text: str):
        if not self.quiet and self.stream is not None:
            self.stream.write(text + "\n")
            self.stream.flush()

    # -- connect ---------------------------------------------------------------
    def __enter__(self):
        try:
            self._connect()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc):
        self.close()

    def _connect(self):
        dist = self.dist
        if self.kind == "local":
            # one single-threaded process per core: a run is pure Python, so
            # threads of one process would share one GIL. The emulator takes a
            # whole host per run, so `local` alone means one worker for it.
            n = self.arg or (1 if self.engine == "emulator" else default_jobs())
            import logging
            self.local = dist.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=logging.ERROR,
                                           resources={EMULATOR_RESOURCE: 1})
            self.address = self.local.scheduler_address
            self.client = dist.Client(self.local, set_as_default=False)
        else:
            self.address = self.arg
            try:
                # connect timeout: dask's distributed.comm.timeouts.connect (30 s)
                self.client = dist.Client(self.address, set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise ClusterError(f"no Dask scheduler at {self.address}: {exc} (start one with "
                                   f"`dask scheduler --port 8786`)") from None
        self._check_workers()

    def workers(self) -> dict:
        return self.client.scheduler_info(n_workers=-1)["workers"]

    def _check_workers(self):
        workers = self.workers()
        if not workers:
            self._say(f"sweep: waiting up to {WAIT_FOR_WORKERS_S:.0f} s for a worker to join "
                      f"{self.address} ...")
            try:
                self.client.wait_for_workers(1, timeout=WAIT_FOR_WORKERS_S)
            except (TimeoutError, OSError):
                raise ClusterError(
                    f"no worker joined the Dask scheduler at {self.address} in "
                    f"{WAIT_FOR_WORKERS_S:.0f} s: start workers with `dask worker {self.address} "
                    f"--nworkers N --nthreads 1` (N: the host's cores)") from None
            workers = self.workers()
        if self.resources:
            have = [w for w in workers.values()
                    if (w.get("resources") or {}).get(EMULATOR_RESOURCE, 0) >= 1]
            if not have:
                # the scheduler would hold every task until such a worker joins: forever
                raise ClusterError(
                    f"--engine emulator: none of the {len(workers)} workers of {self.address} has "
                    f"the resource '{EMULATOR_RESOURCE}': start one worker per host with `dask "
                    f"worker {self.address} --nworkers 1 --nthreads 1 --resources "
                    f"{EMULATOR_RESOURCE}=1`")
        # same code everywhere, or the rows are not those of a local sweep
        self.fingerprint = code_fingerprint()
        try:
            theirs = self.client.run(code_fingerprint)
        except Exception as exc:   # e.g. the project is not importable on a worker
            raise ClusterError(f"the workers of {self.address} cannot import SubCDM "
                               f"({type(exc).__name__}: {exc}): install it on every worker "
                               f"host (pip install '{EXTRA}')") from None
        other = sorted(a for a, fp in theirs.items() if fp != self.fingerprint)
        if other:
            raise ClusterError(f"workers {', '.join(other)} run other SubCDM code than this "
                               f"client (code fingerprint {self.fingerprint}): install the same "
                               f"version on every worker")
        self._check_plugins()

    def _check_plugins(self):
        """Every plugin strategy of the sweep, with the client's code, on every
        worker. A ``module:Class`` plugin that is not installed here is shipped
        (zipped, ``Client.upload_file``: the workers of now and later put it on
        their sys.path); an installed one must be installed on the workers too."""
        import tempfile
        from subcdm.core.strategies import plugin_archive, plugin_code
        mine = {n: plugin_code(n) for n in self.strategies}
        mine = {n: c for n, c in mine.items() if c is not None}
        self.plugins = mine
        if not mine:
            return
        with tempfile.TemporaryDirectory(prefix="subcdm-plugin-") as tmp:
            for name in sorted(mine):
                archive = plugin_archive(name, tmp)
                if archive is not None:
                    self.client.upload_file(archive)
                    self._say(f"sweep: strategy {name}: its code shipped to the workers "
                              f"({os.path.basename(archive)})")
        theirs = self.client.run(plugin_codes, sorted(mine))
        for addr, codes in sorted(theirs.items()):
            for name, code in sorted(mine.items()):
                got = codes.get(name)
                if got == code:
                    continue
                how = PLUGIN_HOW
                if isinstance(got, str) and got.startswith("error: "):
                    raise ClusterError(f"worker {addr} cannot load strategy {name!r} "
                                       f"({got[7:]}): {how}")
                raise ClusterError(f"worker {addr} has other code for strategy {name!r} "
                                   f"(plugin code {got}, the client's {code}): {how}")

    def describe(self) -> str:
        workers = self.workers()
        threads = sum(w.get("nthreads", 0) for w in workers.values())
        hosts = len({w.get("host") for w in workers.values()})
        where = "a local Dask cluster" if self.local is not None else f"the Dask cluster {self.address}"
        text = (f"{where} ({len(workers)} worker{'s' * (len(workers) != 1)}, {threads} "
                f"thread{'s' * (threads != 1)}, {hosts} host{'s' * (hosts != 1)}")
        if self.resources:
            n = sum(1 for w in workers.values()
                    if (w.get("resources") or {}).get(EMULATOR_RESOURCE, 0) >= 1)
            text += f"; {n} with {EMULATOR_RESOURCE}=1"
        return text + ")"

    def threads(self) -> int:
        return sum(w.get("nthreads", 0) for w in self.workers().values()) or 1

    def jobs(self) -> int:
        """Runs at once: the workers' threads."""
        return self.threads()

    # -- run -------------------------------------------------------------------
    def run(self, pending: list, handle: Callable[[dict], None]):
        """Submit every pending run, hand each row to ``handle`` as it arrives
        (once per run key), cancel what is left on any exit (Ctrl-C included)."""
        dist = self.dist
        by_key = {}
        seen = set()
        n = len(pending)
        try:
            for i, task in enumerate(pending):
                # priority: the sweep's order (repetition-major), as in the local pool
                f = self.client.submit(cluster_task, task, self.fingerprint, self.plugins,
                                       key=f"subcdm-run-{task['key']}-{self.token}",
                                       priority=n - i, retries=0, resources=self.resources)
                by_key[f.key] = (f, task)
            for f in dist.as_completed([f for f, _ in by_key.values()], loop=self.client.loop):
                _, task = by_key.pop(f.key)
                row = self._row(f, task)
                f.release()
                # as_completed hands each future over once; the key check keeps
                # a row from being written twice whatever happens upstream
                if row.get("key") in seen:
                    continue
                seen.add(row.get("key"))
                handle(row)
        finally:
            # Ctrl-C, SIGTERM, a failed write: the scheduler forgets the rest
            # (a run already running finishes on its worker, its row unused)
            left = [f for f, _ in by_key.values()]
            if left and self.client.status == "running":
                try:
                    self.client.cancel(left, force=True)
                except Exception:
                    pass

    def lost(self) -> bool:
        return self.client is not None and self.client.status != "running"

    def _lost_error(self) -> ClusterError:
        return ClusterError(f"lost the Dask scheduler at {self.address}: the finished runs are "
                            f"saved; start a scheduler and workers again and rerun the same "
                            f"command to resume")

    def _row(self, f, task: dict) -> dict:
        if f.status == "finished":
            try:
                row = f.result()
            except Exception as exc:
                if self.lost():
                    raise self._lost_error() from None
                return failed_row(task, f"fetching its row: {type(exc).__name__}: {exc}")
            if row.get("key") != task["key"]:      # never file a row under another run
                return failed_row(task, f"the cluster returned the row of run {row.get('key')}")
            return row
        if f.status == "cancelled":
            if self.lost():
                raise self._lost_error()
            return failed_row(task, "cancelled on the cluster (by another client?)")
        exc = f.exception()
        tb = ""
        try:
            import traceback
            tb = "".join(traceback.format_tb(f.traceback()))
        except Exception:
            pass
        if type(exc).__name__ == "KilledWorker":
            # its message names the task and says how many workers died running it
            return failed_row(task, f"KilledWorker (out of memory? see the workers' logs): {exc}", tb)
        return failed_row(task, f"{type(exc).__name__}: {exc}", tb)

    # -- close -----------------------------------------------------------------
    def close(self):
        """Close the client (and the local cluster started here). After the
        scheduler was lost the client only tries to reconnect: its close is
        bounded and its complaints about the lost connection are silenced."""
        import logging
        lost = self.lost()
        if lost:
            # distributed logs the reconnection being cancelled as an ERROR
            # with two tracebacks; the ClusterError has said what happened
            logging.disable(logging.CRITICAL)
        try:
            if self.client is not None:
                try:
                    self.client.close(timeout=5)
                except Exception:
                    pass
                self.client = None
            if self.local is not None:
                try:
                    self.local.close(timeout=10)
                except Exception:
                    pass
                self.local = None
        finally:
            if lost:
                logging.disable(logging.NOTSET)


def resolve_target(flag: Optional[str]) -> Optional[str]:
    """--cluster, else $SUBCDM_CLUSTER; None (or empty): the local process pool."""
    if flag is not None:
        return flag.strip() or None
    return os.environ.get(ENV, "").strip() or None
