"""pymunk rigid-body world: walled arena and differential-drive disc robots.

Each tick a robot's wheel speeds set its body's linear and angular velocity
(as ARGoS's dynamics2d drives a foot-bot); pymunk resolves contacts with the
walls and other robots. A robot that is down is made kinematic and still, so
others cannot push it and it cannot move.
"""
from __future__ import annotations

from itertools import chain

import numpy as np
import pymunk
import pymunk.batch as _batch

# Setting and reading 100 bodies' state each tick one body at a time costs
# several times the physics step itself (~2.5 us per body through cffi, even
# calling Chipmunk directly). pymunk's batch API moves every body's velocity in
# and position out in one C loop, and the wheel -> velocity arithmetic is done
# by numpy on all robots at once with the same IEEE operations as the scalar
# formulas (np.cos/np.sin agree with math.cos/math.sin bit for bit here, and
# the traces are checked to be unchanged). The batch API is marked
# experimental, and its packing order of several fields changed between 7.x
# releases: so several fields share one call only where pymunk publishes the
# packing (``get_body_layout``), otherwise each field gets its own call, and
# every record is identified by BODY_ID rather than by assumed order.
_F = _batch.BodyFields
_SIZES = {_F.POSITION: 2, _F.ANGLE: 1, _F.VELOCITY: 2, _F.ANGULAR_VELOCITY: 1}


def _groups(fields) -> list:
    """Batch calls that move ``fields``: [(flags, record stride, columns)],
    the columns being where the fields' components sit in a record, in the
    order given."""
    if hasattr(_batch, "get_body_layout"):
        flags = fields[0]
        for f in fields[1:]:
            flags = flags | f
        layout = _batch.get_body_layout(flags)
        cols = [layout[f][0] + k for f in fields for k in range(_SIZES[f])]
        return [(flags, layout.float_stride, np.array(cols))]
    return [(f, _SIZES[f], np.arange(_SIZES[f])) for f in fields]


_READ = _groups((_F.POSITION, _F.ANGLE))                  # -> x, y, theta
_WRITE = _groups((_F.VELOCITY, _F.ANGULAR_VELOCITY))      # <- vx, vy, omega
_STILL = (0.0, 0.0)

WALL_THICKNESS = 0.1   # thick walls: no tunnelling at 3.2 cm per tick
# pymunk's defaults are tuned for pixels: a collision slop of 0.1 would let
# robots (r = 8.5 cm) overlap by 10 cm unresolved and drive through walls and
# each other. Wheel speeds are imposed as velocities before each step, which
# pymunk integrates before it solves contacts, so a robot pushing an obstacle
# sinks in by about one step's travel per tick (~7 cm steady against a wall);
# four sub-steps cut that to ~1 cm (measured; a crowd pushing: a few cm).
COLLISION_SLOP = 0.001  # m
SUBSTEPS = 4


class Physics:
    def __init__(self, size: float, radius: float, mass: float, wheel_base: float,
                 max_speed: float):
        self.size, self.radius = size, radius
        self.wheel_base, self.max_speed = wheel_base, max_speed
        self.mass = mass
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.iterations = 10
        self.space.collision_slop = COLLISION_SLOP
        h = WALL_THICKNESS / 2
        s = size
        sb = self.space.static_body
        for a, b in (((-h, -h), (s + h, -h)), ((s + h, -h), (s + h, s + h)),
                     ((s + h, s + h), (-h, s + h)), ((-h, s + h), (-h, -h))):
            wall = pymunk.Segment(sb, a, b, h)
            wall.elasticity, wall.friction = 0.0, 0.0
            self.space.add(wall)
        self.bodies = []
        self.down = []
        self._out = _batch.Buffer()   # reused for every read-out
        self._writes = []
        self._layout_stale = True

    def add_robot(self, x: float, y: float, theta: float):
        moment = pymunk.moment_for_circle(self.mass, 0.0, self.radius)
        body = pymunk.Body(self.mass, moment)
        body.position = (x, y)
        body.angle = theta
        shape = pymunk.Circle(body, self.radius)
        shape.elasticity, shape.friction = 0.0, 0.0
        self.space.add(body, shape)
        self.bodies.append(body)
        self.down.append(False)
        self._layout_stale = True

    def set_down(self, index: int, down: bool):
        if self.down[index] == down:
            return
        body = self.bodies[index]
        body.body_type = pymunk.Body.KINEMATIC if down else pymunk.Body.DYNAMIC
        if not down:
            body.mass = self.mass
            body.moment = pymunk.moment_for_circle(self.mass, 0.0, self.radius)
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
        self.down[index] = down
        # Chipmunk moves a body between its dynamic and static lists when its
        # type changes, which reorders the batch records.
        self._layout_stale = True

    def _layout(self):
        """Map robots to the space's native body order (the order of batch
        records) and allocate the velocity records the batch setter reads."""
        self._out.clear()
        _batch.get_space_bodies(self.space, _F.BODY_ID, self._out)
        native = {int(bid): k for k, bid in
                  enumerate(np.frombuffer(self._out.int_buf(), dtype=np.uintp).tolist())}
        records = len(native)                # robots + the static body of the walls
        self._native = np.array([native[b.id] for b in self.bodies], dtype=np.int64)
        # The setter reads exactly one record per body, so the arrays hold every
        # body; records of bodies that are not robots stay zero.
        self._writes = []
        col = 0
        for flags, stride, cols in _WRITE:
            array = np.zeros((records, stride))
            buffer = _batch.Buffer()
            buffer.set_float_buf(array.reshape(-1))
            self._writes.append((flags, array, buffer, self._native[:, None], cols,
                                 slice(col, col + len(cols))))
            col += len(cols)
        self._still = np.array(self.down, dtype=bool)
        self._layout_stale = False
        self._state = self._read_state()

    def _read_state(self) -> np.ndarray:
        """(N, 3) x, y, theta of the robots, a new array."""
        out, native = self._out, self._native[:, None]
        parts = []
        for flags, stride, cols in _READ:
            out.clear()
            _batch.get_space_bodies(self.space, flags, out)
            records = np.frombuffer(out.float_buf(), dtype=np.float64).reshape(-1, stride)
            parts.append(records[native, cols])
        return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)

    def poses(self) -> np.ndarray:
        """(N, 3) x, y, theta now. A new array after every step: callers keep
        the poses of earlier ticks (the range gate routes with them)."""
        if self._layout_stale:
            self._layout()
        return self._state

    def step(self, wheels, dt: float):
        """``wheels[k]`` = (left, right) in m/s, or None to stand still."""
        if self._layout_stale:
            self._layout()
        n = len(self.bodies)
        if len(wheels) != n:
            raise ValueError(f"expected {n} wheel commands, got {len(wheels)}")
        still = self._still
        if isinstance(wheels, np.ndarray):     # (n, 2) from the compiled controllers
            lr = wheels
        else:
            if None in wheels:
                still = still | np.fromiter((w is None for w in wheels), bool, n)
                wheels = [_STILL if w is None else w for w in wheels]
            lr = np.fromiter(chain.from_iterable(wheels), np.float64, 2 * n).reshape(n, 2)
        cap = self.max_speed
        lr = np.minimum(cap, np.maximum(-cap, lr))
        left, right = lr[:, 0], lr[:, 1]
        v = 0.5 * (left + right)
        a = self._state[:, 2]                # the bodies' angles now
        vel = np.empty((n, 3))               # vx, vy, omega
        np.multiply(v, np.cos(a), out=vel[:, 0])
        np.multiply(v, np.sin(a), out=vel[:, 1])
        np.divide(right - left, self.wheel_base, out=vel[:, 2])
        if np.logical_or.reduce(still):
            vel[still] = 0.0
        for flags, array, buffer, rows, cols, part in self._writes:
            array[rows, cols] = vel[:, part]
            _batch.set_space_bodies(self.space, flags, buffer)
        sub = dt / SUBSTEPS
        for _ in range(SUBSTEPS):
            self.space.step(sub)
        self._state = self._read_state()
