"""Benchmark of the mapping core, per world: scan insertion, scan matching, and the map an
exploration builds, against the sim's ground truth.

    python bench/bench_mapping.py [--worlds house paper turtlebot3_world] [--match-scans 30]

For each world the robot explores on the cores alone (no processes): scans from the sim's own
lidar model (`services.sim.sensors.Lidar`, seeded), goals from `services.mapping.explore`,
paths from the planner core, a scan every 0.15 m along each path, until no reachable frontier is
left. Then, on the scans that exploration took:

1. Insertion, ms per 360-beam scan: `LogOddsMap.insert` (all beams at once in numpy), with and
   without the virtual beams that clear the space between diverging beams, beside the
   textbook peer, a per-beam Bresenham walk in plain Python with the same update rule
   (PythonRobotics' lidar-to-grid style); ratio peer / ours without filling (the same work),
   and how many known cells the two classify alike. The budget is the 200 ms between two
   LDS-01 scans.
2. Matching, ms per scan and position error, from priors perturbed by (0.05 m, 3 deg): the
   coarse-to-fine correlative search (`core.match`) beside the exhaustive search of the same
   window at the refined step (the peer it approximates); ratio peer / ours.
3. Maps: agreement of the known cells with the ground truth (rasterised at the map's cell size)
   after exploration with exact poses, and after re-inserting the same scans from noisy poses
   (0.05 m, 3 deg) plainly and with scan matching; the fraction of the reachable free area
   known, goals, distance driven.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.messages import OccupancyGrid  # noqa: E402
from services.mapping.config import MappingConfig  # noqa: E402
from services.mapping.core import (LogOddsMap, Mapper, _transform, match,  # noqa: E402
                                   scan_points)
from services.mapping import quality  # noqa: E402
from services.mapping.offline import explore_offline  # noqa: E402
from services.planner.core import Planner  # noqa: E402
from common.robot import LidarModel  # noqa: E402
from services.sim.sensors import Lidar, NumpyCaster  # noqa: E402
from services.sim.worlds import load_world  # noqa: E402

RANGE_MIN, RANGE_MAX = 0.12, 3.5
NOISE = (0.05, math.radians(3.0))


def explore(world_name: str, seed: int = 3) -> dict:
    world = load_world(world_name)
    lidar = Lidar(LidarModel(), NumpyCaster(world.polygons, world.circles),
                  np.random.default_rng(seed))
    mapper = Mapper(MappingConfig(match_enabled=False))
    run = explore_offline(world.spawn, mapper, lidar,
                          lambda grid, a, b: Planner(grid).plan(a, b).poses, max_goals=60,
                          range_min_m=RANGE_MIN, range_max_m=RANGE_MAX)
    return {"world": world, "mapper": mapper, "poses": run.poses, "scans": run.scans,
            "angles": lidar.angles, "goals": run.goals, "driven_m": run.driven_m}


def agreement(truth: OccupancyGrid, grid: OccupancyGrid) -> float:
    return quality.agreement(truth, grid)[0]


def reachable_known(truth: OccupancyGrid, grid: OccupancyGrid, spawn: tuple) -> float:
    return quality.reachable_known_fraction(truth, grid, (spawn[0], spawn[1]))


def same_cells(a: LogOddsMap, b: LogOddsMap) -> float:
    """Fraction of the cells known in either map that have the same class in both (compared
    on the world's cell lattice, whatever each array's bounds)."""
    ga, gb = a.to_grid(), b.to_grid()
    ka, kb = {}, {}
    for g, out in ((ga, ka), (gb, kb)):
        r0 = round(g.origin_y / g.resolution)
        c0 = round(g.origin_x / g.resolution)
        rows, cols = np.nonzero(g.data >= 0)
        out.update(zip(zip((rows + r0).tolist(), (cols + c0).tolist()),
                       g.data[rows, cols].tolist()))
    cells = set(ka) | set(kb)
    return sum(ka.get(c, -1) == kb.get(c, -1) for c in cells) / max(len(cells), 1)


# -- the insertion peer: one beam at a time, Bresenham, plain Python -----------------------------

def insert_bresenham(grid: LogOddsMap, ranges: np.ndarray, angles: np.ndarray, pose: tuple
                     ) -> None:
    cfg = grid.config
    res = grid.resolution
    x, y, th = pose
    r0, c0 = math.floor(y / res), math.floor(x / res)
    free: set[tuple[int, int]] = set()
    occ: set[tuple[int, int]] = set()
    for r, a in zip(ranges.tolist(), angles.tolist()):
        if r != r or r < RANGE_MIN:
            continue
        hit = math.isfinite(r)
        reach = (min(r, RANGE_MAX) - cfg.free_margin_m) if hit else RANGE_MAX
        ex, ey = x + reach * math.cos(th + a), y + reach * math.sin(th + a)
        r1, c1 = math.floor(ey / res), math.floor(ex / res)
        dr, dc = abs(r1 - r0), abs(c1 - c0)
        sr, sc = (1 if r1 > r0 else -1), (1 if c1 > c0 else -1)
        err = dc - dr
        rr, cc = r0, c0
        while True:
            free.add((rr, cc))
            if rr == r1 and cc == c1:
                break
            e2 = 2 * err
            if e2 > -dr:
                err -= dr
                cc += sc
            if e2 < dc:
                err += dc
                rr += sr
        if hit:
            d = r + cfg.hit_depth_m
            occ.add((math.floor((y + d * math.sin(th + a)) / res),
                     math.floor((x + d * math.cos(th + a)) / res)))
    cells = free | occ
    rows = [c[0] for c in cells]
    cols = [c[1] for c in cells]
    grid._ensure(min(rows), max(rows), min(cols), max(cols))
    lo = grid.log_odds
    for rr, cc in free - occ:
        lo[rr - grid.row0, cc - grid.col0] += cfg.miss_log_odds
    for rr, cc in occ:
        lo[rr - grid.row0, cc - grid.col0] += cfg.hit_log_odds
    np.clip(lo, cfg.min_log_odds, cfg.max_log_odds, out=lo)
    grid.scans += 1


# -- the matching peer: the whole window at the refined step --------------------------------------

def match_exhaustive(grid: LogOddsMap, ranges: np.ndarray, angles: np.ndarray, prior: tuple
                     ) -> tuple[float, float, float]:
    cfg = grid.config
    res = grid.resolution
    pts = scan_points(ranges, angles, RANGE_MIN, RANGE_MAX, cfg.match_max_points,
                      cfg.hit_depth_m)
    reach = float(np.hypot(pts[:, 0], pts[:, 1]).max()) + cfg.match_window_xy_m + 0.15
    field, r0, c0, _ = grid.likelihood_field(prior[0], prior[1], reach)
    scale = 2 ** cfg.match_refine_levels
    sxy, sth = cfg.match_step_xy_m / scale, cfg.match_step_theta_rad / scale
    nxy = int(cfg.match_window_xy_m / sxy)
    nth = int(cfg.match_window_theta_rad / sth)
    dxy, dth = np.arange(-nxy, nxy + 1) * sxy, np.arange(-nth, nth + 1) * sth
    h, w = field.shape
    best, best_score = prior, -1.0
    for t in dth:
        rot = _transform(pts, np.array([[prior[0], prior[1], prior[2] + t]]))[0]
        cols = np.floor((rot[None, :, 0] + dxy[:, None]) / res).astype(np.int64) - c0
        rows = np.floor((rot[None, :, 1] + dxy[:, None]) / res).astype(np.int64) - r0
        ok = ((cols >= 0) & (cols < w))[:, None, :] & ((rows >= 0) & (rows < h))[None, :, :]
        vals = field[np.clip(rows, 0, h - 1)[None, :, :], np.clip(cols, 0, w - 1)[:, None, :]]
        scores = np.where(ok, vals, 0.0).mean(axis=-1)
        i, j = np.unravel_index(int(np.argmax(scores)), scores.shape)
        if scores[i, j] > best_score:
            best_score = float(scores[i, j])
            best = (prior[0] + dxy[i], prior[1] + dxy[j], prior[2] + t)
    return best


def rebuild(run: dict, matched: bool, seed: int = 11) -> tuple[Mapper, float]:
    rng = np.random.default_rng(seed)
    mapper = Mapper(MappingConfig(match_enabled=matched))
    errs = []
    for i, (pose, scan) in enumerate(zip(run["poses"], run["scans"])):
        prior = pose if i < 4 else (pose[0] + rng.normal() * NOISE[0],
                                    pose[1] + rng.normal() * NOISE[0],
                                    pose[2] + rng.normal() * NOISE[1])
        res = mapper.add_scan(scan, run["angles"], prior, RANGE_MIN, RANGE_MAX)
        errs.append(math.hypot(res.pose[0] - pose[0], res.pose[1] - pose[1]))
    return mapper, float(np.mean(errs))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--worlds", nargs="+", default=["house", "paper", "turtlebot3_world"])
    parser.add_argument("--match-scans", type=int, default=30,
                        help="scans timed for matching (default: %(default)s)")
    parser.add_argument("--insert-scans", type=int, default=60,
                        help="scans timed for insertion (default: %(default)s)")
    args = parser.parse_args()

    rows_ins, rows_match, rows_map = [], [], []
    for name in args.worlds:
        t0 = time.perf_counter()
        run = explore(name)
        explore_s = time.perf_counter() - t0
        poses, scans, angles = run["poses"], run["scans"], run["angles"]
        idx = np.linspace(0, len(scans) - 1, min(args.insert_scans, len(scans))).astype(int)

        timings = []
        maps = []
        for fill in (True, False):
            ours = LogOddsMap(MappingConfig(fill_between_beams=fill))
            t = time.perf_counter()
            for i in idx:
                ours.insert(scans[i], angles, poses[i], RANGE_MIN, RANGE_MAX)
            timings.append((time.perf_counter() - t) / len(idx) * 1e3)
            maps.append(ours)
        peer = LogOddsMap(MappingConfig(fill_between_beams=False))
        t = time.perf_counter()
        for i in idx:
            insert_bresenham(peer, scans[i], angles, poses[i])
        ins_peer = (time.perf_counter() - t) / len(idx) * 1e3
        rows_ins.append((name, timings[0], timings[1], ins_peer, same_cells(maps[1], peer)))

        rng = np.random.default_rng(5)
        built = run["mapper"].map
        midx = np.linspace(4, len(scans) - 1, min(args.match_scans, len(scans) - 4)).astype(int)
        t_ours = t_peer = 0.0
        e_prior, e_ours, e_peer = [], [], []
        for i in midx:
            x, y, th = poses[i]
            prior = (x + rng.normal() * NOISE[0], y + rng.normal() * NOISE[0],
                     th + rng.normal() * NOISE[1])
            t = time.perf_counter()
            res = match(built, scans[i], angles, prior, RANGE_MIN, RANGE_MAX)
            t_ours += time.perf_counter() - t
            t = time.perf_counter()
            best = match_exhaustive(built, scans[i], angles, prior)
            t_peer += time.perf_counter() - t
            e_prior.append(math.hypot(prior[0] - x, prior[1] - y))
            e_ours.append(math.hypot(res.pose[0] - x, res.pose[1] - y))
            e_peer.append(math.hypot(best[0] - x, best[1] - y))
        n = len(midx)
        rows_match.append((name, t_ours / n * 1e3, t_peer / n * 1e3, np.mean(e_prior),
                           np.mean(e_ours), np.mean(e_peer)))

        res_m = run["mapper"].config.resolution_m
        truth = run["world"].occupancy_grid(resolution_m=None if run["world"].base_map
                                             is not None else res_m)
        plain, plain_err = rebuild(run, matched=False)
        matched, matched_err = rebuild(run, matched=True)
        grid = run["mapper"].to_grid()
        rows_map.append((name, agreement(truth, grid), agreement(truth, plain.to_grid()),
                         agreement(truth, matched.to_grid()), plain_err, matched_err,
                         reachable_known(truth, grid, run["world"].spawn), run["goals"],
                         run["driven_m"], len(scans), explore_s))

    print("1. Scan insertion, ms per 360-beam scan (budget: 200 ms between scans); the peer "
          "walks each beam alone, without filling between beams")
    print(f"{'world':<18}{'numpy + fill':>13}{'numpy':>9}{'Bresenham loop':>16}"
          f"{'ratio loop/numpy':>18}{'same cells':>12}")
    for name, a, b, c, same in rows_ins:
        print(f"{name:<18}{a:>13.2f}{b:>9.2f}{c:>16.2f}{c / b:>18.1f}{same:>12.4f}")
    print()
    print(f"2. Scan matching from priors off by N(0, {NOISE[0]} m) and N(0, 3 deg): ms per scan "
          "and mean position error (m)")
    print(f"{'world':<18}{'coarse-to-fine':>15}{'exhaustive':>12}{'ratio':>8}"
          f"{'err prior':>11}{'err ours':>10}{'err exh.':>10}")
    for name, a, b, ep, eo, ee in rows_match:
        print(f"{name:<18}{a:>15.2f}{b:>12.2f}{b / a:>8.1f}{ep:>11.3f}{eo:>10.3f}{ee:>10.3f}")
    print()
    print("3. Maps after exploration on the cores: agreement of known cells with the ground "
          "truth")
    print(f"{'world':<18}{'exact poses':>12}{'noisy plain':>13}{'noisy matched':>15}"
          f"{'err plain':>11}{'err matched':>13}{'reach. known':>14}{'goals':>7}"
          f"{'driven m':>10}{'scans':>7}{'wall s':>8}")
    for (name, a, p, mt, ep, em, rk, goals, driven, n, secs) in rows_map:
        print(f"{name:<18}{a:>12.4f}{p:>13.4f}{mt:>15.4f}{ep:>11.3f}{em:>13.3f}{rk:>14.3f}"
              f"{goals:>7d}{driven:>10.1f}{n:>7d}{secs:>8.1f}")


if __name__ == "__main__":
    main()
