"""What both engines do with each finished tick, and the run's result.

Like ARGoS's loop functions or Mesa's model: the engine only produces ticks;
this observer hashes and (optionally) writes the trace, feeds the decision
detectors, calls the extra observers (Rerun, coverage, benchmarks) and the
progress callback, and builds the result. The in-process engine calls it
directly; the emulator calls it with what arrives from the world over Zenoh.
"""
from __future__ import annotations

from subcdm.orchestrator.observing.detectors import RunMonitor
from subcdm.orchestrator.observing.results import build_result
from subcdm.orchestrator.observing.trace import TraceLog


class RunObserver:
    def __init__(self, cfg, trace_path=None, observers=(), progress=None):
        """``observers``: callables (tick, poses, telemetry, monitor); ``progress``:
        a callable (tick, monitor) called every 10 simulated seconds."""
        self.cfg = cfg
        self.trace = TraceLog(trace_path)
        self.monitor = RunMonitor(cfg)
        self.observers = list(observers)
        self.progress = progress
        self._every = 10 * cfg.tick_rate
        self.ticks = 0

    @property
    def events(self) -> list:
        """(tick, text) of the run so far: decisions, faults, the engine's own."""
        return self.monitor.events

    def observe(self, tick: int, poses, telemetry: list) -> bool:
        """One finished tick (poses at its start, every robot's telemetry);
        True once the run's decision is reached."""
        # the telemetry's columns, transposed once for the trace and the monitor
        columns = tuple(zip(*telemetry)) if telemetry else ((),) * 5
        self.trace.record(tick, poses, telemetry, columns)
        done = self.monitor.observe(tick, telemetry, columns)
        for obs in self.observers:
            obs(tick, poses, telemetry, self.monitor)
        self.ticks = tick + 1
        if self.progress and self.ticks % self._every == 0:
            self.progress(self.ticks, self.monitor)
        return done

    def result(self, *, engine: str, wall_time_s: float, status: str, extra=None) -> dict:
        self.trace.close()
        if self.trace.error:        # a full disk: the run is whole, its trace file is not
            extra = dict(extra or {}, trace_error=self.trace.error)
        return build_result(self.cfg, self.monitor, engine=engine, ticks=self.ticks,
                            wall_time_s=wall_time_s, trace_sha256=self.trace.hexdigest(),
                            status=status, extra=extra)
