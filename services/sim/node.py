"""`sim`: the process that owns the world and the clock.

Listens to ``<ns>/cmd_vel`` (Twist). Publishes ``<ns>/clock`` (100 Hz), ``<ns>/sim/truth``,
``<ns>/odom`` and ``<ns>/wheels`` (50 Hz), ``<ns>/scan`` (5 Hz), ``<ns>/landmarks`` (10 Hz),
``<ns>/sim/collision`` (on each new contact), and the latched ``<ns>/map`` and
``<ns>/landmark_map`` (once at start, and answered by queryables on the same keys). Rates are
in sim time: each output falls on a whole number of 200 Hz physics steps.

Pacing: sim time follows ``wall time x rtf`` from the start; between steps the loop sleeps
(at least `MIN_SLEEP_S`, so at high rtf it wakes for a few steps at a time rather than spin).
When it cannot keep up it runs flat out, logs the factor it achieves (at most every
`lag_log_period_s`), and never bursts to repay more than `MAX_DEBT_SIM_S` of sim time: a sim
that fell behind (a loaded machine) slows down instead of racing ahead of the processes that
drive it, so the robot is never driven blind for longer than its own cmd_vel watchdog.

Lockstep with a late driver (``max_command_lag_s``, 0.3 s): while the newest cmd_vel moves
the robot, the sim does not step past that command's stamp plus the bound; it waits (at most
`LAG_WAIT_MAX_S` of wall time per command) for a newer one. As PX4's lockstep SITL waits for
the autopilot: at a high rtf on a loaded machine the controller's clock falls behind the sim's
and, without it, the robot drove commands computed from a world a second old.

What the map does not show: a world's ``[[unmapped]]`` obstacles and ``[[actors]]`` are in the
physics and the lidar, not in ``<ns>/map``; a Collision says what was hit (``with`` = "map" or
the actor's id) and the robot's speed; a world with actors publishes their true state on
``<ns>/sim/actors`` (10 Hz; services/sim/actors.py).
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

from common import messages as m
from common.cli_args import pose_triple
from common.runtime import Service, ServiceSpec
from services.sim.actors import ACTORS_RATE_HZ, ActorState
from services.sim.config import SimConfig
from services.sim.core import SimCore, SpawnBlocked
from services.sim.worlds import WorldError, select_world

MIN_SLEEP_S = 0.001
LAG_WAIT_MAX_S = 0.25
"""Wall time the sim waits for a newer cmd_vel before it steps on without one (then the
watchdog stops a robot whose driver hung or went away)."""
MAX_BATCH_STEPS = 50
"""Steps taken between two looks at the wall clock (and at new commands)."""
MAX_DEBT_SIM_S = 0.1
"""When behind by more than this much sim time, forget the debt instead of bursting. Well under
the cmd_vel watchdog (0.35 s): a burst is sim time the controller cannot answer in. (It was
0.25 s of wall time, 1-1.5 s of sim time at rtf 4-6: bursts longer than the watchdog, which then
fired in normal driving on a loaded machine.)"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    # `--spawn -2.0,-0.5,0` works as typed: the runtime joins a pose option with its value.
    g = parser.add_argument_group("sim")
    g.add_argument("--world", help="world name (launch/worlds/NAME.toml) or a world TOML path")
    g.add_argument("--map", help="a ROS map_server YAML to simulate alone (wins over --world)")
    g.add_argument("--spawn", type=pose_triple, metavar="X,Y,THETA",
                   help="spawn pose (m, m, rad); default: the world's")
    g.add_argument("--rtf", type=float, help="real-time factor (default 1.0)")
    g.add_argument("--seed", type=int, help="noise seed (default 0)")
    g.add_argument("--drive", choices=("motor", "kinematic"),
                   help="wheel motors with PID and slip (default), or the twist written into "
                        "the body")


def overrides(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {"world": args.world, "map": args.map, "spawn": args.spawn,
                           "rtf": args.rtf, "seed": args.seed, "drive": args.drive}
    if args.world and not args.map:
        out["map"] = ""  # an explicit --world wins over a map set in the profile
    return out


class SimNode:
    def __init__(self, svc: Service[SimConfig]) -> None:
        self.svc = svc
        cfg = svc.config
        try:
            world = select_world(cfg.world, cfg.map_yaml)
        except WorldError as exc:
            raise RuntimeError(f"cannot load the world: {exc}") from None
        try:
            self.core = SimCore(world, cfg, cfg.spawn)
        except SpawnBlocked as exc:
            raise RuntimeError(f"{exc}; choose a free pose with --spawn X,Y,THETA") from None
        k = svc.keys
        self.pub_clock = svc.publisher(k.clock)
        self.pub_truth = svc.publisher(k.truth)
        self.pub_odom = svc.publisher(k.odom)
        self.pub_scan = svc.publisher(k.scan)
        self.pub_landmarks = svc.publisher(k.landmarks)
        self.pub_collision = svc.publisher(k.collision)
        self.pub_wheels = svc.publisher(k.wheels)
        # the map is the sim's unless a mapping service owns <ns>/map (publish_map = false)
        self.pub_map = svc.publisher(k.map) if cfg.publish_map else None
        self.pub_landmark_map = svc.publisher(k.landmark_map)
        # <ns>/sim/actors only for a world with actors
        self.pub_actors = svc.publisher(k.actors) if len(world.actors) else None

        grid = self.core.occupancy_grid()
        self.map_msg = grid
        self.landmark_map_msg = m.LandmarkMap(
            stamp=0.0, landmarks=[m.Landmark(lm.id, lm.x, lm.y) for lm in world.landmarks])
        if cfg.publish_map:
            svc.queryable(k.map, lambda: self.map_msg)
        svc.queryable(k.landmark_map, lambda: self.landmark_map_msg)

        if world.actors or world.unmapped_polygons or world.unmapped_circles:
            svc.log.info("not on the map: %d unmapped obstacles, %d actors (%s)",
                         len(world.unmapped_polygons) + len(world.unmapped_circles),
                         len(world.actors), ", ".join(a.id for a in world.actors) or "-")
        # polled on every step, not a callback: a stepping loop flat out on a loaded machine
        # starved the executor, and the robot drove a backlog of commands seconds late
        self._cmd = svc.newest(k.cmd_vel, m.Twist)
        self._cmd_stamp: float | None = None
        """The stamp of the last cmd_vel applied (the controller's sim time when it sent it)."""
        self._cmd_moving = False
        self._wait_since: float | None = None
        self._waived_stamp: float | None = None
        self._waits, self._waited_s = 0, 0.0  # in this log window
        x, y, th = self.core.spawn
        svc.log.info("world %s (%s): %d shapes, %d landmarks, map %dx%d at %.3f m; spawn "
                     "(%.2f, %.2f, %.2f); rtf %.2f, seed %d; %s drive", world.name,
                     world.source or "-",
                     len(world.polygons) + len(world.circles), len(world.landmarks), grid.width,
                     grid.height, grid.resolution, x, y, th, cfg.rtf, cfg.seed, cfg.drive)

    # -- one physics step and its outputs ------------------------------------------------------

    def _step(self) -> None:
        core, cfg = self.core, self.svc.config
        stops = core.drive.watchdog_stops
        collision = core.step()
        t = core.time_s
        if core.drive.watchdog_stops != stops:
            self.svc.log.warning("no %s for %.2f s of sim time: stopping the robot (%d times "
                                 "so far)", self.svc.keys.cmd_vel, cfg.body.cmd_timeout_s,
                                 core.drive.watchdog_stops)
        if collision is not None:
            # the command's age says whether the driver was late (a loaded machine at high rtf)
            cmd_age = "none received" if self._cmd_stamp is None else \
                f"stamped {t - self._cmd_stamp:.2f} s of sim time before"
            self.svc.log.warning("contact with %s at (%.2f, %.2f), the robot at %.2f m/s; last "
                                 "%s %s", collision.with_, collision.x, collision.y,
                                 collision.robot_speed_mps, self.svc.keys.cmd_vel, cmd_age)
            self.pub_collision.put(m.Collision(stamp=collision.stamp, x=collision.x,
                                               y=collision.y, with_=collision.with_,
                                               robot_speed=collision.robot_speed_mps))
        if self.pub_actors is not None and core.is_due(ACTORS_RATE_HZ):
            self.pub_actors.put(actors_message(t, core.actors()))
        if core.is_due(cfg.clock_rate_hz):
            self.pub_clock.put(m.Clock(stamp=t))
        if core.is_due(cfg.truth_rate_hz):
            x, y, th = core.truth()
            self.pub_truth.put(m.Pose2D(stamp=t, x=x, y=y, theta=th))
        if core.is_due(cfg.odom.rate_hz):
            o = core.odometry()
            self.pub_odom.put(m.Odometry(stamp=t, x=o.x, y=o.y, theta=o.theta, v=o.v_mps,
                                         w=o.w_radps))
        if core.is_due(cfg.base_controller.state_rate_hz):
            left, right = core.wheel_readings()
            self.pub_wheels.put(m.WheelState(
                stamp=t, left=m.WheelSample(left.setpoint_radps, left.measured_radps, left.effort),
                right=m.WheelSample(right.setpoint_radps, right.measured_radps, right.effort)))
        if cfg.lidar.enabled and core.is_due(cfg.robot.lidar.rate_hz):
            lc = cfg.robot.lidar
            self.pub_scan.put(m.LaserScan(stamp=t, angle_min=lc.angle_min_rad,
                                          angle_increment=core.lidar.angle_increment,
                                          range_min=lc.range_min_m, range_max=lc.range_max_m,
                                          ranges=core.scan()))
        if cfg.landmarks.enabled and core.is_due(cfg.landmarks.rate_hz):
            obs = [m.LandmarkObservation(id=i, range=r, bearing=b)
                   for i, r, b in core.observe_landmarks()]
            self.pub_landmarks.put(m.LandmarkObservations(stamp=t, observations=obs))

    def _apply_command(self) -> None:
        # decode() already rejected NaN/inf and wrong types; the limits are the drive's job
        cmd = self._cmd.take()
        if cmd is not None:
            self.core.command(cmd.v, cmd.w, cmd.stamp)
            self._cmd_stamp = cmd.stamp
            self._cmd_moving = cmd.v != 0.0 or cmd.w != 0.0

    def _driver_late(self, now: float) -> bool:
        """True while the sim should wait for a newer cmd_vel before its next step: the newest
        moves the robot, is stamped (> 0), and is more than max_command_lag_s of sim time old,
        for less than LAG_WAIT_MAX_S of wall time so far."""
        bound, stamp = self.svc.config.max_command_lag_s, self._cmd_stamp
        if bound <= 0.0 or stamp is None or stamp <= 0.0 or not self._cmd_moving \
                or self.core.time_s - stamp <= bound or stamp == self._waived_stamp:
            self._wait_since = None
            return False
        if self._wait_since is None:
            self._wait_since = now
            self._waits += 1
        if now - self._wait_since >= LAG_WAIT_MAX_S:
            self._waived_stamp, self._wait_since = stamp, None  # hung or gone: the watchdog's
            return False
        return True

    # -- the loop ------------------------------------------------------------------------------

    def run(self) -> None:
        svc, core, cfg = self.svc, self.core, self.svc.config
        if self.pub_map is not None:
            self.pub_map.put(self.map_msg)
        self.pub_landmark_map.put(self.landmark_map_msg)
        rtf, dt = cfg.rtf, core.dt_s
        max_debt = max(1, math.ceil(MAX_DEBT_SIM_S / dt))
        wall0, sim0 = time.monotonic(), core.time_s
        win_wall, win_sim, behind = wall0, sim0, False
        while not svc.stopping.is_set():
            now = time.monotonic()
            owed = int((sim0 + (now - wall0) * rtf - core.time_s) / dt + 1e-9)
            if owed > max_debt:
                behind = True
                # forget what cannot be repaid: keep max_debt steps owed as of now, so the sim
                # runs flat out in short batches, with no burst and no pause after it
                sim0, wall0 = core.time_s + max_debt * dt, now
                owed = max_debt
            late = False
            for _ in range(min(owed, MAX_BATCH_STEPS)):
                self._apply_command()
                late = self._driver_late(time.monotonic())
                if late:
                    break
                self._step()
            if now - win_wall >= cfg.lag_log_period_s:
                achieved = (core.time_s - win_sim) / (now - win_wall)
                waited = (f"; waited {self._waited_s:.2f} s for a late {svc.keys.cmd_vel} "
                          f"({self._waits} times: newest stamp over {cfg.max_command_lag_s:g} s "
                          "of sim time old)") if self._waits else ""
                if (behind or self._waits) and achieved < 0.95 * rtf:
                    svc.log.warning("falling behind: achieved real-time factor %.2f of the "
                                    "requested %.2f%s", achieved, rtf, waited)
                win_wall, win_sim, behind = now, core.time_s, False
                self._waits, self._waited_s = 0, 0.0
            if late:
                t = time.monotonic()
                svc.stopping.wait(MIN_SLEEP_S)
                self._waited_s += time.monotonic() - t
            elif owed <= MAX_BATCH_STEPS:
                wait_s = wall0 + (core.time_s + dt - sim0) / rtf - time.monotonic()
                if wait_s > 0:
                    svc.stopping.wait(max(wait_s, MIN_SLEEP_S))


def actors_message(stamp: float, states: list[ActorState]) -> m.Actors:
    return m.Actors(stamp=stamp, actors=[m.Actor(id=a.id, x=a.x, y=a.y, theta=a.theta,
                                                 radius=a.radius_m, vx=a.vx, vy=a.vy)
                                         for a in states])


SPEC = ServiceSpec("sim", SimConfig, SimNode, add_arguments=add_arguments, overrides=overrides,
                   description="navstack sim: the world, the robot, its sensors and the clock")
