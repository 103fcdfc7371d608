"""The emulator's orchestrator: the Zenoh router, world, range gate and one
OS process per robot; it supervises them and feeds the same run observer as
the in-process engine with the world's per-tick state.

Router: hosted by the range-gate process by default (``router = "gate"``),
which then sends each robot its input and takes its output without a hop
through another process, or embedded in this process (``router =
"orchestrator"``);
with ``connect`` an external router (zenohd, or subcdm.orchestrator.deployment.router).
"""
from __future__ import annotations

import os
import queue
import signal
import socket
import threading
import time
import uuid

import numpy as np

from subcdm.core.processes import set_on_signal
from subcdm.core import protocol as P
from subcdm.core.config import ConfigError
from subcdm.core.messages import Telemetry
from subcdm.core.zenoh_session import (AGENT_ZENOH_RUNTIME, RouterUnreachable, blocking_publisher,
                                open_router, open_session)
from subcdm.core.faults import is_down
from subcdm.core.run_plan import RunPlan
from subcdm.core.strategies import failure_message, import_root, safe_name
from subcdm.orchestrator.running.credentials import RunCredentials, child_env
from subcdm.orchestrator.running.fault_injection import FaultInjector
from subcdm.orchestrator.observing.run_observer import RunObserver
from subcdm.orchestrator.running.processes import ProcessGroup


class EmulatorError(RuntimeError):
    pass


class ConnectError(ConfigError):
    """``--connect``'s router gave this run no session by the start timeout
    (down, wrong address, refused credentials): bad input, nothing started."""


class RunIdInUse(EmulatorError):
    """Another orchestrator holds this run id on the router: refused before
    anything of this run was declared or started."""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def agent_env(base=None) -> dict:
    """The robot processes' environment: ``base`` (default ours) with the
    one-thread Zenoh runtime (core/zenoh_session.py)."""
    env = dict(os.environ if base is None else base)
    env.setdefault("ZENOH_RUNTIME", AGENT_ZENOH_RUNTIME)
    return env


def new_run_id(cfg) -> str:
    return f"{safe_name(cfg.strategy)}-s{cfg.seed}-{uuid.uuid4().hex[:8]}"


class Emulator:
    def __init__(self, cfg, connect=None, run_id=None, trace_path=None, progress=None,
                 observers=(), log_dir=None, spawn_agents=True, router=None, secure=True,
                 stop=None):
        """``progress(ticks, monitor)`` every 10 simulated s (as the in-process engine's);
        ``observers``: callables (tick, poses, telemetry, monitor).
        ``secure`` (the default): the embedded router authenticates every
        process with per-run credentials and enforces the run's ACL
        (orchestrator/running/credentials.py); False: anyone on the host may
        connect and publish anything. An external router (``connect``) has
        its own access control (deploy/zenoh/router.json5).
        ``stop``: a threading.Event that ends the run (interrupted) once set,
        e.g. by the caller's signal handlers; SIGINT/SIGTERM set it anyway
        while run() runs in the main thread."""
        self.cfg = cfg
        self.connect = connect
        self.router = "external" if connect else (router or cfg.emulator.router)
        self.run_id = run_id or new_run_id(cfg)
        self.secure = secure and self.router != "external"
        self.credentials = RunCredentials(self.run_id, cfg.robots) if self.secure else None
        # called once the run can no longer be refused (its router reached,
        # its run id claimed): `subcdm run` says its output name's rename then
        self.on_accepted = None
        self.observer = RunObserver(cfg, trace_path, observers, progress)
        self.monitor, self.trace = self.observer.monitor, self.observer.trace
        self.observers = self.observer.observers   # the same list: appending adds one
        self.procs = ProcessGroup(log_dir)
        self.spawn_agents = spawn_agents
        self.plan = RunPlan.of(cfg)
        self.schedule = self.plan.schedule
        self.down_schedule = self.plan.down
        self.injector = FaultInjector(self.schedule, self._signal_agent, self._respawn, self.event)
        self.states = queue.Queue()
        self.statuses = {}
        self.alive = {"world": set(), "gate": set(), "agent": set()}
        self._token_gone_at = {}     # robot -> when its liveliness token went
        self.lost = []             # robots the gate stopped expecting: {"id", "tick", "reason", "exit_code"}
        self._noticed = []         # events seen by Zenoh's threads, for the main loop
        self._plan_broken = None   # why the run no longer follows its plan (a missed return)
        self._late = frozenset()   # robots late in the last state seen
        self.stopping = False      # set once the run is over: agents leaving are not lost
        self.stop_time = None      # wall clock (time.time) when it was set
        self.agent_reports = {}    # robot id -> messages its process dropped (sent at stop)
        self.strategy_failure = None   # the first robot's report of a strategy error
        self.dropped = 0
        self.tick = -1
        self.endpoint = None
        self.lock = threading.Lock()
        self.stop_requested = stop if stop is not None else threading.Event()
        self.timings = {}

    # -- Zenoh side ------------------------------------------------------
    def _open(self):
        lease = self.plan.robot_lease_ms     # the router's as the robots' (core/run_plan.py)
        # Connecting is bounded by the start timeout and opened off the main
        # thread, so a signal ends the wait (open_session's ``stop``)
        limit = self.cfg.emulator.start_timeout_s
        if self.router == "external":
            self.endpoint = self.connect
            # its Zenoh user on a shared router: $SUBCDM_USER, else "orchestrator"
            # (deploy/README.md); the password from $SUBCDM_CREDENTIALS / $SUBCDM_PASSWORD
            try:
                self.session = open_session(mode="client", connect=[self.connect],
                                            lease_ms=lease, connect_timeout=limit,
                                            user=os.environ.get("SUBCDM_USER") or "orchestrator",
                                            stop=self.stop_requested)
            except RouterUnreachable as exc:
                raise ConnectError(f"--connect {self.connect}: {exc}") from None
        elif self.router == "gate":
            # the gate process is spawned first and listens; we are its client
            pw = self.credentials.password("orchestrator") if self.secure else None
            try:
                self.session = open_session(mode="client", connect=[self.endpoint],
                                            lease_ms=lease, connect_timeout=limit,
                                            user="orchestrator" if pw else None, password=pw,
                                            stop=self.stop_requested, check=self._check_children)
            except RouterUnreachable as exc:
                raise EmulatorError(f"the range gate's router: {exc}") from None
        else:
            self.endpoint = f"tcp/127.0.0.1:{free_port()}"
            c = self.credentials
            self.session = open_router([self.endpoint], lease,
                                       c.dictionary if c else None,
                                       c.access_control() if c else None)
        if self.credentials is not None:
            # the router (here, or the gate's: our session is open, so it is
            # up) read its dictionary and config when it opened: remove them
            # now, so a kill -9 of this process later leaves no password file
            self.credentials.remove()
        run = self.run_id
        s = self.session
        self.token = self._claim_run_id(s)
        self.config_payload = P.encode("config", run, 0, **self.plan.to_message())
        self.ctl_pub = blocking_publisher(s, P.key(run, "ctl"))
        self.event_pub = blocking_publisher(s, P.key(run, "event"))
        self.handles = [
            s.declare_queryable(P.key(run, "config"), self._on_config_query),
            s.declare_subscriber(P.key(run, "world/state"), self._on_state),
            s.declare_subscriber(P.key(run, "world/status"), self._on_status),
            s.declare_subscriber(P.key(run, "gate/status"), self._on_status),
            s.declare_subscriber(P.robot_key(run, "*", "status"), self._on_agent_status),
            s.liveliness().declare_subscriber(P.key(run, "alive/*/*"), self._on_alive,
                                              history=True),
        ]

    def _claim_run_id(self, s):
        """Hold this run id on the router, or raise RunIdInUse naming it.

        The claim is this orchestrator's liveliness token
        ``alive/orchestrator/<nonce>``, declared first; then every
        orchestrator token of the run is asked for (liveliness get, answered by
        the router). Anyone else's there: refused. Two starting at once are
        settled by the router's order: each declares before it asks, so the
        one whose question reaches the router last sees the other's token
        (both may see each other: both are refused, neither mixes). A router of
        our own (embedded) is new per run, so only an external one is asked."""
        nonce = uuid.uuid4().hex[:16]
        token = s.liveliness().declare_token(P.alive_key(self.run_id, "orchestrator", nonce))
        if self.router != "external":
            return token
        t0 = time.perf_counter()
        others = set()
        for reply in s.liveliness().get(P.alive_key(self.run_id, "orchestrator", "*"),
                                        timeout=5.0):
            if reply.ok is not None:
                ident = str(reply.ok.key_expr).rsplit("/", 1)[-1]
                if ident != nonce:
                    others.add(ident)
        self.timings["run_id_claim_s"] = round(time.perf_counter() - t0, 4)
        if others:
            token.undeclare()
            raise RunIdInUse(f"run id {self.run_id!r} is in use on the router at "
                             f"{self.endpoint} (another orchestrator holds it); "
                             f"choose another --run-id")
        return token

    def _on_config_query(self, query):
        query.reply(query.key_expr, self.config_payload)

    def _drop(self, why: str):
        self.dropped += 1

    def _on_state(self, sample):
        msg = P.receive(sample, "state", self.run_id, self._drop,
                        lambda m: P.check_state(m, self.cfg.robots))
        if msg is not None:
            self.states.put(msg)

    def _on_status(self, sample):
        msg = P.receive(sample, "status", self.run_id, self._drop)
        if msg is None:
            return
        if msg["status"] == "lost":
            self._on_gate_lost(msg)
            return
        with self.lock:
            self.statuses[msg["kind"]] = msg

    def _on_gate_lost(self, msg):
        """The gate (the one authority on who a tick expects, world/gate_node.py
        Membership) no longer expects a robot, out of the fault schedule: a
        lost robot, with the gate's reason. One that missed a scheduled
        return (a respawn that never reached the router) means the run no
        longer follows its plan: the main loop ends it as failed."""
        rid, tick = msg.get("id"), msg.get("tick")
        if (msg["kind"] != "gate" or type(rid) is not int or not 0 <= rid < self.cfg.robots
                or type(tick) is not int or not isinstance(msg.get("reason"), str)):
            self._drop("a malformed lost report")
            return
        with self.lock:
            if self.stopping:
                return
            # seen_at: when this process saw the robot's token go, if it did.
            # The gate's report is sent between its ticks, so it can come
            # seconds later (measured once under load: 6.0 s against the
            # lease's 1.0 s for 1 of 5 robots of a cut host)
            seen = self._token_gone_at.get(rid, time.time())
            item = {"id": rid, "tick": max(tick, 0), "seen_at": seen,
                    "reason": msg["reason"]}
            back = [life for r, life in self.plan.respawn_at.get(tick, ()) if r == rid]
            if msg.get("returning") is True:
                what = f"respawned (life {back[0]})" if back else "resumed"
                item["reason"] = f"{what}, {msg['reason']}"
                if self._plan_broken is None:
                    self._plan_broken = f"robot {rid} did not rejoin: {item['reason']}"
            self.lost.append(item)
            # an event of the run, logged by the main loop in tick order
            self._noticed.append(f"robot {rid} lost ({item['reason']})")

    def _on_agent_status(self, sample):
        """A robot process's report: at the end, how many messages it dropped;
        at once, its strategy's error (status "failed", the tick, the error),
        which ends the run (``_check_strategy``)."""
        def robots_report(msg):
            rid = P.robot_id_of(sample.key_expr)
            if (msg["kind"] != "agent" or msg.get("id") != rid
                    or type(msg.get("dropped")) is not int or not 0 <= rid < self.cfg.robots
                    or (msg["status"] == "failed" and type(msg.get("error")) is not str)):
                raise P.ProtocolError("not a robot's report")
            return rid, msg
        report = P.receive(sample, "status", self.run_id, self._drop, robots_report)
        if report is not None:
            rid, msg = report
            with self.lock:
                self.agent_reports[rid] = msg["dropped"]
                if msg["status"] == "failed" and self.strategy_failure is None:
                    self.strategy_failure = (rid, msg["tick"], msg["error"][:500])

    def _check_strategy(self):
        """EmulatorError naming the strategy, robot, tick and error once a robot reported one."""
        failure = self.strategy_failure
        if failure is not None:
            rid, tick, error = failure
            text = failure_message(self.cfg.strategy, rid, tick, error)
            self.monitor.events.append((max(tick, 0), text))
            raise EmulatorError(text)

    def _on_alive(self, sample):
        parts = str(sample.key_expr).split("/")
        if len(parts) < 4 or parts[-2] not in self.alive:
            return
        kind, ident = parts[-2], parts[-1]
        # only the run's own processes count: robots 0..n-1, one world, one gate
        valid = ({str(r) for r in range(self.cfg.robots)} if kind == "agent" else {"0"})
        if ident not in valid:
            return
        with self.lock:
            # who is lost is the gate's to say (_on_gate_lost): here only who is
            # alive, and when a robot's token went (the loss's seen_at)
            if sample.kind == sample.kind.DELETE:
                self.alive[kind].discard(ident)
                if kind == "agent":
                    self._token_gone_at[int(ident)] = time.time()
            else:
                self.alive[kind].add(ident)
                if kind == "agent":
                    self._token_gone_at.pop(int(ident), None)

    def event(self, tick: int, text: str):
        self.monitor.events.append((tick, text))
        self.event_pub.put(P.encode("event", self.run_id, max(tick, 0), text=text))

    # -- processes -------------------------------------------------------
    def child_env(self, user) -> dict:
        """A child's environment (orchestrator/running/credentials.py child_env);
        a ``module:Class`` strategy's import root on its PYTHONPATH, so the
        world, gate and robot processes load the plugin this process loaded.
        The run's own processes wait for its config as long as the run waits
        for them (emulator.start_timeout_s; $SUBCDM_CONFIG_TIMEOUT_S wins): with
        1000 robots starting on 2 cores the answer took more than the 30 s
        default, and a robot that gave up failed the run."""
        env = child_env(self.credentials, self.router == "external", user)
        root = import_root(self.cfg.strategy)
        paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
        if root and root not in paths:
            env["PYTHONPATH"] = os.pathsep.join([root] + paths)
        env.setdefault("SUBCDM_CONFIG_TIMEOUT_S", f"{self.cfg.emulator.start_timeout_s:g}")
        return env

    def _spawn_router_gate(self):
        """router = "gate": the gate process hosts the router, so it starts
        before this process opens its session (and the rest connect to it)."""
        self._t_spawn = time.perf_counter()
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        lease = self.plan.robot_lease_ms
        args = ["--mode", "router", "--run", self.run_id, "--lease-ms", str(lease)]
        if self.credentials is not None:
            args += ["--config", self.credentials.router_config_file(self.endpoint, lease)]
        else:
            args += ["--listen", self.endpoint]
        self.procs.spawn("gate", "subcdm.world.gate_node", args, env=self.child_env("gate"))

    def _spawn(self):
        if self.router != "gate":
            self._t_spawn = time.perf_counter()
        common = ["--connect", self.endpoint, "--run", self.run_id,
                  "--lease-ms", str(self.plan.lease_ms)]
        self.procs.spawn("world", "subcdm.world", common, env=self.child_env("world"))
        if self.router != "gate":
            self.procs.spawn("gate", "subcdm.world.gate_node", common, env=self.child_env("gate"))
        if self.spawn_agents:
            for rid in range(self.cfg.robots):
                self._check_stop()
                self._spawn_agent(rid)

    def _check_stop(self):
        """A signal during start-up ends it now (run() makes it 'interrupted')."""
        if self.stop_requested.is_set():
            raise KeyboardInterrupt

    def _spawn_agent(self, rid: int, life: int = 0):
        args = ["--connect", self.endpoint, "--run", self.run_id,
                "--lease-ms", str(self.plan.robot_lease_ms), "--id", str(rid)]
        if life:
            args += ["--life", str(life)]
        own = {"SUBCDM_PASSWORD": self.credentials.password(f"robot-{rid}")} \
            if self.credentials is not None else None
        self.procs.spawn_robot(f"agent/{rid}", args, env=agent_env(self.child_env(None)),
                               tag=("--run", self.run_id), child_env=own)

    def _signal_agent(self, rid: int, sig):
        if self.spawn_agents:
            self.procs.signal(f"agent/{rid}", sig)

    def _respawn(self, rid: int, life: int):
        if self.spawn_agents:
            old = self.procs.procs.get(f"agent/{rid}")
            if old is not None:
                try:
                    old.wait(2.0)
                except Exception:
                    pass
            self._wait_token_gone(rid)
            self._spawn_agent(rid, life)

    def _wait_token_gone(self, rid: int):
        """Until the router has dropped the killed process's liveliness token
        (we see its DELETE), at most deadline_s: a respawn's token declared
        before that is one token for both lives to the router, and the gate
        would see neither the old life leave nor the new one come."""
        end = time.monotonic() + self.cfg.emulator.deadline_s
        while time.monotonic() < end:
            with self.lock:
                if str(rid) not in self.alive["agent"]:
                    return
            time.sleep(0.002)

    def agent_pid(self, rid: int) -> int:
        return self.procs.pid(f"agent/{rid}")

    def _check_children(self):
        for name, code in self.procs.exited():
            if name in ("world", "gate"):
                st = self.statuses.get(name, {})
                if st.get("status") == "finished":
                    continue
                raise EmulatorError(f"the {name} process exited with code {code} "
                                    f"(see its log with --log-dir)")
            rid = int(name.split("/")[1])
            with self.lock:
                for item in self.lost:
                    if item["id"] == rid and "exit_code" not in item:
                        item["exit_code"] = code

    def _wait_ready(self):
        t0 = time.monotonic()
        limit = self.cfg.emulator.start_timeout_s
        n = self.cfg.robots
        while True:
            self._check_strategy()
            self._check_children()
            if self.spawn_agents:
                dead = sorted((int(name.split("/")[1]), code) for name, code in self.procs.exited()
                              if name.startswith("agent/"))
                if dead:   # nothing would bring it back: fail now, do not wait out the limit
                    raise EmulatorError(
                        f"{len(dead)} robot process(es) exited during start-up, e.g. robot "
                        f"{dead[0][0]} with code {dead[0][1]} (see its log with --log-dir)")
            with self.lock:
                ready = ("world" in self.statuses and "gate" in self.statuses
                         and len(self.alive["agent"]) >= n)
                agents = len(self.alive["agent"])
            if ready:
                self.timings["startup_s"] = round(time.monotonic() - t0, 3)
                return
            if self.stop_requested.is_set():
                raise KeyboardInterrupt
            if time.monotonic() - t0 > limit:
                raise EmulatorError(f"start-up timed out after {limit} s: world "
                                    f"{'ready' if 'world' in self.statuses else 'not ready'}, gate "
                                    f"{'ready' if 'gate' in self.statuses else 'not ready'}, "
                                    f"{agents}/{n} robots alive")
            time.sleep(0.02)

    # -- the run ---------------------------------------------------------
    def run(self) -> dict:
        status, error = "complete", None
        wall0 = time.perf_counter()
        old = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                old[sig] = signal.signal(sig, set_on_signal(self.stop_requested))
        refused = None
        try:
            self._start()
            status, ticks = self._ticks()
            self._stop(ticks)
            if status == "interrupted":
                # a robot's error whose report was on its way when the stop
                # came (it arrives during _stop): the run failed there, say so
                self._check_strategy()
            if status == "complete":
                self._check_crashes_seen(ticks)
        except KeyboardInterrupt:
            status = "interrupted"
        except RunIdInUse as exc:
            refused = exc
        except EmulatorError as exc:
            status, error = "failed", str(exc)
        except ConfigError:
            # nothing ran (no router to run on): no result, the caller's one-line error
            self.trace.close()
            raise
        finally:
            self._stopping()
            self.procs.stop_all()
            for sig, h in old.items():
                signal.signal(sig, h)
            try:
                self._check_children()
            except EmulatorError:
                pass
            self._close()
        if refused is not None:
            self.trace.close()
            raise refused           # before anything started: no result to keep
        return self.observer.result(engine="emulator", wall_time_s=time.perf_counter() - wall0,
                                    status=status, extra=self._extra(error))

    def _start(self):
        """Every process up and ready, the faults due before the first tick, ctl start."""
        if self.router == "gate":
            self._spawn_router_gate()
        self._open()
        if self.on_accepted is not None:   # the router reached, the run id ours
            self.on_accepted()
        self._spawn()
        self._wait_ready()
        self.injector.on_tick(-1)       # faults due before the first tick
        self.ctl_pub.put(P.encode("ctl", self.run_id, 0, op="start"))
        self.event(0, "run started")

    def _ticks(self):
        """Observe the world's states in tick order until the decision, the
        last tick or a stop; (status, ticks observed). EmulatorError when a
        process is gone or the run stalls."""
        cfg = self.cfg
        t_start = time.perf_counter()
        self.timings["first_tick_s"] = None
        stall = self.plan.stall_s
        last_seen = time.monotonic()
        next_tick = ticks = 0
        while next_tick < cfg.max_ticks:
            if self.stop_requested.is_set():
                return "interrupted", ticks
            self._check_strategy()
            try:
                msg = self.states.get(timeout=0.1)
            except queue.Empty:
                self._check_children()
                with self.lock:
                    world_gone = not self.alive["world"] or not self.alive["gate"]
                if world_gone and time.monotonic() - last_seen > 2.0:
                    raise EmulatorError(self._why_world_gone())
                if time.monotonic() - last_seen > stall:
                    raise EmulatorError(f"no tick for {stall:.0f} s: the run stalled")
                continue
            last_seen = time.monotonic()
            tick = msg["tick"]
            if tick != next_tick:          # the world sends each tick once, in order
                self.dropped += 1
                continue
            if self.timings["first_tick_s"] is None:
                now = time.perf_counter()
                self.timings["first_tick_s"] = round(now - t_start, 3)
                # the whole start: spawning every process .. the first tick's state
                self.timings["spawn_to_first_tick_s"] = round(now - self._t_spawn, 3)
            self._observe(msg)
            next_tick = ticks = tick + 1
            if self._plan_broken is not None:
                # a robot the plan has back (a respawn) is missing: every tick
                # from here would differ from the plan's, and say "complete"
                with self.lock:
                    noticed, self._noticed = self._noticed, []
                for text in noticed:
                    self.event(tick, text)
                raise EmulatorError(self._plan_broken)
            if self.monitor.done:
                self.event(tick, "decision reached")
                break
        return "complete", ticks

    def _why_world_gone(self) -> str:
        """World or gate liveliness gone: name the router if it is our link
        to the router that ended (an external zenohd killed), not them."""
        try:
            routers = list(self.session.info.routers_zid())
        except Exception:
            routers = None
        if routers == [] and self.router != "orchestrator":
            where = ("the range-gate process, which hosts it" if self.router == "gate"
                     else "an external router")
            return (f"lost the Zenoh router at {self.endpoint} ({where}): this process's "
                    f"link to it ended")
        with self.lock:
            gone = [k for k in ("world", "gate") if not self.alive[k]]
        return f"lost the {' and '.join(gone) or 'world or gate'} process (liveliness)"

    def _stop(self, ticks: int):
        """ctl stop, and a second for every process's final report."""
        self._stopping()
        self.ctl_pub.put(P.encode("ctl", self.run_id, ticks, op="stop"))
        end = time.monotonic() + 1.0
        while time.monotonic() < end and not self._all_reported():
            time.sleep(0.02)

    def _check_crashes_seen(self, ticks: int):
        """Every crash the plan made before a respawn the run reached must have
        been seen by the gate (its process's liveliness ended): one it never
        saw leave cannot be told from its respawn, and the run's robots are
        not accounted for. Measured (issue 26): with 8,300 idle connections
        on the router the gate saw none of the 5 kills and the run ended
        "complete" with another trace. EmulatorError naming the robots."""
        gate = self.statuses.get("gate", {})
        if gate.get("status") != "finished" or not isinstance(gate.get("lost"), list):
            return       # no final report to check against (the gate's absence fails elsewhere)
        seen = {}
        for item in gate["lost"]:
            if isinstance(item, dict) and type(item.get("id")) is int:
                seen.setdefault(item["id"], []).append(item.get("tick", -1))
        unseen = sorted(rid for rid, c, back in self.plan.crashes
                        if back is not None and back < ticks
                        and not any(isinstance(t, int) and c - 1 <= t <= back
                                    for t in seen.get(rid, ())))
        if unseen:
            raise EmulatorError(
                f"the gate never saw {len(unseen)} crashed robot process(es) leave "
                f"(robots {', '.join(map(str, unseen))}): their respawns cannot be told from "
                f"them, so the run's robots are not accounted for (is the router overloaded?)")

    def _extra(self, error) -> dict:
        """The emulator's own keys of the result."""
        cfg = self.cfg
        world_st = self.statuses.get("world", {})
        gate_st = self.statuses.get("gate", {})
        extra = {
            "run_id": self.run_id, "clock": cfg.emulator.clock, "router": self.endpoint,
            # an external router's own config decides (deploy/zenoh/router.json5)
            "security": {"authentication": self.secure if self.router != "external" else None,
                         "access_control": self.secure if self.router != "external" else None,
                         "router": self.router},
            "lost_robots": self.lost,
            "dropped_messages": {"world": world_st.get("dropped"), "gate": gate_st.get("dropped"),
                                 "orchestrator": self.dropped,
                                 "agents": sum(self.agent_reports.values()),
                                 "agents_by_robot": {str(r): n for r, n in
                                                     sorted(self.agent_reports.items()) if n},
                                 "agents_reporting": len(self.agent_reports)},
            "late_robot_ticks": {"world": world_st.get("late"), "gate": gate_st.get("late")},
            # the gate supervises the robots (liveliness, deadlines), the world does not
            "lost_seen_by": {"gate": self._lost_in_run(gate_st)},
            "timings": self.timings,
        }
        if error:
            extra["error"] = error
        return extra

    def _stopping(self):
        with self.lock:
            if not self.stopping:
                self.stopping, self.stop_time = True, time.time()

    def _lost_in_run(self, status):
        """The robots a world or gate saw leave before the run ended: robots
        leave by themselves once told to stop, and that is no loss (the
        stop's announcement may reach a process after their departure)."""
        lost = status.get("lost")
        if lost is None or self.stop_time is None:
            return lost
        return [item for item in lost if item.get("time", 0) < self.stop_time]

    def _all_reported(self) -> bool:
        """World and gate finished and every live robot sent its report."""
        with self.lock:
            alive = {int(r) for r in self.alive["agent"]}
            return (all(self.statuses.get(k, {}).get("status") == "finished"
                        for k in ("world", "gate"))
                    and alive <= set(self.agent_reports))

    def _observe(self, msg):
        n = self.cfg.robots
        poses = np.array(msg["poses"], dtype=np.float64).reshape(n, 3)
        telemetry = [Telemetry(*t) for t in msg["tel"]]
        tick = msg["tick"]
        with self.lock:
            self.tick = tick
            noticed, self._noticed = self._noticed, []
        # faults from outside the schedule, as the transport shows them: late
        # (no output by the deadline: frozen, overloaded), then lost (link gone)
        late = frozenset(msg["late"])
        for rid in sorted(late - self._late):
            self.event(tick, f"robot {rid} late (no output by the deadline)")
        self._late = late
        for text in noticed:
            self.event(tick, text)
        self.injector.on_tick(tick)     # faults due now, before the observers log the tick
        if tick + 1 in self.plan.return_ticks:
            # the gate starts a return tick only once the faults before it are
            # delivered: our ticks may trail the gate's by many (world/gate_node.py)
            self.ctl_pub.put(P.encode("ctl", self.run_id, tick, op="faults"))
        before = len(self.monitor.events)
        self.observer.observe(tick, poses, telemetry)
        for t, text in self.monitor.events[before:]:
            self.event_pub.put(P.encode("event", self.run_id, t, text=text))

    def _close(self):
        try:
            self.token.undeclare()
            for h in self.handles:
                h.undeclare()
        except Exception:
            pass
        try:
            self.session.close()
        except Exception:
            pass
        if self.credentials is not None:
            self.credentials.remove()
