"""Loop latency and grazes: the controller against the sim's physics with a delayed loop.

    .venv/bin/python bench/bench_latency.py [--world house] [--goals 60] [--seed 2]
        [--lags 0,0 0.15,0.15 0.2,0.2 0.1,0.3 0.24,0.3] [--arc on off]

No processes and no Zenoh: the sim's core (pymunk, the motor drive and its wheel PID, the
LDS-01 lidar at 5 Hz) and the controller's `PathFollower` (regulated pure pursuit, the
collision monitor) in one loop, with the planner's paths between random free cells of the
world's map, one goal after the other. The follower is given the true pose `pose_lag` s old
(what a late localization gives it) and its commands reach the drive `cmd_lag` s after it sent
them (a loaded machine at a high rtf: 50 ms of wall time is 0.3 s of sim time at rtf 6). Each
scan is placed at the true pose of its stamp and put in the robot frame at the pose the
follower steers from, as the controller node does.

Per (pose lag, command lag) and collision-monitor variant: goals that succeeded, contacts
(the sim's own contact events with the static world) and the least clearance of the footprint
to the true geometry (a 5 mm distance transform of the world's shapes, less the footprint
radius: 0 is touching). ``--arc off`` is the monitor before session 6: its stop zone along the
path alone, not also along the commanded arc. The reference is the sim's ground truth; the
goals are drawn uniformly from the map's free cells with the seed, the same for each row.
"""

from __future__ import annotations

import argparse
import collections
import math
import sys
from pathlib import Path

import numpy as np
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from common.robot import RobotModel  # noqa: E402
from services.controller import collision_monitor  # noqa: E402
from services.controller.config import ControllerConfig  # noqa: E402
from services.controller.core import PathFollower  # noqa: E402
from services.controller.obstacles import rotate_points, scan_to_points  # noqa: E402
from services.planner.config import PlannerConfig  # noqa: E402
from services.planner.core import Planner, PlanningError  # noqa: E402
from services.sim.config import SimConfig  # noqa: E402
from services.sim.core import SimCore  # noqa: E402
from services.sim.worlds import load_world  # noqa: E402

FINE_M = 0.005
GOAL_LIMIT_S = 120.0


class PathBandOnly(collision_monitor.CollisionMonitor):
    """The monitor as it was before the commanded-arc stop zone: the path's band alone."""

    def check(self, points, v_mps, path_ahead=None, w_radps=None):  # type: ignore[override]
        return super().check(points, v_mps, path_ahead)


def run(world_name: str, pose_lag: float, cmd_lag: float, goals: int, seed: int, arc: bool
        ) -> dict:
    world = load_world(world_name)
    grid = world.occupancy_grid()
    fine = world.occupancy_grid(resolution_m=FINE_M)
    gap = ndimage.distance_transform_edt(np.asarray(fine.data) == 0) * FINE_M - FINE_M / 2

    core = SimCore(world, SimConfig(drive="motor", seed=seed))
    radius = core.cfg.robot.footprint_radius_m
    planner = Planner(grid, PlannerConfig())
    cfg = ControllerConfig()
    follower = PathFollower(cfg)
    if not arc:
        follower.monitor = PathBandOnly(follower.monitor.config)
    lidar = RobotModel().lidar
    rng = np.random.default_rng(seed)
    free = np.argwhere(np.asarray(grid.data) == 0)

    history: collections.deque = collections.deque()  # (t, true pose)
    pending: collections.deque = collections.deque()  # (t applied, v, w)
    next_tick = next_scan = 0.0
    scan_pose, raw = core.truth(), np.zeros((0, 2))
    out = {"succeeded": 0, "failed": 0, "contacts": 0, "clearance": math.inf}
    for _ in range(goals):
        while True:
            r, c = free[rng.integers(len(free))]
            goal = (grid.origin_x + (c + 0.5) * grid.resolution,
                    grid.origin_y + (r + 0.5) * grid.resolution)
            try:
                plan = planner.plan(core.truth()[:2], goal)
                break
            except PlanningError:
                continue
        follower.set_path(plan.poses)
        started = core.time_s
        while True:
            if core.step() is not None:
                out["contacts"] += 1
            t, pose = core.time_s, core.truth()
            history.append((t, pose))
            while history[0][0] < t - pose_lag - 0.1:
                history.popleft()
            row = int((pose[1] - fine.origin_y) / FINE_M)
            col = int((pose[0] - fine.origin_x) / FINE_M)
            out["clearance"] = min(out["clearance"], float(gap[row, col]) - radius)
            if t >= next_scan:
                next_scan += 1.0 / lidar.rate_hz
                raw = scan_to_points(lidar.angle_min_rad, 2.0 * math.pi / lidar.beams,
                                     lidar.range_min_m, lidar.range_max_m, core.scan())
                scan_pose = pose
            while pending and pending[0][0] <= t:
                core.command(*pending.popleft()[1:])
            if t < next_tick:
                continue
            next_tick += 1.0 / cfg.rate_hz
            pose_t, seen = min(history, key=lambda h: abs(h[0] - (t - pose_lag)))
            world = rotate_points(raw, -scan_pose[2]) + np.asarray(scan_pose[:2])
            at = follower.pose_at(seen, pose_t, t)
            points = rotate_points(world - np.asarray(at[:2]), at[2])
            cmd = follower.compute(seen, t, points, pose_stamp=pose_t)
            pending.append((t + cmd_lag, cmd.v, cmd.w))
            if cmd.state in ("succeeded", "failed"):
                out[cmd.state] += 1
                break
            if t - started > GOAL_LIMIT_S:
                out["failed"] += 1
                follower.clear()
                break
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--world", default="house")
    ap.add_argument("--goals", type=int, default=60)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--lags", nargs="+", default=["0,0", "0.15,0.15", "0.2,0.2", "0.1,0.3",
                                                   "0.24,0.3"],
                    help="pose lag,command lag pairs (s of sim time)")
    ap.add_argument("--arc", nargs="+", choices=("on", "off"), default=["on", "off"])
    args = ap.parse_args(argv)
    print(f"{args.world}: {args.goals} goals from seed {args.seed}, one after the other; "
          "the sim's core and the controller's follower in one loop")
    print(f"{'pose lag s':>10} {'cmd lag s':>9} {'arc':>4} {'succeeded':>9} {'contacts':>8} "
          f"{'least gap m':>11}")
    for pair in args.lags:
        pose_lag, cmd_lag = (float(v) for v in pair.split(","))
        for arc in args.arc:
            r = run(args.world, pose_lag, cmd_lag, args.goals, args.seed, arc == "on")
            print(f"{pose_lag:10.2f} {cmd_lag:9.2f} {arc:>4} {r['succeeded']:5d}/{args.goals:<3d} "
                  f"{r['contacts']:8d} {r['clearance']:11.3f}", flush=True)
    print("least gap: the footprint's least clearance to the world's true shapes over the run "
          "(0: touching); contacts: the sim's contact events with the static world. The "
          "follower's pose_timeout_s (0.25 s) bounds the pose lag it accepts.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
