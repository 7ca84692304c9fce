"""Actors: moving discs the map does not show (pedestrians), and how the sim carries them.

The model (`Actor`, `Crowd`) is pure: ``step(dt_s, robot_xy)`` advances every actor along its
waypoints; no pymunk, no clock. An actor is a disc of radius r walking at constant speed
``speed_mps`` along a polyline of waypoints:

* ``mode = "loop"``: w0 -> w1 -> ... -> w(n-1) -> w0 -> ... (a closed round);
* ``mode = "cross"``: w0 -> ... -> w(n-1) -> ... -> w0 -> ... (back and forth, as a person
  crossing a corridor or a doorway again and again).

Each step it covers ``speed_mps * dt_s`` of the polyline (carrying the remainder past a
waypoint), after ``start_delay_s`` of standing at w0, and, when ``start_within_m`` is set,
not before the robot first comes within that distance of w0 (a person stepping out as the
robot approaches: a scenario that happens whenever the robot gets there). An actor with
``yields = true`` stands still while the gap between its disc and the robot's,
``|p - p_robot| - r - r_robot``, is at most ``yield_distance_m`` (a polite pedestrian stops for
the robot); one with ``yields = false``
ignores the robot and walks on, into it if the robot stays in the way. Its heading is that of
its last motion; (vx, vy) its velocity over the last step (0 while waiting).

The sim binding (`ActorBodies`, `ActorCaster`): each actor is a pymunk kinematic body (a circle
on the `CAT_ACTOR` category) whose velocity is set every physics step to arrive where the model
says, so the robot collides with actors (and is pushed by one that walks into it) but actors
pass through walls and each other. The lidar sees actors through `ActorCaster`, which takes the
nearer of the static caster's range and the ray-circle intersection with every actor disc
(``t = -beta - sqrt(beta^2 - gamma)``, services/sim/sensors.py). Landmark line of sight ignores
actors (a person does not hide a ceiling marker for long).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pymunk

if TYPE_CHECKING:  # sensors imports worlds, which imports this module
    from services.sim.sensors import Caster

CAT_ACTOR = 0b100
"""pymunk category of actor shapes: the robot collides with it; static sensor rays skip it."""
ACTORS_RATE_HZ = 10.0
"""``<ns>/sim/actors`` rate (sim time)."""
MODES = ("loop", "cross")
RADIUS_RANGE_M = (0.2, 0.3)
SPEED_RANGE_MPS = (0.3, 1.2)
DEFAULT_YIELD_DISTANCE_M = 0.5


@dataclass(frozen=True)
class ActorSpec:
    """One actor as a world file defines it (validated in services/sim/worlds.py)."""

    id: str
    radius_m: float
    speed_mps: float
    waypoints: tuple[tuple[float, float], ...]
    mode: str = "loop"
    yields: bool = False
    yield_distance_m: float = DEFAULT_YIELD_DISTANCE_M
    start_delay_s: float = 0.0
    start_within_m: float | None = None
    """Stand at w0 until the robot's centre first comes this close to it (None: no wait)."""


@dataclass(frozen=True)
class ActorState:
    id: str
    x: float
    y: float
    theta: float
    radius_m: float
    vx: float
    vy: float
    waiting: bool
    """True while it yields to the robot (or waits for its start)."""


class Actor:
    """One actor's motion along its waypoints; see the module docstring."""

    def __init__(self, spec: ActorSpec) -> None:
        self.spec = spec
        pts = list(spec.waypoints)
        if spec.mode == "loop":
            route = pts + [pts[0]]
        else:  # cross: there and back again, the end points visited once per round
            route = pts + pts[-2::-1]
        self._route = route
        self._leg = 0
        """Index of the route point the actor walks from."""
        self.x, self.y = pts[0]
        dx, dy = route[1][0] - self.x, route[1][1] - self.y
        self.theta = math.atan2(dy, dx)
        self.vx = self.vy = 0.0
        self.elapsed_s = 0.0
        self.triggered = spec.start_within_m is None
        self.waiting = spec.start_delay_s > 0 or not self.triggered

    def step(self, dt_s: float, robot_xy: tuple[float, float] | None = None,
             robot_radius_m: float = 0.0) -> None:
        spec = self.spec
        self.elapsed_s += dt_s
        x0, y0 = self.x, self.y
        if not self.triggered and robot_xy is not None and spec.start_within_m is not None:
            w0 = spec.waypoints[0]
            self.triggered = math.hypot(robot_xy[0] - w0[0],
                                        robot_xy[1] - w0[1]) <= spec.start_within_m
        self.waiting = self.elapsed_s < spec.start_delay_s or not self.triggered
        if not self.waiting and spec.yields and robot_xy is not None:
            gap = math.hypot(robot_xy[0] - x0, robot_xy[1] - y0) - spec.radius_m - robot_radius_m
            self.waiting = gap <= spec.yield_distance_m
        if self.waiting:
            self.vx = self.vy = 0.0
            return
        travel = spec.speed_mps * dt_s
        route = self._route
        x, y = x0, y0
        for _ in range(len(route) * 2):  # a step never spans more than a couple of legs
            tx, ty = route[self._leg + 1]
            d = math.hypot(tx - x, ty - y)
            if d > travel:
                x += (tx - x) * travel / d
                y += (ty - y) * travel / d
                break
            x, y, travel = tx, ty, travel - d
            self._leg += 1
            if self._leg + 1 >= len(route):
                self._leg = 0
        if x != x0 or y != y0:
            self.theta = math.atan2(y - y0, x - x0)
        self.vx, self.vy = (x - x0) / dt_s, (y - y0) / dt_s
        self.x, self.y = x, y

    def state(self) -> ActorState:
        return ActorState(self.spec.id, self.x, self.y, self.theta, self.spec.radius_m,
                          self.vx, self.vy, self.waiting)


class Crowd:
    """Every actor of a world, stepped together."""

    def __init__(self, specs: tuple[ActorSpec, ...] | list[ActorSpec]) -> None:
        self.actors = [Actor(s) for s in specs]
        self.radii = np.array([s.radius_m for s in specs], dtype=float)

    def __len__(self) -> int:
        return len(self.actors)

    def step(self, dt_s: float, robot_xy: tuple[float, float] | None = None,
             robot_radius_m: float = 0.0) -> None:
        for a in self.actors:
            a.step(dt_s, robot_xy, robot_radius_m)

    def centres(self) -> np.ndarray:
        """[n, 2] positions now."""
        return np.array([(a.x, a.y) for a in self.actors], dtype=float).reshape(-1, 2)

    def states(self) -> list[ActorState]:
        return [a.state() for a in self.actors]


def cast_discs(x: float, y: float, angles: np.ndarray, centres: np.ndarray,
               radii: np.ndarray, max_range_m: float) -> np.ndarray:
    """Distance along each world-frame angle from (x, y) to the first disc (inf: none in
    range). A ray starting inside a disc hits it at 0 (the sensor is in contact)."""
    out = np.full(len(angles), np.inf)
    if len(radii) == 0:
        return out
    pcx, pcy = x - centres[:, 0], y - centres[:, 1]
    near = np.hypot(pcx, pcy) <= max_range_m + radii
    if not near.any():
        return out
    pcx, pcy, r = pcx[near], pcy[near], radii[near]
    dx, dy = np.cos(angles)[:, None], np.sin(angles)[:, None]
    beta = dx * pcx[None, :] + dy * pcy[None, :]
    gamma = pcx * pcx + pcy * pcy - r * r
    disc = beta * beta - gamma[None, :]
    with np.errstate(invalid="ignore"):
        t = -beta - np.sqrt(disc)
    t = np.where(gamma[None, :] < 0, 0.0, t)
    ok = (disc >= 0) & (t >= 0) & (t <= max_range_m)
    return np.where(ok, t, np.inf).min(axis=1)


class ActorCaster:
    """The static caster plus the crowd's discs (nearer of the two per beam)."""

    def __init__(self, base: Caster, crowd: Crowd) -> None:
        self.base = base
        self.crowd = crowd

    def cast(self, x: float, y: float, angles: np.ndarray, max_range_m: float) -> np.ndarray:
        static = self.base.cast(x, y, angles, max_range_m)
        discs = cast_discs(x, y, angles, self.crowd.centres(), self.crowd.radii, max_range_m)
        return np.minimum(static, discs)

    def blocked(self, x: float, y: float, tx: float, ty: float) -> bool:
        return self.base.blocked(x, y, tx, ty)


class ActorBodies:
    """The crowd in a pymunk space: one kinematic circle per actor, moved by the model."""

    def __init__(self, space: pymunk.Space, crowd: Crowd, collision_type: int) -> None:
        self.crowd = crowd
        self.bodies: list[pymunk.Body] = []
        self.ids: dict[pymunk.Shape, str] = {}
        self._velocity: list[tuple[float, float]] = [(0.0, 0.0)] * len(crowd.actors)
        for a in crowd.actors:
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            body.position = (a.x, a.y)
            shape = pymunk.Circle(body, a.spec.radius_m)
            shape.filter = pymunk.ShapeFilter(categories=CAT_ACTOR)
            shape.collision_type = collision_type
            shape.friction = 0.0
            shape.elasticity = 0.0
            space.add(body, shape)
            self.bodies.append(body)
            self.ids[shape] = a.spec.id

    def before_step(self, dt_s: float, robot_xy: tuple[float, float], robot_radius_m: float
                    ) -> None:
        """Advance the model by dt and set each body's velocity to get there in this step."""
        self.crowd.step(dt_s, robot_xy, robot_radius_m)
        # (vx, vy) is exactly the step's displacement over dt, so the body, moved by pymunk at
        # that velocity, lands where the model is; pymunk's setters are slow, so only changes
        # are written (a walker's velocity is constant along a leg)
        for i, a in enumerate(self.crowd.actors):
            v = (a.vx, a.vy)
            if v != self._velocity[i]:
                self.bodies[i].velocity = v
                self._velocity[i] = v

    def actor_of(self, arbiter: pymunk.Arbiter) -> str | None:
        for shape in arbiter.shapes:
            if shape in self.ids:
                return self.ids[shape]
        return None
