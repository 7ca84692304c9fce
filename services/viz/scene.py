"""How navstack looks in rerun: decoded messages in, entities on the ``sim_time`` timeline out.

The world is a 3D space, z up, with everything on the floor plane (small z offsets keep layers
from z-fighting): rerun's `GridMap` (an image placed by its lower-left corner and cell size, the
archetype rerun made for occupancy grids) only draws in 3D views, and 2D archetypes do not
mix with it there. Entities (docs/viz.md has the full table):

=============================  =============================================================
``world/map``                  GridMap at (origin_x, origin_y), cell size = resolution
``world/landmarks``            Points3D labelled with their ids
``world/truth``                Transform3D of the ground truth; ``footprint``/``heading`` below
``world/estimate``             Transform3D of the EKF estimate; ``footprint``/``heading`` below
``world/estimate_cov``         LineStrips3D: the 2-sigma ellipse of the position covariance
``world/scan``                 Points3D: lidar returns in the world frame
``world/landmark_rays``        LineStrips3D: robot -> observed landmark (range, bearing)
``world/path``                 LineStrips3D: the planned path
``world/goal``                 Points3D (+ ``world/goal/heading`` Arrows3D when it has one)
``world/trail/truth``          LineStrips3D: the driven trail (``.../estimate`` likewise)
``world/collisions``           Points3D: where the robot touched an obstacle
``plots/v/{cmd,odom}``         Scalars: commanded and measured linear speed (m/s)
``plots/w/{cmd,odom}``         Scalars: commanded and measured angular speed (rad/s)
``plots/loc_error/*``          Scalars: |estimate - truth| (``position_m``, ``heading_rad``)
``plots/planning/plan_ms``     Scalars: planning time of each path (ms)
``plots/nav/distance_m``       Scalars: NavStatus.distance_remaining
``log/nav``                    TextLog: goals, cancels, NavStatus changes, collisions
=============================  =============================================================
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from common import messages as m
from services.viz import core
from services.viz.config import VizConfig
from services.viz.serve import RerunServer

TIMELINE = "sim_time"
HEADING_LENGTH_M = 0.18
ELLIPSE_POINTS = 36
"""Vertices of the covariance ellipse (every 10 degrees): smooth on screen, small on disk."""
MAX_COLLISIONS = 1000
COLUMNS_MIN_ROWS = 16
"""Rows of one entity in one batch from which they go out as one send_columns chunk; fewer are
logged one by one, so rerun's batcher merges them (a chunk per tiny batch would bloat the file
with per-chunk metadata at rtf 1)."""
PLACE_WAIT_S = 0.2
"""How long (sim time) a scan waits for the pose of its own stamp before the nearest is used."""

Z_TRAIL, Z_PATH, Z_SCAN, Z_ROBOT = 0.005, 0.01, 0.015, 0.02

TRUTH_COLOR = (60, 200, 60)
ESTIMATE_COLOR = (40, 120, 255)
PATH_COLOR = (255, 160, 0)
SCAN_COLOR = (230, 40, 40)
LANDMARK_COLOR = (200, 60, 200)
COLLISION_COLOR = (255, 0, 0)


def _xyz(points: np.ndarray, z: float) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 2)
    return np.column_stack([pts, np.full(len(pts), z, dtype=np.float32)])


def blueprint() -> rrb.Blueprint:
    """The default layout: the world from above, the time series beside it."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                origin="world", name="world",
                eye_controls=rrb.EyeControls3D(position=(0.0, -0.5, 9.0),
                                               look_target=(0.0, 0.0, 0.0),
                                               eye_up=(0.0, 0.0, 1.0))),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="plots/v", name="v (m/s)"),
                rrb.TimeSeriesView(origin="plots/w", name="w (rad/s)"),
                rrb.TimeSeriesView(origin="plots/loc_error", name="localization error"),
                rrb.Horizontal(
                    rrb.TimeSeriesView(origin="plots/planning", name="planning time (ms)"),
                    rrb.TimeSeriesView(origin="plots/nav", name="distance remaining (m)"),
                ),
                rrb.TextLogView(origin="log", name="navigation"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


def open_recording(config: VizConfig, recording_id: str | None = None,
                   server: RerunServer | None = None
                   ) -> tuple[rr.RecordingStream, list[str]]:
    """A recording stream with the sinks `config` asks for; and a description of each sink.

    With no sink configured, the recording goes to ``navstack.rrd`` in the working directory.
    `server`: the running ``--serve`` server (services/viz/serve.py) to stream to.
    """
    live = bool(config.viewer_url or server is not None)
    # Only a file: rerun's batcher may hold rows longer, so chunks are bigger and fewer (each
    # chunk carries its own schema; 0.2 s chunks tripled the file at rtf 1). Live: its default.
    batcher = None if live else rr.ChunkBatcherConfig(flush_tick=config.file_chunk_s)
    rec = rr.RecordingStream(config.application_id, recording_id=recording_id,
                             batcher_config=batcher)
    sinks: list = []
    described: list[str] = []
    save_path = config.save_path or ("" if config.has_sink else "navstack.rrd")
    if save_path:
        # No footer: rerun's FileSink otherwise keeps a manifest row per chunk in memory for
        # the whole run, to write it at the end (rerun issue 12623): about 4 KB a chunk, some
        # 40 MB per 15 min of sim at rtf 8, the soak's steady viz growth. The file is a valid
        # .rrd without it; `rerun rrd optimize` adds one afterwards.
        sinks.append(rr.FileSink(save_path, write_footer=False))
        described.append(f"saving to {save_path}" + ("" if config.save_path
                                                     else " (no sink given: the default)"))
    if config.viewer_url:
        sinks.append(rr.GrpcSink(config.viewer_url))
        described.append(f"streaming to the viewer at {config.viewer_url}")
    if server is not None:
        sinks.append(rr.GrpcSink(server.grpc_uri))
        where = ("every interface" if server.bind in ("0.0.0.0", "::") else server.bind)
        described.append(f"serving gRPC at {server.grpc_uri} and the web viewer at "
                         f"{server.web_url} (bound to {where})")
    rec.set_sinks(*sinks, default_blueprint=blueprint())
    return rec, described


@dataclass
class _Waiting:
    """Something to place in the world once the pose of its stamp is known (scan, rays)."""

    stamp: float
    draw: Callable[[core.StampedPose], None]


class _Columns:
    """High-rate rows (scalars, poses, ellipses) gathered over one batch of the logging thread.

    At the end of the batch, an entity with many rows goes out as one ``send_columns`` chunk
    (under load the batches grow, and rerun's per-call Python cost, not the data, is what
    costs); an entity with a few rows is logged row by row, so rerun's batcher merges them over
    time instead of writing a tiny chunk, with its own schema, per batch.
    """

    def __init__(self) -> None:
        self.scalars: dict[str, tuple[list[float], list[float]]] = {}
        self.poses: dict[str, tuple[list[float], list[tuple[float, float, float]]]] = {}
        self.strips: dict[str, tuple[list[float], list[np.ndarray]]] = {}

    def scalar(self, entity: str, stamp: float, value: float) -> None:
        times, values = self.scalars.setdefault(entity, ([], []))
        times.append(stamp)
        values.append(value)

    def pose(self, entity: str, stamp: float, x: float, y: float, theta: float) -> None:
        times, values = self.poses.setdefault(entity, ([], []))
        times.append(stamp)
        values.append((x, y, theta))

    def strip(self, entity: str, stamp: float, points: np.ndarray) -> None:
        times, values = self.strips.setdefault(entity, ([], []))
        times.append(stamp)
        values.append(points)

    def send(self, rec: rr.RecordingStream) -> None:
        for entity, (times, values) in self.scalars.items():
            v = np.asarray(values, dtype=float)
            _send(rec, entity, times, lambda: rr.Scalars.columns(scalars=v),
                  lambda: [rr.Scalars(x) for x in v])
        for entity, (times, poses) in self.poses.items():
            p = np.asarray(poses, dtype=float)
            half = 0.5 * p[:, 2]
            zero = np.zeros_like(half)
            quat = np.column_stack([zero, zero, np.sin(half), np.cos(half)])  # xyzw, yaw about z
            trans = np.column_stack([p[:, 0], p[:, 1], np.full(len(p), Z_ROBOT)])
            _send(rec, entity, times,
                  lambda: rr.Transform3D.columns(translation=trans, quaternion=quat),
                  lambda: [rr.Transform3D(translation=t, quaternion=q)
                           for t, q in zip(trans, quat)])
        for entity, (times, strips) in self.strips.items():
            _send(rec, entity, times, lambda: rr.LineStrips3D.columns(strips=strips),
                  lambda: [rr.LineStrips3D([s]) for s in strips])
        self.scalars.clear()
        self.poses.clear()
        self.strips.clear()


def _send(rec: rr.RecordingStream, entity: str, times: list[float],
          columns: Callable[[], Any], rows: Callable[[], list[Any]]) -> None:
    if len(times) >= COLUMNS_MIN_ROWS:
        rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                         columns=columns())
    else:
        for t, row in zip(times, rows()):
            rec.set_time(TIMELINE, duration=t)
            rec.log(entity, row)


class Scene:
    """Turns decoded navstack messages into rerun entities; owns the drawing state.

    One thread only (the node's logging thread) calls it. Each ``on_<message>`` takes the
    message and the sim time to log it at (its stamp; the latest clock for Goal and Cancel).
    High-rate data is buffered: call `flush()` after each batch (and before reading a file).
    """

    def __init__(self, rec: rr.RecordingStream, config: VizConfig) -> None:
        self.rec = rec
        self.config = config
        self.now: float = 0.0
        self.errors = core.ErrorMatcher(config.history_s, config.match_max_dt_s)
        self.estimates = core.PoseHistory(config.history_s)
        self.trails = {
            "truth": core.Trail(config.trail_min_step_m, config.trail_max_points,
                                config.trail_period_s),
            "estimate": core.Trail(config.trail_min_step_m, config.trail_max_points,
                                   config.trail_period_s),
        }
        self._gates = {name: core.RateGate(config.pose_period_s)
                       for name in ("truth", "estimate", "odom", "loc_error", "wheels")}
        self._waiting: deque[_Waiting] = deque(maxlen=8)
        self._collisions: deque[tuple[float, float]] = deque(maxlen=MAX_COLLISIONS)
        self._last_status: tuple[str, str, str] | None = None
        self.counts: dict[str, int] = {}
        self._columns = _Columns()
        self._log_static()

    def flush(self) -> None:
        """Send the buffered high-rate rows (one call per entity)."""
        self._columns.send(self.rec)

    # -- helpers -------------------------------------------------------------------------------

    def _at(self, stamp: float) -> None:
        self.rec.set_time(TIMELINE, duration=stamp)

    def _count(self, what: str) -> None:
        self.counts[what] = self.counts.get(what, 0) + 1

    def footprint_outline(self) -> np.ndarray:
        """The robot's footprint ([robot] footprint_radius_m) as a closed 3D polyline."""
        return _xyz(core.circle(self.config.robot.footprint_radius_m), 0.0)

    def _log_static(self) -> None:
        rec = self.rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        outline = self.footprint_outline()
        for name, color in (("truth", TRUTH_COLOR), ("estimate", ESTIMATE_COLOR)):
            rec.log(f"world/{name}/footprint", rr.LineStrips3D([outline], colors=[color],
                                                               radii=0.004), static=True)
            rec.log(f"world/{name}/heading",
                    rr.Arrows3D(vectors=[(HEADING_LENGTH_M, 0.0, 0.0)], colors=[color],
                                radii=0.008), static=True)
        for path, name in (("plots/v/cmd", "v cmd_vel"), ("plots/v/odom", "v odom"),
                           ("plots/w/cmd", "w cmd_vel"), ("plots/w/odom", "w odom"),
                           ("plots/loc_error/position_m", "position error (m)"),
                           ("plots/loc_error/heading_rad", "heading error (rad)"),
                           ("plots/nav/distance_m", "distance remaining (m)")):
            rec.log(path, rr.SeriesLines(names=name), static=True)
        rec.log("world/estimate_cov", rr.LineStrips3D.from_fields(colors=[ESTIMATE_COLOR],
                                                                  radii=0.004), static=True)
        rec.log("plots/planning/plan_ms", rr.SeriesPoints(names="plan time (ms)", markers="circle",
                                                          marker_sizes=4.0), static=True)

    def _text(self, stamp: float, text: str, level: str = "INFO") -> None:
        self._at(stamp)
        self.rec.log("log/nav", rr.TextLog(text, level=level))

    # -- placing things at the robot's pose ----------------------------------------------------

    def _sources(self) -> list[core.PoseHistory]:
        first, second = self.estimates, self.errors.truth
        return [second, first] if self.config.scan_pose == "truth" else [first, second]

    def _worth_waiting(self, stamp: float) -> bool:
        """Whether the preferred pose of this very stamp may still be on its way."""
        first = self._sources()[0]
        return bool(len(first)) and first.latest is not None and first.latest.stamp < stamp \
            and self.now - stamp < PLACE_WAIT_S

    def _pose_for(self, stamp: float) -> core.StampedPose | None:
        """The pose that places data stamped `stamp`: the preferred source, else the other."""
        for history in self._sources():
            pose = history.nearest(stamp, self.config.match_max_dt_s)
            if pose is not None:
                return pose
        return None

    def _place(self, stamp: float, draw: Callable[[core.StampedPose], None]) -> None:
        if len(self._waiting) == self._waiting.maxlen:
            self._count("unplaced")
        self._waiting.append(_Waiting(stamp, draw))
        self._drain_waiting()

    def _drain_waiting(self) -> None:
        while self._waiting and not self._worth_waiting(self._waiting[0].stamp):
            item = self._waiting.popleft()
            pose = self._pose_for(item.stamp)
            if pose is None:
                self._count("unplaced")
                continue
            item.draw(pose)

    def _advance(self, stamp: float) -> None:
        if stamp > self.now or stamp < self.now - core.RESTART_JUMP_S:
            self.now = stamp

    # -- the messages --------------------------------------------------------------------------

    def on_map(self, grid: m.OccupancyGrid, stamp: float) -> None:
        self._at(stamp)
        image = core.grid_image(grid.data)
        self.rec.log("world/map", rr.GridMap(
            data=image.tobytes(),
            format=rr.components.ImageFormat(width=grid.width, height=grid.height,
                                             color_model="L", channel_datatype="U8"),
            cell_size=grid.resolution,
            translation=(grid.origin_x, grid.origin_y, 0.0),
            colormap=rr.components.Colormap.RvizMap))

    def on_landmark_map(self, lm: m.LandmarkMap, stamp: float) -> None:
        self._at(stamp)
        pts = np.array([(l.x, l.y) for l in lm.landmarks], dtype=float).reshape(-1, 2)
        self.rec.log("world/landmarks", rr.Points3D(
            _xyz(pts, Z_ROBOT), radii=0.05, colors=[LANDMARK_COLOR],
            labels=[str(l.id) for l in lm.landmarks], show_labels=True))

    def _robot(self, name: str, pose: core.StampedPose) -> None:
        self._columns.pose(f"world/{name}", pose.stamp, pose.x, pose.y, pose.theta)

    def _trail(self, name: str, pose: core.StampedPose) -> None:
        trail = self.trails[name]
        if trail.add(pose.stamp, pose.x, pose.y) and trail.due(pose.stamp) and len(trail) > 1:
            self._at(pose.stamp)
            color = TRUTH_COLOR if name == "truth" else ESTIMATE_COLOR
            self.rec.log(f"world/trail/{name}", rr.LineStrips3D(
                [_xyz(trail.points(), Z_TRAIL)], colors=[color], radii=0.006))

    def _loc_errors(self, errors: list[core.LocalizationError]) -> None:
        for err in errors:
            if self._gates["loc_error"].allow(err.stamp):
                self._columns.scalar("plots/loc_error/position_m", err.stamp, err.position_m)
                self._columns.scalar("plots/loc_error/heading_rad", err.stamp, err.heading_rad)

    def on_truth(self, msg: m.Pose2D, stamp: float) -> None:
        pose = core.StampedPose(msg.stamp, msg.x, msg.y, msg.theta)
        self._advance(pose.stamp)
        self._loc_errors(self.errors.add_truth(pose))
        if self._gates["truth"].allow(pose.stamp):
            self._robot("truth", pose)
        self._trail("truth", pose)
        self._drain_waiting()

    def on_pose(self, msg: m.PoseWithCovariance, stamp: float) -> None:
        pose = core.StampedPose(msg.stamp, msg.x, msg.y, msg.theta)
        self._advance(pose.stamp)
        self.estimates.add(pose)
        self._loc_errors(self.errors.add_estimate(pose))
        if self._gates["estimate"].allow(pose.stamp):
            self._robot("estimate", pose)
            ellipse = core.covariance_ellipse(msg.x, msg.y, np.asarray(msg.cov), n_sigma=2.0,
                                              n_points=ELLIPSE_POINTS)
            self._columns.strip("world/estimate_cov", msg.stamp, _xyz(ellipse, Z_ROBOT))
        self._trail("estimate", pose)
        self._drain_waiting()

    def on_initialpose(self, msg: m.Pose2D, stamp: float) -> None:
        self._text(msg.stamp, f"initial pose ({msg.x:.2f}, {msg.y:.2f}, {msg.theta:.2f} rad)")

    def on_odom(self, msg: m.Odometry, stamp: float) -> None:
        self._advance(msg.stamp)
        if self._gates["odom"].allow(msg.stamp):
            self._columns.scalar("plots/v/odom", msg.stamp, msg.v)
            self._columns.scalar("plots/w/odom", msg.stamp, msg.w)

    def on_wheels(self, msg: m.WheelState, stamp: float) -> None:
        """Each wheel's PID as time series: set-point against measured speed, and effort."""
        self._advance(msg.stamp)
        if self._gates["wheels"].allow(msg.stamp):
            for side, w in (("left", msg.left), ("right", msg.right)):
                self._columns.scalar(f"plots/wheels/{side}/setpoint", msg.stamp, w.setpoint)
                self._columns.scalar(f"plots/wheels/{side}/measured", msg.stamp, w.measured)
                self._columns.scalar(f"plots/wheels/{side}/effort", msg.stamp, w.effort)

    def on_cmd_vel(self, msg: m.Twist, stamp: float) -> None:
        self._columns.scalar("plots/v/cmd", msg.stamp, msg.v)
        self._columns.scalar("plots/w/cmd", msg.stamp, msg.w)

    def on_scan(self, scan: m.LaserScan, stamp: float) -> None:
        self._advance(scan.stamp)

        def draw(pose: core.StampedPose) -> None:
            pts = core.scan_to_world(scan.ranges, scan.angle_min, scan.angle_increment,
                                     scan.range_min, scan.range_max, pose.x, pose.y, pose.theta)
            self._at(scan.stamp)
            self.rec.log("world/scan", rr.Points3D(_xyz(pts, Z_SCAN), radii=0.015,
                                                   colors=[SCAN_COLOR]))

        self._place(scan.stamp, draw)

    def on_landmarks(self, obs: m.LandmarkObservations, stamp: float) -> None:
        self._advance(obs.stamp)

        def draw(pose: core.StampedPose) -> None:
            strips = []
            for o in obs.observations:
                a = pose.theta + o.bearing
                strips.append([(pose.x, pose.y, Z_SCAN),
                               (pose.x + o.range * math.cos(a), pose.y + o.range * math.sin(a),
                                Z_SCAN)])
            self._at(obs.stamp)
            self.rec.log("world/landmark_rays", rr.LineStrips3D(
                strips, colors=[LANDMARK_COLOR], radii=0.003))

        self._place(obs.stamp, draw)

    def on_path(self, path: m.Path, stamp: float) -> None:
        self._at(path.stamp)
        self.rec.log("world/path", rr.LineStrips3D([_xyz(path.poses, Z_PATH)],
                                                   colors=[PATH_COLOR], radii=0.012,
                                                   labels=[path.goal_id]))
        self.rec.log("plots/planning/plan_ms", rr.Scalars(path.plan_ms))
        self.rec.log("log/nav", rr.TextLog(
            f"path for {path.goal_id}: {path.planner}/{path.heuristic}, {len(path.poses)} poses, "
            f"{path.length:.2f} m, {path.expanded} nodes expanded in {path.plan_ms:.1f} ms"))

    def on_goal(self, goal: m.Goal, stamp: float) -> None:
        self._at(stamp)
        self.rec.log("world/goal", rr.Points3D([(goal.x, goal.y, Z_ROBOT)], radii=0.06,
                                               colors=[PATH_COLOR],
                                               labels=[goal.id or "goal"]))
        if goal.theta is not None:
            self.rec.log("world/goal/heading", rr.Arrows3D(
                origins=[(goal.x, goal.y, Z_ROBOT)],
                vectors=[(HEADING_LENGTH_M * math.cos(goal.theta),
                          HEADING_LENGTH_M * math.sin(goal.theta), 0.0)],
                colors=[PATH_COLOR], radii=0.01))
        else:
            self.rec.log("world/goal/heading", rr.Clear(recursive=False))
        heading = "any heading" if goal.theta is None else f"heading {goal.theta:.2f} rad"
        self.rec.log("log/nav", rr.TextLog(
            f"goal {goal.id or '(unnamed)'} at ({goal.x:.2f}, {goal.y:.2f}), {heading}"))

    def on_cancel(self, cancel: m.Cancel, stamp: float) -> None:
        self._text(stamp, f"cancel {cancel.id or 'the active goal'}", level="WARN")

    def on_nav_status(self, st: m.NavStatus, stamp: float) -> None:
        self._columns.scalar("plots/nav/distance_m", st.stamp, st.distance_remaining)
        self._at(st.stamp)
        key = (st.goal_id, st.state, st.reason)
        if key != self._last_status:  # 2 Hz repeats while active would drown the log
            self._last_status = key
            level = "ERROR" if st.state in (m.NavState.REJECTED, m.NavState.NO_PATH,
                                            m.NavState.FAILED) else "INFO"
            reason = f": {st.reason}" if st.reason else ""
            self.rec.log("log/nav", rr.TextLog(f"{st.goal_id} {st.state}{reason}", level=level))

    def on_collision(self, c: m.Collision, stamp: float) -> None:
        self._collisions.append((c.x, c.y))
        self._at(c.stamp)
        self.rec.log("world/collisions", rr.Points3D(
            _xyz(np.array(self._collisions), Z_ROBOT), radii=0.04, colors=[COLLISION_COLOR]))
        self.rec.log("log/nav", rr.TextLog(f"collision at ({c.x:.2f}, {c.y:.2f})",
                                           level="WARN"))

    def flush_waiting(self) -> None:
        """Place whatever still waits for a pose (at stop): nearest pose, or drop it."""
        while self._waiting:
            item = self._waiting.popleft()
            pose = self._pose_for(item.stamp)
            if pose is not None:
                item.draw(pose)
