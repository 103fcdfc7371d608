"""Rerun recordings of a run, for both engines: what is drawn, and how.

(Where it goes - a file, a viewer, the web - is rerun_sinks.py; the CLI's
recording flags as values, rerun_log.py.)

The recorder is an engine *observer* (``fn(tick, poses, telemetry, monitor)``),
the same hook in the in-process engine and in the emulator, where it is fed
from the world's per-tick state received over Zenoh and the orchestrator's
events. It only reads what it is given: it draws no random number and writes
nothing back, so a run's trace is the same with and without it (tested).

What a recording holds (entity paths), on a ``tick`` and a ``sim_time``
timeline:

- ``arena/floor``   the tiles, one image pixel per tile, scaled to metres;
- ``arena/robots``  every robot as a 2-D point of its real radius, coloured by
  opinion (blue = black, amber = white; grey = down);
- ``arena/robots/role``  a dot in each robot's centre coloured by its role
  (green decision-making, cyan relay, grey idle, red (larger) leader, black
  down); the role names are in an annotation context (hover a dot);
- ``arena/links``   optional: a line between every two robots within the radio
  range (1 m), ``links=True``;
- ``plots/...``     time series: DM robots, white share among DM robots and
  among all robots, s (leader-based: the leader's s; distributed: mean, min
  and max s_i and the number of robots at each s_i), mean alpha, robots down;
- ``events``        a text log: the monitor's events (decisions, faults, the
  emulator's run events) and what the telemetry shows changing (leader
  elected, s increments, robots going down and coming back).

The arena view uses the viewer's image convention, y pointing down, so the
recorder logs ``(x, size - y)``: the picture is the arena seen from above with
y up, as in the paper's figures.

Efficiency: a tick only copies its values into arrays allocated once (a few
microseconds, and no Python object left behind for the collector); every
``batch_ticks`` ticks (500, 50 simulated seconds) the buffers go out as
columns (``send_columns``), about ten calls for the whole batch, so the
per-call cost of the SDK is spread over many ticks; colours are packed uint32.
With a live viewer (``--spawn``, ``--rerun-connect``, ``--serve-web``) a batch
also goes out after 0.25 s of wall time, so the view keeps up. ``benchmarks/bench_recording.py`` measures the cost against the
same run without recording.

Determinism: the recording id is derived from the run's config (and the
engine), the batches of a recording to a file are cut by tick count, every
static entity is logged in one call, and nothing from the wall clock is
logged (no default recording properties), so two runs with the same config
and seed give recordings that ``rerun rrd compare`` finds equal. (With a live
viewer attached the batches follow the wall clock too; the data are the same
but the chunks may differ.)
"""
from __future__ import annotations

import hashlib
import json
import sys
import time

import numpy as np

from subcdm.core import strategies
from subcdm.core.params import (DM_ROLES, ROLE_DM, ROLE_DOWN, ROLE_IDLE, ROLE_LEADER, ROLE_NAMES,
                          ROLE_RELAY)
from subcdm.core.run_plan import floor_plan
from subcdm.world.floor import Floor

APP_ID = "subcdm"


def rgba32(r: int, g: int, b: int, a: int = 255) -> int:
    """A packed 0xRRGGBBAA colour: the SDK takes uint32 colours as they are
    (an (n, 4) uint8 array goes through a conversion 15x slower, measured)."""
    return (r << 24) | (g << 16) | (b << 8) | a


# opinion 0 (black) / 1 (white); a robot that is down is drawn grey
OPINION_COLOURS = np.array([rgba32(40, 100, 235), rgba32(255, 176, 0)], dtype=np.uint32)
DOWN_COLOUR = np.uint32(rgba32(120, 120, 120))
ROLE_COLOURS = {ROLE_IDLE: (160, 160, 160), ROLE_DM: (0, 200, 60), ROLE_RELAY: (0, 215, 235),
                ROLE_LEADER: (235, 0, 0), ROLE_DOWN: (0, 0, 0)}
ROLE_DOT = {ROLE_IDLE: 0.025, ROLE_DM: 0.035, ROLE_RELAY: 0.035, ROLE_LEADER: 0.055,
            ROLE_DOWN: 0.045}   # m, the body's radius is 0.085 m
FLOOR_GREY = (35, 215)          # black / white tiles: dimmed a little for the dots' contrast


def recording_id(cfg, engine: str) -> str:
    """A stable id from the whole config and the engine: the same run gives
    the same recording id (and so recordings that compare equal)."""
    from subcdm.core.config import to_dict
    text = json.dumps({"config": to_dict(cfg), "engine": engine}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def floor_of(cfg) -> Floor:
    """The run's floor: the run plan's (core/run_plan.floor_plan), as the world's."""
    return Floor.of_plan(floor_plan(cfg.arena, cfg.black, cfg.seed))


ROLE_DOT_LUT = np.array([ROLE_DOT[k] for k in range(len(ROLE_NAMES))], dtype=np.float32)
IS_DM = np.isin(np.arange(len(ROLE_NAMES)), DM_ROLES)


def layers_of(cfg):
    """The strategy's RERUN_LAYERS (core/strategies.py) and its params (the
    "s-distribution" layer reads their s_max)."""
    layers = frozenset(strategies.hook(cfg.strategy, "RERUN_LAYERS", ()))
    own = strategies.run_params(cfg)
    if "s-distribution" in layers and not isinstance(getattr(own, "s_max", None), int):
        raise ValueError(f"strategy {cfg.strategy!r}: the Rerun layer 's-distribution' needs "
                         f"an int s_max in its Params")
    return layers, own


def blueprint(cfg):
    """Arena (and the event log under it) beside the plots."""
    import rerun.blueprint as rrb
    size = cfg.arena.size
    whole = rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                          end=rrb.TimeRangeBoundary.infinite())

    def plot(origin, name, **kw):
        # the whole run on the x axis
        kw.setdefault("plot_legend", rrb.Corner2D.LeftTop)
        return rrb.TimeSeriesView(origin=origin, name=name,
                                  axis_x=rrb.TimeAxis(view_range=whole), **kw)

    def y(top):   # fixed ranges with a margin: a line at its maximum stays visible
        return rrb.ScalarAxis(range=(0.0, top * 1.06))

    n = cfg.robots
    plots = [plot("plots/dm_robots", "DM robots", axis_y=y(n)),
             plot("plots/white_share", "white opinion share", axis_y=y(1.0),
                  plot_legend=rrb.Corner2D.LeftBottom),
             plot("plots/robots_down", "robots down")]
    layers, own = layers_of(cfg)
    at = 2
    if "leader-s" in layers:
        plots.insert(at, plot("plots/s", "s (leader)"))
        at += 1
    if "s-distribution" in layers:
        plots.insert(at, plot("plots/s", "s_i: mean, min, max", axis_y=y(own.s_max),
                              plot_legend=rrb.Corner2D.LeftBottom))
        plots.insert(at + 1, plot("plots/s_distribution", "robots at each s_i", axis_y=y(n),
                                  plot_legend=rrb.Corner2D.RightTop))
        at += 2
    if "alpha" in layers:
        plots.insert(at, plot("plots/alpha", "mean alpha", axis_y=y(1.0),
                              plot_legend=rrb.Corner2D.LeftBottom))
    arena = rrb.Spatial2DView(origin="arena", name=f"arena {size:g} x {size:g} m",
                              visual_bounds=rrb.VisualBounds2D(x_range=(-0.1, size + 0.1),
                                                               y_range=(-0.1, size + 0.1)))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(arena, rrb.TextLogView(
                origin="events", name="events",
                columns=rrb.TextLogColumns(text_log_columns=[
                    rrb.components.TextLogColumn("LogLevel"), rrb.components.TextLogColumn("Body"),
                    rrb.components.TextLogColumn("EntityPath", visible=False)])),
                         row_shares=[3, 1]),
            rrb.Vertical(*plots),
            column_shares=[1, 1]),
        # the side panels folded away; the time panel on simulated time,
        # following the newest data (a live run's present, a file's end)
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="sim_time", play_state="following"))


class RerunLogger:
    """Engine observer that logs a run to a ``rerun.RecordingStream``."""

    def __init__(self, cfg, rec, *, links: bool = False, batch_ticks: int = 500,
                 live_flush_s: float | None = None):
        self.cfg = cfg
        self.rec = rec
        self.links = links
        self.batch_ticks = max(1, int(batch_ticks))
        # with a viewer watching live, a batch also goes out once it is this
        # old on the wall clock (then the chunks depend on timing)
        self.live_flush_s = live_flush_s
        self._last_flush = time.monotonic()
        self.size = cfg.arena.size
        self.rate = cfg.tick_rate
        self.n = cfg.robots
        self.layers, own = layers_of(cfg)
        self.s_max = own.s_max if "s-distribution" in self.layers else 0
        self.alpha = "alpha" in self.layers
        self.monitor = None
        self.events_seen = 0
        self.prev_roles = None
        self.prev_s = None
        self.prev_leader = None
        self.closed = False
        # before_send(robot-ticks) -> False stops the recording there (the
        # recording file's disk is nearly full: rerun_sinks.SpaceGuard)
        self.before_send = None
        self.stopped_at = None      # the first tick not recorded, once stopped
        self.sent_to = -1           # the last tick sent
        self._reset()
        self._static()

    # -- static content ----------------------------------------------------
    def _static(self):
        import rerun as rr
        rec, cfg = self.rec, self.cfg
        floor = floor_of(cfg)
        img = np.where(floor.black.T[::-1], FLOOR_GREY[0], FLOOR_GREY[1]).astype(np.uint8)
        # one pixel per tile, scaled to metres; row 0 is the far (max y) edge,
        # drawn at the top. One log call per entity: each static entity is
        # then one row, one chunk, whatever the batcher's timing (so two
        # recordings compare equal)
        rec.log("arena/floor", rr.Transform3D(scale=floor.tile),
                rr.Image(img, color_model="L", draw_order=-10.0, magnification_filter="Nearest"),
                static=True)
        s = self.size
        rec.log("arena/walls", rr.LineStrips2D([[(0, 0), (s, 0), (s, s), (0, s), (0, 0)]],
                                               colors=[(90, 90, 90)], radii=0.02,
                                               draw_order=-5.0), static=True)
        # static: only the components that never change (static data of a
        # component hides its temporal data, so positions etc. are per tick)
        rec.log("arena/robots", rr.Points2D.from_fields(
            radii=np.full(self.n, cfg.body.diameter / 2, dtype=np.float32),
            labels=[f"robot {i}" for i in range(self.n)], show_labels=False,
            draw_order=10.0), static=True)
        rec.log("arena/robots/role", rr.AnnotationContext(
            [rr.ClassDescription(info=rr.AnnotationInfo(id=k, label=name,
                                                         color=ROLE_COLOURS[k]))
             for k, name in enumerate(ROLE_NAMES)]),
            rr.Points2D.from_fields(draw_order=11.0, show_labels=False), static=True)
        if self.links:
            rec.log("arena/links", rr.LineStrips2D.from_fields(
                colors=[(255, 40, 200, 150)], radii=0.008, draw_order=5.0), static=True)
        series = {
            "plots/dm_robots": ("DM robots", (0, 160, 60)),
            "plots/white_share/dm": ("white share among DM robots", (255, 150, 0)),
            "plots/white_share/all": ("white share among all robots", (120, 120, 255)),
            "plots/robots_down": ("robots down", (90, 90, 90)),
        }
        if "leader-s" in self.layers:
            series["plots/s"] = ("s (leader)", (235, 0, 0))
        if "s-distribution" in self.layers:
            rec.log("plots/s", rr.SeriesLines(names=["mean s_i", "min s_i", "max s_i"],
                                              colors=[(235, 0, 0), (250, 150, 150), (140, 0, 0)]),
                    static=True)
        if self.alpha:
            series["plots/alpha"] = ("mean alpha", (0, 120, 200))
        if "s-distribution" in self.layers:
            k = self.s_max
            cmap = [(int(40 + 200 * i / max(1, k - 1)), int(180 - 150 * i / max(1, k - 1)),
                     int(220 - 180 * i / max(1, k - 1))) for i in range(k)]
            rec.log("plots/s_distribution", rr.SeriesLines(
                names=[f"s_i={i + 1}" for i in range(k)], colors=cmap), static=True)
        for path, (name, colour) in series.items():
            rec.log(path, rr.SeriesLines(names=name, colors=[colour]), static=True)
        rec.log("run", rr.TextDocument(self._describe(), media_type="text/markdown"), static=True)
        try:
            rec.flush(timeout_sec=5.0)
        except RuntimeError as exc:   # a live viewer not reachable (yet): not fatal
            print(f"rerun: {exc}", file=sys.stderr)

    def _describe(self) -> str:
        cfg = self.cfg
        return (f"# SubCDM run\n\nstrategy **{cfg.strategy}**, black fraction {cfg.black}, "
                f"{cfg.robots} robots, seed {cfg.seed}, profile {cfg.profile}, "
                f"max time {cfg.max_time:g} s\n\n"
                "robots: blue = opinion black, amber = opinion white, grey = down; "
                "centre dot: green decision-making, cyan relay, grey idle, red leader, "
                "black down\n")

    # -- per tick ----------------------------------------------------------
    def _reset(self):
        """Empty the batch. The per-tick values go into arrays allocated once
        (rows 0..k-1): a tick then leaves no Python object behind, which
        matters more than it seems. Buffered tuples survive into the
        collector's oldest generation and trigger full collections, each
        walking every object of the process (rerun and pyarrow bring many);
        that slowed the engine itself by ~15 % (measured)."""
        if not hasattr(self, "a_ticks"):
            b, n = self.batch_ticks, self.n
            self.a_ticks = np.empty(b, dtype=np.int64)
            self.a_xy = np.empty((b, n, 2), dtype=np.float32)
            self.a_ops = np.empty((b, n), dtype=np.int8)
            self.a_roles = np.empty((b, n), dtype=np.int8)
            self.a_s = np.empty((b, n), dtype=np.int32)
            self.a_alpha = np.empty((b, n), dtype=np.float64) if self.alpha else None
        self.k = 0
        self.b_events, self.b_links = [], []

    def __call__(self, tick, poses, telemetry, monitor):
        """One tick: copy it into the batch arrays (sent per batch)."""
        self.monitor = monitor
        if self.stopped_at is not None:
            return
        i = self.k
        self.a_ticks[i] = tick
        self.a_xy[i] = poses[:, :2]
        # the tick's telemetry as columns: one C-level transposition (as the
        # monitor does), each column copied straight into its row
        cols = tuple(zip(*telemetry))
        self.a_ops[i] = cols[0]
        self.a_roles[i] = cols[1]
        self.a_s[i] = cols[2]
        if self.alpha:
            self.a_alpha[i] = cols[3]         # None (no alpha) -> nan
        self.k = i + 1
        if self.links:
            from subcdm.world.spatial import pairs_within
            a, b, _ = pairs_within(poses[:, :2], self.cfg.comm.range)
            self.b_links.append((a, b))
        events = monitor.events
        if len(events) > self.events_seen:
            self.b_events.extend(events[self.events_seen:])
            self.events_seen = len(events)
        if self.k >= self.batch_ticks or (
                self.live_flush_s is not None
                and time.monotonic() - self._last_flush >= self.live_flush_s):
            self.flush()

    # -- batches -----------------------------------------------------------
    def _times(self, ticks):
        import rerun as rr
        return [rr.TimeColumn("tick", sequence=ticks),
                rr.TimeColumn("sim_time", duration=ticks / self.rate)]

    def flush(self):
        """Send the buffered ticks as columns: one call per entity."""
        self._last_flush = time.monotonic()
        k = self.k
        if self.stopped_at is not None:
            return
        if self.before_send is not None and not self.before_send(max(k, 1) * self.n):
            # the ticks before this batch are in the recording, none after
            self.stopped_at = int(self.a_ticks[0]) if k else self.sent_to + 1
            self._reset()
            self.b_events = []
            return
        if k:
            self.sent_to = int(self.a_ticks[k - 1])
        if not k:
            if self.b_events:
                self._send_events([(t, text, _level(text)) for t, text in self.b_events])
                self.b_events = []
            return
        import rerun as rr
        rec, n = self.rec, self.n
        # copies of the batch rows (the SDK may keep references to what it
        # is given, and the arrays are refilled by the next batch)
        ticks = self.a_ticks[:k].copy()
        times = self._times(ticks)
        ops = self.a_ops[:k].astype(np.int64)             # k ticks x n robots
        roles = self.a_roles[:k].astype(np.int64)
        s = self.a_s[:k].astype(np.int64)
        down = roles == ROLE_DOWN
        live = ~down
        # the arena: bodies by opinion, centre dots by role
        xy = self.a_xy[:k].copy()                         # (k, n, 2)
        xy[:, :, 1] = self.size - xy[:, :, 1]
        pos = xy.reshape(k * n, 2)
        colours = OPINION_COLOURS[ops]
        colours[down] = DOWN_COLOUR
        lengths = np.full(k, n)
        rec.send_columns("arena/robots", indexes=times, columns=rr.Points2D.columns(
            positions=pos, colors=colours.reshape(-1)).partition(lengths))
        flat_roles = roles.reshape(-1)
        rec.send_columns("arena/robots/role", indexes=times, columns=rr.Points2D.columns(
            positions=pos, class_ids=flat_roles.astype(np.uint16),
            radii=ROLE_DOT_LUT[flat_roles]).partition(lengths))
        if self.links:
            counts = [len(a) for a, _ in self.b_links]
            strips = [np.stack((xy[j, a], xy[j, b]), axis=1)
                      for j, (a, b) in enumerate(self.b_links)]
            rec.send_columns("arena/links", indexes=times, columns=rr.LineStrips2D.columns(
                strips=np.concatenate(strips)).partition(counts))
        # time series
        dm = IS_DM[roles]
        n_dm = dm.sum(axis=1)
        self._scalars("plots/dm_robots", ticks, n_dm)
        self._scalars("plots/white_share/all", ticks, ops.mean(axis=1))
        self._scalars("plots/white_share/dm", ticks,
                      (ops * dm).sum(axis=1) / np.maximum(n_dm, 1), n_dm > 0)
        self._scalars("plots/robots_down", ticks, down.sum(axis=1))
        n_live = live.sum(axis=1)
        any_live = n_live > 0
        layers = self.layers
        if "leader-s" in layers:
            is_leader = roles == ROLE_LEADER
            lead_s = np.where(is_leader.any(axis=1), (s * is_leader).max(axis=1),
                              (s * live).max(axis=1))
            self._scalars("plots/s", ticks, lead_s)
        if "s-distribution" in layers:
            # mean, min and max s_i as one entity of three series
            self._scalars("plots/s", ticks, np.stack((
                (s * live).sum(axis=1) / np.maximum(n_live, 1),
                np.where(live, s, 1 << 30).min(axis=1),
                np.where(live, s, -1).max(axis=1)), axis=1), any_live)
            bins = np.arange(1, self.s_max + 1)
            counts = ((s[:, :, None] == bins) & live[:, :, None]).sum(axis=1)   # (k, s_max)
            rec.send_columns("plots/s_distribution", indexes=times, columns=rr.Scalars.columns(
                scalars=counts.reshape(-1).astype(np.float64)).partition(np.full(k, self.s_max)))
        if self.alpha:
            alpha = self.a_alpha[:k]
            ok = live & ~np.isnan(alpha)
            n_ok = ok.sum(axis=1)
            self._scalars("plots/alpha", ticks,
                          np.where(ok, alpha, 0.0).sum(axis=1) / np.maximum(n_ok, 1), n_ok > 0)
        self._events(ticks, roles, s)
        self._reset()

    def _scalars(self, path, ticks, values, mask=None):
        import rerun as rr
        if mask is not None and not mask.all():
            if not mask.any():
                return
            ticks, values = ticks[mask], values[mask]
        values = np.asarray(values, dtype=np.float64)
        cols = rr.Scalars.columns(scalars=values.reshape(-1))
        if values.ndim == 2:          # several series in one entity: one row per tick
            cols = cols.partition(np.full(len(values), values.shape[1]))
        self.rec.send_columns(path, indexes=self._times(ticks), columns=cols)

    def _events(self, ticks, roles, s):
        """The monitor's new events and the changes the telemetry shows:
        robots going down and back up, the leader (elected, its s), s_i
        increments. Vectorised over the batch; only ticks with a change loop."""
        out = [(t, text, _level(text)) for t, text in self.b_events]
        first = self.prev_roles is None
        prev_r = roles[:1] if first else self.prev_roles[None]
        prev_s = s[:1] if first else self.prev_s[None]
        R = np.concatenate((prev_r, roles))               # row j+1 is tick ticks[j]
        S = np.concatenate((prev_s, s))
        D = R == ROLE_DOWN
        went, back = D[1:] & ~D[:-1], ~D[1:] & D[:-1]
        for j in np.flatnonzero(went.any(axis=1) | back.any(axis=1)).tolist():
            t = int(ticks[j])
            if went[j].any():
                out.append((t, f"robots down: {_ids(np.flatnonzero(went[j]))}", "WARN"))
            if back[j].any():
                out.append((t, f"robots back up: {_ids(np.flatnonzero(back[j]))}", "WARN"))
        if "leader-s" in self.layers:
            is_leader = R == ROLE_LEADER
            leader = np.where(is_leader.any(axis=1), is_leader.argmax(axis=1), -1)
            if first:
                leader[0] = -1 if self.prev_leader is None else self.prev_leader
            lead_s = np.where(leader >= 0, S[np.arange(len(S)), np.maximum(leader, 0)], -1)
            changed = leader[1:] != leader[:-1]
            s_up = ~changed & (leader[1:] >= 0) & (lead_s[1:] != lead_s[:-1])
            for j in np.flatnonzero(changed | s_up).tolist():
                t, lid = int(ticks[j]), int(leader[j + 1])
                if changed[j]:
                    out.append((t, f"leader elected: robot {lid} (s = {lead_s[j + 1]})"
                                if lid >= 0 else "no leader", "INFO"))
                else:
                    out.append((t, f"s {lead_s[j]} -> {lead_s[j + 1]} (leader {lid})", "INFO"))
            self.prev_leader = int(leader[-1]) if leader[-1] >= 0 else None
        if "s-distribution" in self.layers:
            up = (S[1:] > S[:-1]) & ~D[1:] & ~D[:-1]
            for j in np.flatnonzero(up.any(axis=1)).tolist():
                ids = np.flatnonzero(up[j]).tolist()
                out.append((int(ticks[j]), "s_i up: " + ", ".join(
                    f"robot {i} {S[j, i]}->{S[j + 1, i]}" for i in ids), "DEBUG"))
        self.prev_roles, self.prev_s = roles[-1], s[-1]
        if out:
            out.sort(key=lambda e: e[0])   # stable: the monitor's events first within a tick
            self._send_events(out)

    def _send_events(self, out):
        import rerun as rr
        et = np.array([e[0] for e in out], dtype=np.int64)
        self.rec.send_columns("events", indexes=self._times(et), columns=rr.TextLog.columns(
            text=[e[1] for e in out], level=[e[2] for e in out]))

    def close(self):
        """Send what is buffered and the events the engine added after its
        last tick (the emulator's "decision reached")."""
        if self.closed:
            return
        self.closed = True
        if self.monitor is not None and len(self.monitor.events) > self.events_seen:
            self.b_events.extend(self.monitor.events[self.events_seen:])
            self.events_seen = len(self.monitor.events)
        self.flush()


def _ids(idx) -> str:
    idx = idx.tolist()
    return ", ".join(str(i) for i in idx[:20]) + (f" (+{len(idx) - 20} more)" if len(idx) > 20 else "")


def _level(text: str) -> str:
    low = text.lower()
    if "decided" in low or "decision" in low:
        return "INFO"
    if any(w in low for w in ("down", "crash", "fault", "malfunction", "lost", "respawn")):
        return "WARN"
    return "INFO"
