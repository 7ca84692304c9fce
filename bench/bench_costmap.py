"""Costmap benchmark: the obstacle + inflation update per lidar scan, incremental vs full.

    .venv/bin/python bench/bench_costmap.py [--scans 150]

For a 400 x 400 map (20 m x 20 m at 0.05 m) and a 2000 x 2000 map (100 m x 100 m), a world of
mapped pillars plus unmapped boxes and 10 walking discs (pedestrians the map does not show) is
scanned by the sim's own lidar model (services.sim.sensors.Lidar: 360 beams, 3.5 m, 1 cm noise,
the numpy caster) from a robot driving a loop at 0.22 m/s, one scan per 0.2 s of its motion.
Each scan goes through `Costmap.on_scan` (mark + ray-trace clear, then the inflation window
re-run); the table gives the median, 95th percentile and maximum wall time per scan, and the
window's mean size. The peer, run on the same scans in the same run, is a full rebuild (the
same layers' distance transform and costs over the whole map after each scan), which is what a
costmap without incremental inflation pays. Targets (issue 13): median <= 2 ms (400 x 400) and
<= 10 ms (2000 x 2000). Lidar casting is outside the timed part. The load average is printed:
the figures depend on what else runs on the machine's 2 cores.

Second table, **scan to plan ready**: the first ``--plans`` scans (default 12) are each
followed by a plan from the robot to a goal 6 m away across the loop, timed as scan update +
what the planner must redo + the search. Before (main's node before this change, called here
as it was): `Planner(grid, config, costmap.obstacle_mask())`, the whole C-space (distance
transform, inflation, padding, components, workspace, and for a table planner its jump
tables) rebuilt from the marks; after: `Planner.apply_window` with the scan's window (the
costmap's passable cells copied), the components relabelled by the query, and for
jps_plus / jps_packed the table-free `jps` run instead (the Path says so). Both run in the same
process on the same scans, alternating scan by scan, each on its own costmap; the node's
other work (the costmap message copy, the log line) is in neither.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.messages import LaserScan  # noqa: E402
from services.planner.config import PlannerConfig  # noqa: E402
from services.planner.core import Planner  # noqa: E402
from services.planner.core import warm_up as warm_up_planner  # noqa: E402
from services.planner.costmap import Costmap, CostmapConfig, warm_up  # noqa: E402
from common.robot import LidarModel  # noqa: E402
from services.sim.sensors import Lidar, NumpyCaster  # noqa: E402
from services.sim.shapes import Circle, box, empty_grid, rasterise, wall_segment  # noqa: E402

RES_M = 0.05


def world(size_m: float, rng: np.random.Generator):
    """(static grid, mapped polygons, mapped circles, unmapped boxes): a walled square with a
    pillar every 2 m and unmapped boxes scattered near the robot's loop."""
    walls = [wall_segment(0, 0, size_m, 0, 0.1), wall_segment(size_m, 0, size_m, size_m, 0.1),
             wall_segment(size_m, size_m, 0, size_m, 0.1), wall_segment(0, size_m, 0, 0, 0.1)]
    pillars = [Circle(x, y, 0.15) for x in np.arange(1.0, size_m, 2.0)
               for y in np.arange(1.0, size_m, 2.0)]
    cx = cy = size_m / 2
    unmapped = [box(cx + rng.uniform(-4, 4), cy + rng.uniform(-4, 4), 0.4, 0.4,
                    rng.uniform(0, math.pi)) for _ in range(8)]
    w = int(round(size_m / RES_M))
    grid = rasterise(empty_grid(-0.0, -0.0, w, w, RES_M), tuple(walls), tuple(pillars))
    return grid, walls, pillars, unmapped


def scans(size_m: float, n: int, seed: int = 0):
    """`n` (scan, pose) pairs along a 3 m radius loop at the map's centre, 10 discs walking."""
    rng = np.random.default_rng(seed)
    grid, walls, pillars, unmapped = world(size_m, rng)
    cfg = LidarModel()
    c = size_m / 2
    walkers = rng.uniform(c - 4, c + 4, size=(10, 2))
    heading = rng.uniform(-math.pi, math.pi, size=10)
    out = []
    dt = 0.2
    for k in range(n):
        a = 0.22 * dt * k / 3.0
        pose = (c + 3.0 * math.cos(a), c + 3.0 * math.sin(a), a + math.pi / 2)
        walkers += 0.8 * dt * np.column_stack((np.cos(heading), np.sin(heading)))
        bounce = np.abs(walkers - c) > 4
        heading = np.where(bounce.any(axis=1), heading + math.pi, heading)
        discs = [Circle(float(x), float(y), 0.25) for x, y in walkers
                 if math.hypot(x - pose[0], y - pose[1]) > 0.4]
        lidar = Lidar(cfg, NumpyCaster(tuple(walls + unmapped), tuple(pillars + discs)),
                      np.random.default_rng(seed + k))
        ranges = lidar.scan(*pose)
        out.append((LaserScan(stamp=k * dt, angle_min=cfg.angle_min_rad,
                              angle_increment=lidar.angle_increment, range_min=cfg.range_min_m,
                              range_max=cfg.range_max_m, ranges=ranges), pose))
    return grid, out


def run(size_m: float, n: int) -> dict[str, float]:
    grid, data = scans(size_m, n)
    cm = Costmap(grid)
    times, areas, changed = [], [], 0
    for scan, pose in data:
        t0 = time.perf_counter()
        window = cm.on_scan(scan, pose)
        times.append(time.perf_counter() - t0)
        if window is not None:
            changed += 1
            areas.append((window[2] - window[0]) * (window[3] - window[1]))
    peer = Costmap(grid)
    full = []
    for scan, pose in data[: max(5, n // 10)]:
        t0 = time.perf_counter()
        peer.on_scan(scan, pose)
        peer._rebuild((0, 0, peer.height, peer.width))
        full.append(time.perf_counter() - t0)
    ms = np.array(times) * 1e3
    return {"cells": grid.width * grid.height, "median": float(np.median(ms)),
            "p95": float(np.percentile(ms, 95)), "max": float(ms.max()),
            "window": float(np.mean(areas)) if areas else 0.0, "changed": changed / n,
            "full": float(np.median(full) * 1e3), "width": grid.width}


def replan(size_m: float, n: int, algorithm: str) -> tuple[dict[str, float], str]:
    """Scan update + planner redo + search, before (rebuild) and after (window in place)."""
    grid, data = scans(size_m, n)
    cfg = PlannerConfig(algorithm=algorithm)
    ccfg = CostmapConfig.for_planner(cfg)
    c = size_m / 2
    goal = (c - 3.0, c)                           # across the loop, 6 m from its start
    cm_old, cm_new = Costmap(grid, ccfg), Costmap(grid, ccfg)
    incremental = Planner(grid, cfg)
    rows: dict[str, list[float]] = {k: [] for k in ("upd_b", "redo_b", "plan_b", "upd_a",
                                                    "redo_a", "plan_a")}
    ran, relabelled = "", 0
    for scan, pose in data:
        t0 = time.perf_counter()                  # before: the rebuild on the marks
        cm_old.on_scan(scan, pose)
        t1 = time.perf_counter()
        rebuilt = Planner(grid, cfg, cm_old.obstacle_mask())
        t2 = time.perf_counter()
        rebuilt.plan(pose[:2], goal)
        t3 = time.perf_counter()
        rows["upd_b"].append(t1 - t0)
        rows["redo_b"].append(t2 - t1)
        rows["plan_b"].append(t3 - t2)
        del rebuilt
        t0 = time.perf_counter()                  # after: the window into the search grid
        window = cm_new.on_scan(scan, pose)
        t1 = time.perf_counter()
        if window is not None:
            r0, c0, r1, c1 = window
            incremental.apply_window(window, cm_new.passable()[r0:r1, c0:c1],
                                     cm_new.obstacle[r0:r1, c0:c1] != 0,
                                     cm_new.clearance_m_in(window))
        t2 = time.perf_counter()
        result = incremental.plan(pose[:2], goal)  # relabels when it outlasts one slice
        t3 = time.perf_counter()
        ran = result.planner
        relabelled += not incremental._labels_stale
        rows["upd_a"].append(t1 - t0)
        rows["redo_a"].append(t2 - t1)
        rows["plan_a"].append(t3 - t2)
    if not np.array_equal(cm_old.obstacle, cm_new.obstacle) or not np.array_equal(
            Planner(grid, cfg, cm_new.obstacle_mask()).blocked, incremental.blocked):
        raise SystemExit("the incremental search grid differs from a rebuild")
    out = {k: float(np.median(v) * 1e3) for k, v in rows.items()}
    out["width"] = grid.width
    out["total_b"] = float(np.median(np.add(np.add(rows["upd_b"], rows["redo_b"]),
                                            rows["plan_b"])) * 1e3)
    out["total_a"] = float(np.median(np.add(np.add(rows["upd_a"], rows["redo_a"]),
                                            rows["plan_a"])) * 1e3)
    out["relabelled"] = relabelled / n
    return out, ran


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scans", type=int, default=150)
    ap.add_argument("--plans", type=int, default=12,
                    help="scans each followed by a plan, per map and algorithm (second table)")
    ap.add_argument("--only-replan", action="store_true", help="skip the first table")
    ap.add_argument("--maps", default="400,2000", help="map widths for the second table")
    ap.add_argument("--algorithms", default="astar,jps_packed",
                    help="default algorithms for the second table")
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    warm_up()
    warm_up_planner()
    if not args.only_replan:
        per_scan(args.scans)
    print(f"\nscan to plan ready (median of {args.plans} scans, each followed by a plan; ms)")
    print(f"{'map':<13}{'algorithm':<12}{'update':>8}{'rebuild':>9}{'search':>8}{'before':>9}"
          f" |{'update':>8}{'window':>8}{'search':>8}{'after':>8}  {'ran':<6}{'relabel':>8}"
          f"{'before/after':>13}")
    for size_m in [int(w) * RES_M for w in args.maps.split(",")]:
        for algorithm in args.algorithms.split(","):
            r, ran = replan(size_m, args.plans, algorithm)
            label = f"{r['width']:.0f} x {r['width']:.0f}"
            print(f"{label:<13}{algorithm:<12}{r['upd_b']:>8.2f}{r['redo_b']:>9.1f}"
                  f"{r['plan_b']:>8.2f}{r['total_b']:>9.1f} |{r['upd_a']:>8.2f}"
                  f"{r['redo_a']:>8.2f}{r['plan_a']:>8.2f}{r['total_a']:>8.2f}  {ran:<6}"
                  f"{r['relabelled']:>8.0%}{r['total_b'] / r['total_a']:>13.1f}")
    print("before: update + Planner rebuilt on the marks + search; after: update + "
          "apply_window + search (`ran`: the search that ran after; `relabel`: share of the "
          "plans whose search outlasted one slice and so relabelled the components)")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


def per_scan(n_scans: int) -> None:
    print(f"\n{'map':<13}{'target':>8}{'median ms':>11}{'p95 ms':>9}{'max ms':>9}"
          f"{'changed':>9}{'window cells':>14}{'full ms':>9}{'full/incr':>10}")
    for size_m, target in ((20.0, 2.0), (100.0, 10.0)):
        r = run(size_m, n_scans)
        label = f"{r['width']} x {r['width']}"
        print(f"{label:<13}{target:>8.1f}{r['median']:>11.3f}{r['p95']:>9.3f}{r['max']:>9.3f}"
              f"{r['changed']:>9.0%}{r['window']:>14.0f}{r['full']:>9.2f}"
              f"{r['full'] / r['median']:>10.1f}")
    print("\nincremental: Costmap.on_scan (mark, ray-trace clear, inflation window); full: the "
          "same scan then the whole map's layers rebuilt (median of the first 10 % of scans)")


if __name__ == "__main__":
    sys.exit(main())
