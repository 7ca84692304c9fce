"""Frontier exploration driven entirely in the cores, with no network and no physics: the robot
"teleports" along a path from the caller's `plan` (the tests and the benchmark pass the planner
core's, so that mapping imports no other service), taking a scan every `step_m`. The mapping
tests and the mapping benchmark use it to judge the mapper and the explorer on a known world."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from common.messages import OccupancyGrid
from services.mapping.core import Mapper
from services.mapping.explore import Explorer


class ScanSource(Protocol):
    """What the offline run needs of a lidar model (the sim's `Lidar` is one)."""

    angles: np.ndarray

    def scan(self, x: float, y: float, theta: float) -> np.ndarray: ...


@dataclass
class OfflineRun:
    poses: list[tuple[float, float, float]] = field(default_factory=list)
    scans: list[np.ndarray] = field(default_factory=list)
    goals: int = 0
    driven_m: float = 0.0
    finished: bool = False
    """True when exploration ended for want of a reachable frontier (not the goal limit)."""


PlanFn = Callable[[OccupancyGrid, tuple[float, float], tuple[float, float]], np.ndarray]
"""(map, start xy, goal xy) -> [n, 2] world path from start to goal."""


def explore_offline(spawn: tuple[float, float, float], mapper: Mapper, lidar: ScanSource,
                    plan: PlanFn, max_goals: int = 60, step_m: float = 0.15,
                    range_min_m: float = 0.12, range_max_m: float = 3.5,
                    **explorer_kw: Any) -> OfflineRun:
    """Look around at `spawn`, then go to frontier after frontier until none is reachable,
    along the paths `plan` returns."""
    run = OfflineRun()

    def look(pose: tuple[float, float, float]) -> None:
        scan = lidar.scan(*pose)
        run.poses.append(pose)
        run.scans.append(scan)
        mapper.add_scan(scan, lidar.angles, pose, range_min_m, range_max_m)

    x, y, th = spawn
    for k in range(4):
        look((x, y, th + k * math.pi / 2))
    tried: list[tuple[float, float]] = []
    for _ in range(max_goals):
        grid = mapper.to_grid()
        ex = Explorer(grid, **explorer_kw)
        goal = ex.next_goal(x, y, tried)
        if goal is None:
            run.finished = True
            break
        tried.append((goal.x, goal.y))
        path = plan(grid, (x, y), (goal.x, goal.y))
        for (x0, y0), (x1, y1) in zip(path, path[1:]):
            th = math.atan2(y1 - y0, x1 - x0)
            d = math.hypot(x1 - x0, y1 - y0)
            n = max(1, int(d / step_m))
            for i in range(1, n + 1):
                x, y = x0 + i / n * (x1 - x0), y0 + i / n * (y1 - y0)
                look((x, y, th))
            run.driven_m += d
    run.goals = len(tried)
    return run
