"""Controller benchmark: the navstack follower against two peers on the same paths.

    python bench/bench_controller.py

Peers, all the same `PathFollower` code with different settings:

* navstack   -- the defaults (regulated pure pursuit, carrot capped at corners);
* nav2-rpp   -- Nav2's RPP defaults where they differ (min turning radius 0.9 m, linear approach
                over 0.6 m), no corner cap (the carrot cuts corners, as in Nav2);
* pure-pp    -- classic pure pursuit: fixed 0.3 m lookahead, no curvature/approach/corner
                regulation (still rotates in place when the path is behind, else it cannot start).

The robot is a unicycle with the sim's acceleration limits (2.5 m/s^2, 3.2 rad/s^2, 5 ms steps)
and one control period of command latency. For each path: time to goal, driven length over path
length, the largest distance from the path (corner cutting: how close it comes to the obstacle a
planner's vertex grazes), and ratios against navstack. Last, the cost of one `compute` call.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.geometry import wrap_angle  # noqa: E402
from services.controller.config import ControllerConfig  # noqa: E402
from services.controller.core import PathFollower, PolylinePath  # noqa: E402
from services.controller.rpp import RppConfig  # noqa: E402

BASE = ControllerConfig()
RPP = RppConfig()
"""The peers differ in RPP's own table ([controller.rpp]) alone."""
PEERS = {
    "navstack": BASE,
    "nav2-rpp": replace(BASE, tables={"rpp": replace(
        RPP, corner_angle_rad=3.1, min_turning_radius_m=0.9, approach_distance_m=0.6,
        approach_profile="linear")}),
    "pure-pp": replace(BASE, tables={"rpp": replace(
        RPP, corner_angle_rad=3.1, lookahead_time_s=0.0, lookahead_m=0.3,
        min_turning_radius_m=1e-3, approach_distance_m=0.0)}),
}

PATHS = {
    "straight 3 m": [(0.0, 0.0), (3.0, 0.0)],
    "L 1.5+1.5 m": [(0.0, 0.0), (1.5, 0.0), (1.5, 1.5)],
    "zigzag": [(0.0, 0.0), (1.0, 0.5), (1.5, -0.3), (2.5, 0.2)],
    "pillar slalom": [(0.0, 0.0), (0.55, 0.0), (1.1, 0.55), (1.65, 0.55), (2.2, 0.0),
                      (2.75, 0.0)],
    "U-turn": [(0.0, 0.0), (1.5, 0.0), (1.5, 0.4), (0.0, 0.4)],
    "arc r=1 m": [(math.sin(a), 1.0 - math.cos(a)) for a in np.linspace(0.0, math.pi, 60)],
}


def drive(cfg: ControllerConfig, path: list[tuple[float, float]], t_max_s: float = 120.0
          ) -> dict[str, float]:
    f = PathFollower(cfg)
    f.set_path(np.array(path, dtype=float))
    poly = PolylinePath(np.array(path, dtype=float))
    x = y = th = 0.0
    v = w = 0.0
    pending = [(0.0, 0.0)]
    phys = 0.005
    per_tick = int(round(cfg.period_s / phys))
    driven = dev = 0.0
    t, k, state = 0.0, 0, "following"
    while t < t_max_s:
        if k % per_tick == 0:
            cmd = f.compute((x, y, th), t)
            state = cmd.state
            if state in ("succeeded", "failed", "idle"):
                break
            pending.append((cmd.v, cmd.w))
        v_tgt, w_tgt = pending[0] if len(pending) == 1 else pending.pop(0)
        v += max(-2.5 * phys, min(2.5 * phys, v_tgt - v))
        w += max(-3.2 * phys, min(3.2 * phys, w_tgt - w))
        nx, ny = x + v * math.cos(th) * phys, y + v * math.sin(th) * phys
        driven += math.hypot(nx - x, ny - y)
        x, y, th = nx, ny, wrap_angle(th + w * phys)
        if k % 4 == 0:
            q = poly.project(np.array([x, y]), 0.0, 1e9)[1]
            dev = max(dev, math.hypot(q[0] - x, q[1] - y))
        t += phys
        k += 1
    gx, gy = path[-1]
    return {"state": state, "t": t, "ratio": driven / poly.length, "dev": dev,
            "err": math.hypot(x - gx, y - gy)}


def main() -> None:
    print(f"{'path':15s} {'peer':9s} {'state':10s} {'time s':>7s} {'budget s':>8s} "
          f"{'driven/len':>10s} {'max dev m':>9s} {'end err m':>9s} {'time/ns':>7s} "
          f"{'dev/ns':>7s}")
    for name, path in PATHS.items():
        length = PolylinePath(np.array(path, dtype=float)).length
        budget = 1.5 * length / 0.22 + 10.0
        results = {peer: drive(cfg, path) for peer, cfg in PEERS.items()}
        ref = results["navstack"]
        for peer, r in results.items():
            print(f"{name:15s} {peer:9s} {r['state']:10s} {r['t']:7.2f} {budget:8.1f} "
                  f"{r['ratio']:10.3f} {r['dev']:9.3f} {r['err']:9.3f} "
                  f"{r['t'] / ref['t']:7.2f} {r['dev'] / max(ref['dev'], 1e-3):7.2f}")
    # Cost of one control step on a long, dense path (what the node pays per tick).
    dense = np.column_stack((np.linspace(0, 8, 400), 0.3 * np.sin(np.linspace(0, 8, 400))))
    print()
    print(f"{'peer':9s} {'compute us (400-pose path)':>27s} {'ratio':>6s}")
    base_us = None
    for peer, cfg in PEERS.items():
        f = PathFollower(cfg)
        f.set_path(dense)
        n = 2000
        t0 = time.perf_counter()
        for i in range(n):
            f.compute((0.004 * i, 0.3 * math.sin(0.004 * i), 0.0), i * cfg.period_s)
        us = (time.perf_counter() - t0) / n * 1e6
        base_us = base_us or us
        print(f"{peer:9s} {us:27.1f} {us / base_us:6.2f}")


if __name__ == "__main__":
    main()
