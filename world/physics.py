"""pymunk rigid-body world: walled arena and differential-drive disc robots.

Each tick a robot's wheel speeds set its body's linear and angular velocity
(as ARGoS's dynamics2d drives a foot-bot); pymunk resolves contacts with the
walls and other robots. A robot that is down is made kinematic and still, so
others cannot push it and it cannot move.
"""
from __future__ import annotations

import math

import numpy as np
import pymunk
from pymunk._chipmunk import lib as _cp

# Setting and reading 100 bodies' state each tick through pymunk's Python
# properties costs more than the physics step itself; the Chipmunk calls
# behind them are used directly (pymunk is pinned to 7.x in pyproject.toml).
_set_velocity = _cp.cpBodySetVelocity
_set_angular_velocity = _cp.cpBodySetAngularVelocity
_get_position = _cp.cpBodyGetPosition
_get_angle = _cp.cpBodyGetAngle

WALL_THICKNESS = 0.1   # thick walls: no tunnelling at 3.2 cm per tick


class Physics:
    def __init__(self, size: float, radius: float, mass: float, wheel_base: float,
                 max_speed: float):
        self.size, self.radius = size, radius
        self.wheel_base, self.max_speed = wheel_base, max_speed
        self.mass = mass
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.iterations = 10
        h = WALL_THICKNESS / 2
        s = size
        sb = self.space.static_body
        for a, b in (((-h, -h), (s + h, -h)), ((s + h, -h), (s + h, s + h)),
                     ((s + h, s + h), (-h, s + h)), ((-h, s + h), (-h, -h))):
            wall = pymunk.Segment(sb, a, b, h)
            wall.elasticity, wall.friction = 0.0, 0.0
            self.space.add(wall)
        self.bodies = []
        self._handles = []   # Chipmunk cpBody pointers, same order as bodies
        self.down = []

    def add_robot(self, x: float, y: float, theta: float):
        moment = pymunk.moment_for_circle(self.mass, 0.0, self.radius)
        body = pymunk.Body(self.mass, moment)
        body.position = (x, y)
        body.angle = theta
        shape = pymunk.Circle(body, self.radius)
        shape.elasticity, shape.friction = 0.0, 0.0
        self.space.add(body, shape)
        self.bodies.append(body)
        self._handles.append(body._body)
        self.down.append(False)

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

    def poses(self) -> np.ndarray:
        rows = []
        for b in self._handles:
            p = _get_position(b)
            rows.append((p.x, p.y, _get_angle(b)))
        return np.array(rows, dtype=np.float64).reshape(len(rows), 3)

    def step(self, wheels, dt: float):
        """``wheels[k]`` = (left, right) in m/s, or None to stand still."""
        cap = self.max_speed
        cos, sin, base = math.cos, math.sin, self.wheel_base
        for b, w, down in zip(self._handles, wheels, self.down):
            if down or w is None:
                _set_velocity(b, (0.0, 0.0))
                _set_angular_velocity(b, 0.0)
                continue
            left = min(cap, max(-cap, w[0]))
            right = min(cap, max(-cap, w[1]))
            v = 0.5 * (left + right)
            a = _get_angle(b)
            _set_velocity(b, (v * cos(a), v * sin(a)))
            _set_angular_velocity(b, (right - left) / base)
        self.space.step(dt)
