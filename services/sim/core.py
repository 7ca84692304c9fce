"""The simulated world: a pymunk space stepped at a fixed rate, a TurtleBot3 Burger in it, and
its sensors. No middleware, no threads, no clock: `SimCore.step()` advances sim time by one
physics step (1 / physics_rate_hz) and the caller decides when to call it.

Physics. Obstacles are static pymunk shapes (convex polygons, circles); the robot is a dynamic
circle (the robot model's footprint radius, [robot] footprint_radius_m, 0.105 m by default;
mass [sim.body] mass_kg, 1 kg; moment of a uniform disc). Two drives (``[sim] drive``):

* ``"motor"`` (default): the twist becomes wheel set-points, a PID per wheel sets each motor's
  effort, and the tyres' traction forces (with slip) push the body, whose velocity pymunk
  integrates (services/sim/motors.py). Odometry integrates the quantised encoder ticks.
* ``"kinematic"``: the base controller's twist (v, w) is written into the body as its velocity,
  ``(v cos theta, v sin theta)`` and angular velocity ``w``; odometry sees the true motion.

In both the contact solver then
removes any velocity into an obstacle, so the robot stops at (or slides along) a wall and never
passes through: at 0.22 m/s it moves 1.1 mm a step, against walls at least 5 cm thick, and it
overlaps a wall it pushes against by at most about 3 mm (`OVERLAP_CORRECTION_PER_STEP`).

Collision events. A contact between the robot and an obstacle counts as new when the robot had
touched nothing for `collision_rearm_s` of sim time, so driving along a wall (or along the many
boxes of a map) gives one event, not one per step or per box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk

from common.geometry import Pose, wrap_angle
from common.messages import OccupancyGrid
from services.sim.actors import CAT_ACTOR, ActorBodies, ActorCaster, ActorState, Crowd
from services.sim.config import SimConfig
from services.sim.drive import DiffDrive, EncoderOdometry
from services.sim.motors import WheelDrive, WheelReading
from services.sim.sensors import (CAT_OBSTACLE, CAT_ROBOT, Caster, Lidar, LandmarkSensor,
                                  NumpyCaster, PymunkCaster)
from services.sim.worlds import World

COLLISION_SLOP_M = 0.0005
OVERLAP_CORRECTION_PER_STEP = 0.5
"""Fraction of an overlap the solver pushes out per step. The drive writes the body velocity
before every step and pymunk moves the body before it solves contacts, so each step the robot
sinks v dt (1.1 mm at full speed) into a wall it pushes against; pymunk's default (about 3 %
per step at 200 Hz) would settle at 35 mm deep, half per step settles at about 2 mm."""
SOLVER_ITERATIONS = 20
_TYPE_OBSTACLE, _TYPE_ROBOT, _TYPE_ACTOR = 1, 2, 3
NUMPY_CASTER_MAX_EDGES = 300
"""Above this many edges (+ circles) the per-beam pymunk cast is faster (bench/bench_sim.py)."""


class SpawnBlocked(ValueError):
    """The spawn pose puts the robot's footprint inside an obstacle."""


@dataclass(frozen=True)
class CollisionEvent:
    stamp: float
    x: float
    y: float
    with_: str = "map"
    """What was hit: "map" (any static obstacle, mapped or not) or an actor's id."""
    robot_speed_mps: float = 0.0
    """The robot's speed as driven into the step of the contact."""


@dataclass(frozen=True)
class OdomReading:
    x: float
    y: float
    theta: float
    v_mps: float
    w_radps: float


class SimCore:
    """One robot in one static world; see the module docstring."""

    def __init__(self, world: World, cfg: SimConfig, spawn: Pose | None = None) -> None:
        self.world = world
        self.cfg = cfg
        self.dt_s = 1.0 / cfg.physics_rate_hz
        self.steps = 0
        self._periods: dict[float, int] = {}
        self.spawn = spawn if spawn is not None else world.spawn
        seeds = np.random.SeedSequence(cfg.seed).spawn(3)
        rng_odom, rng_lidar, rng_landmarks = (np.random.default_rng(s) for s in seeds)

        self.space = space = pymunk.Space()
        space.iterations = SOLVER_ITERATIONS
        space.collision_slop = COLLISION_SLOP_M
        # collision_bias is the overlap left after one second; correct half of it every step
        space.collision_bias = (1.0 - OVERLAP_CORRECTION_PER_STEP) ** cfg.physics_rate_hz
        obstacle_filter = pymunk.ShapeFilter(categories=CAT_OBSTACLE)
        statics: list[pymunk.Shape] = []
        for poly in world.polygons + world.unmapped_polygons:
            statics.append(pymunk.Poly(space.static_body, poly.points.tolist()))
        for c in world.circles + world.unmapped_circles:
            statics.append(pymunk.Circle(space.static_body, c.radius_m, offset=(c.x, c.y)))
        for s in statics:
            s.filter = obstacle_filter
            s.collision_type = _TYPE_OBSTACLE
            s.friction = 0.0
            s.elasticity = 0.0
        space.add(*statics)

        r, mass_kg = cfg.robot, cfg.body.mass_kg
        self.body = pymunk.Body(mass_kg, pymunk.moment_for_circle(mass_kg, 0.0,
                                                                  r.footprint_radius_m))
        self.body.position = (self.spawn[0], self.spawn[1])
        self.body.angle = self.spawn[2]
        self.robot_shape = pymunk.Circle(self.body, r.footprint_radius_m)
        self.robot_shape.filter = pymunk.ShapeFilter(categories=CAT_ROBOT,
                                                     mask=CAT_OBSTACLE | CAT_ACTOR)
        self.robot_shape.collision_type = _TYPE_ROBOT
        self.robot_shape.friction = 0.0
        self.robot_shape.elasticity = 0.0
        space.add(self.body, self.robot_shape)
        overlaps = [q for q in space.shape_query(self.robot_shape) if q.shape is not None
                    and q.shape.body is space.static_body]
        if overlaps:
            raise SpawnBlocked(f"spawn ({self.spawn[0]:.3f}, {self.spawn[1]:.3f}) puts the "
                               f"robot (radius {r.footprint_radius_m} m) inside an obstacle")
        self._contacts = 0
        self._last_contact_s = -math.inf
        space.on_collision(_TYPE_ROBOT, _TYPE_OBSTACLE, begin=self._on_begin,
                           separate=self._on_separate)
        self.crowd = Crowd(world.actors)
        self.actor_bodies = ActorBodies(space, self.crowd, _TYPE_ACTOR)
        self._actor_contacts: dict[str, int] = {}
        self._actor_last_contact_s: dict[str, float] = {}
        space.on_collision(_TYPE_ROBOT, _TYPE_ACTOR, begin=self._on_actor_begin,
                           separate=self._on_actor_separate)

        self.drive = DiffDrive(r, cfg.body.cmd_timeout_s, cfg.base_controller)
        self.odom = EncoderOdometry(r, cfg.odom, rng_odom)
        self.wheels = (WheelDrive(r, cfg.motors, cfg.base_controller, self.body.mass,
                                  self.body.moment) if cfg.drive == "motor" else None)
        self._ticks = (0, 0)
        self.pymunk_caster = PymunkCaster(space)
        self.lidar = Lidar(r.lidar, self._lidar_caster(), rng_lidar)
        # one line-of-sight query per landmark: pymunk's tree beats numpy's all-edges test
        self.landmark_sensor = LandmarkSensor(cfg.landmarks, world.landmarks,
                                              self.pymunk_caster, rng_landmarks)
        self._grid: OccupancyGrid | None = None

    def _lidar_caster(self) -> Caster:
        choice = self.cfg.lidar.caster
        if choice == "auto":
            edges = sum(len(p.points) for p in self.world.polygons) + len(self.world.circles)
            choice = "numpy" if edges <= NUMPY_CASTER_MAX_EDGES else "pymunk"
        caster: Caster = self.pymunk_caster
        if choice == "numpy":
            w = self.world
            caster = NumpyCaster(w.polygons + w.unmapped_polygons, w.circles + w.unmapped_circles)
        return ActorCaster(caster, self.crowd) if len(self.crowd) else caster

    # -- contacts ------------------------------------------------------------------------------

    def _on_begin(self, _arbiter: pymunk.Arbiter, _space: pymunk.Space, _data: object) -> None:
        self._contacts += 1

    def _on_separate(self, _arbiter: pymunk.Arbiter, _space: pymunk.Space, _data: object) -> None:
        self._contacts = max(0, self._contacts - 1)

    def _on_actor_begin(self, arbiter: pymunk.Arbiter, _space: pymunk.Space, _data: object
                        ) -> None:
        aid = self.actor_bodies.actor_of(arbiter)
        if aid is not None:
            self._actor_contacts[aid] = self._actor_contacts.get(aid, 0) + 1

    def _on_actor_separate(self, arbiter: pymunk.Arbiter, _space: pymunk.Space, _data: object
                           ) -> None:
        aid = self.actor_bodies.actor_of(arbiter)
        if aid is not None:
            self._actor_contacts[aid] = max(0, self._actor_contacts.get(aid, 0) - 1)

    def _actor_collision(self, t: float, x: float, y: float, speed_mps: float
                         ) -> CollisionEvent | None:
        """A new contact with an actor (rearmed per actor, as the map's)."""
        event = None
        for aid, n in self._actor_contacts.items():
            if n > 0:
                new = t - self._actor_last_contact_s.get(aid, -math.inf) > \
                    self.cfg.collision_rearm_s
                self._actor_last_contact_s[aid] = t
                if new and event is None:
                    event = CollisionEvent(t, x, y, aid, speed_mps)
        return event

    def actors(self) -> list[ActorState]:
        """The actors' true state now."""
        return self.crowd.states()

    @property
    def in_contact(self) -> bool:
        return self._contacts > 0

    # -- time ----------------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        """Sim time: whole steps times dt (no accumulated rounding)."""
        return self.steps * self.dt_s

    def command(self, v_mps: float, w_radps: float, stamp_s: float | None = None) -> None:
        """A Twist arrived now (sim time), stamped `stamp_s` by its sender (DiffDrive.command)."""
        self.drive.command(v_mps, w_radps, self.time_s, stamp_s)

    def step(self) -> CollisionEvent | None:
        """Advance by one physics step (the actors first); the collision that began in it, if
        any, with what was hit and the robot's speed going into the step."""
        speed_mps = math.hypot(*self.body.velocity)
        if len(self.crowd):
            x, y = self.body.position
            self.actor_bodies.before_step(self.dt_s, (x, y), self.cfg.robot.footprint_radius_m)
        event = self._step_robot()
        if event is not None:
            return CollisionEvent(event.stamp, event.x, event.y, "map", speed_mps)
        if self._actor_contacts:
            x, y = self.body.position
            return self._actor_collision(self.time_s, float(x), float(y), speed_mps)
        return None

    def _step_robot(self) -> CollisionEvent | None:
        """Drive and physics for one step; a new contact with the static world, if any."""
        state = self.drive.step(self.time_s, self.dt_s)
        if self.wheels is None:
            self._step_kinematic(state.v_mps, state.w_radps)
        else:
            self._step_motor(self.wheels, state.v_mps, state.w_radps)
        if self._contacts > 0:
            t = self.time_s
            new = t - self._last_contact_s > self.cfg.collision_rearm_s
            self._last_contact_s = t
            if new:
                x1, y1 = self.body.position
                return CollisionEvent(t, float(x1), float(y1))
        return None

    def is_due(self, rate_hz: float) -> bool:
        """Whether an output at `rate_hz` falls on the step just taken."""
        period = self._periods.get(rate_hz)
        if period is None:
            period = self._periods[rate_hz] = self.cfg.steps_per(rate_hz)
        return self.steps % period == 0

    def _step_kinematic(self, v_mps: float, w_radps: float) -> None:
        body = self.body
        theta0 = body.angle
        x0, y0 = body.position
        heading = theta0 + w_radps * self.dt_s / 2  # midpoint: straight chords of the arc
        body.velocity = (v_mps * math.cos(heading), v_mps * math.sin(heading))
        body.angular_velocity = w_radps
        self.space.step(self.dt_s)
        self.steps += 1
        x1, y1 = body.position
        dtheta = body.angle - theta0
        mid = theta0 + dtheta / 2
        self.odom.update((x1 - x0) * math.cos(mid) + (y1 - y0) * math.sin(mid), dtheta, self.dt_s)

    def _step_motor(self, wheels: WheelDrive, v_mps: float, w_radps: float) -> None:
        body = self.body
        c, s = math.cos(body.angle), math.sin(body.angle)
        vx, vy = body.velocity
        wheels.set_twist(v_mps, w_radps)
        f = wheels.step(vx * c + vy * s, -vx * s + vy * c, body.angular_velocity, self.dt_s)
        half_b = self.cfg.robot.wheel_separation_m / 2
        body.apply_force_at_local_point((f.left_n, 0.0), (0.0, half_b))
        body.apply_force_at_local_point((f.right_n, 0.0), (0.0, -half_b))
        body.apply_force_at_local_point((0.0, f.lateral_n), (0.0, 0.0))
        self.space.step(self.dt_s)
        self.steps += 1
        ticks = wheels.ticks
        metres_per_tick = wheels.encoders[0].rad_per_tick * self.cfg.robot.wheel_radius_m
        self.odom.update_wheels((ticks[0] - self._ticks[0]) * metres_per_tick,
                                (ticks[1] - self._ticks[1]) * metres_per_tick, self.dt_s)
        self._ticks = ticks

    # -- outputs -------------------------------------------------------------------------------

    def truth(self) -> Pose:
        x, y = self.body.position
        return float(x), float(y), wrap_angle(self.body.angle)

    def odometry(self) -> OdomReading:
        """The encoder odometry now; v and w are measured since the previous call."""
        v, w = self.odom.measured_twist()
        return OdomReading(self.odom.x, self.odom.y, self.odom.theta, v, w)

    def wheel_readings(self) -> tuple[WheelReading, WheelReading]:
        """(left, right) set-point, measured speed and effort; the kinematic drive reports the
        wheel speeds of its twist as both set-point and measurement, with no effort."""
        if self.wheels is not None:
            return self.wheels.readings(self.dt_s)
        left, right = self.drive.wheel_speeds_radps()
        return WheelReading(left, left, 0.0), WheelReading(right, right, 0.0)

    def scan(self) -> np.ndarray:
        x, y, theta = self.truth()
        return self.lidar.scan(x, y, theta)

    def observe_landmarks(self) -> list[tuple[int, float, float]]:
        x, y, theta = self.truth()
        return self.landmark_sensor.observe(x, y, theta)

    def occupancy_grid(self) -> OccupancyGrid:
        """The world rasterised once (cell size: config, else the world's own)."""
        if self._grid is None:
            self._grid = self.world.occupancy_grid(self.cfg.map_resolution_m)
        return self._grid
