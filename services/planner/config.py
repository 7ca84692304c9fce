"""The planner's configuration: the `[planner]` table of the stack profile."""

from __future__ import annotations

import math

from dataclasses import dataclass, field
from typing import ClassVar

from common.config import require, require_non_negative, require_one_of, require_positive
from common import messages as m
from common.messages import HEURISTICS
from common.robot import RobotModel
from services.planner import registry


@dataclass(frozen=True)
class PlannerConfig:
    """Search, configuration space, costmap and snapping; validated once at start-up."""

    RENAMED: ClassVar[dict[str, str]] = {"planner": "algorithm"}
    """Keys refused with a message saying the new name (``[planner] planner`` until issue 12)."""

    algorithm: str = m.DEFAULT_PLANNER
    """Default algorithm when a request names none: a registered name
    (`services.planner.registry`: "astar", "dijkstra", "jps", "jps_plus")."""
    heuristic: str = m.DEFAULT_HEURISTIC
    """Default A* heuristic: "manhattan", "diagonal" (octile) or "euclidean"."""
    connectivity: int = 8
    """8 (cardinal + diagonal moves, no corner cutting) or 4 (cardinal moves only)."""
    inflation_radius_m: float | None = None
    """Cells whose centre lies within this distance of an obstacle cell's centre are not
    traversable (the configuration space of a disc robot). Default (unset): the robot's
    footprint radius ([robot] footprint_radius_m) + `safety_margin_m`; see `inflation_m`."""
    safety_margin_m: float = 0.05
    """Clearance kept beyond the footprint when `inflation_radius_m` is not set."""
    cost_weight: float = 0.0
    """Weight of the clearance cost added to each move (0: the pure shortest path)."""
    cost_decay_m: float = 0.2
    """Length over which the clearance cost decays: weight * exp(-(d - inflation) / decay)."""
    unknown_is_free: bool = False
    """Whether unknown cells (-1) may be traversed; otherwise they are obstacles."""
    goal_tolerance_m: float = 0.2
    """A goal (or start) in a blocked cell snaps to the nearest free cell within this range."""
    time_limit_s: float = 1.0
    """Compute-time budget of one plan; beyond it the answer is no_path (PlanTimeout)."""
    shortcut: bool = True
    """Line-of-sight shortcutting of the grid path (never through a blocked cell)."""
    obstacle_layer: bool = True
    """Mark and clear live lidar returns in the costmap (services/planner/costmap.py), so
    plans go round what the map does not show; false: the planner sees the map alone."""
    costmap_reach_m: float = 0.6
    """How far the obstacle-layer costmap's decaying cost reaches round lethal cells."""
    obstacle_persist_s: float = 0.0
    """A live mark not seen again for this long (sim time) is forgotten (0: kept until a beam
    clears it, Nav2's obstacle layer). People leave marks where no beam passes again."""
    costmap_period_s: float = 0.5
    """Publish ``<ns>/costmap`` at most this often (sim time) while it changes (2 Hz)."""
    map_wait_log_s: float = 5.0
    """While no map has arrived, log that the planner waits at most this often (wall time)."""
    robot: RobotModel = field(default_factory=RobotModel)
    """The profile's ``[robot]`` table (set by the runtime; not configurable under [planner])."""

    def __post_init__(self) -> None:
        w = "planner"
        known = registry.names()
        require(self.algorithm in known, "planner.algorithm",
                f"expected one of the registered planners {', '.join(known)}, got "
                f"{self.algorithm!r}")
        if self.algorithm in known:
            why = registry.get(self.algorithm).unsupported(self.cost_weight, self.connectivity)
            require(why is None, "planner.algorithm", why or "")
        require_one_of(self, w, "heuristic", HEURISTICS)
        require_one_of(self, w, "connectivity", (4, 8))
        if self.inflation_radius_m is not None:
            require_non_negative(self, w, "inflation_radius_m")
        require_non_negative(self, w, "safety_margin_m", "cost_weight", "goal_tolerance_m")
        require_positive(self, w, "cost_decay_m", "time_limit_s", "costmap_period_s",
                         "map_wait_log_s")
        require(self.obstacle_persist_s >= 0.0 and math.isfinite(self.obstacle_persist_s),
                "planner.obstacle_persist_s", f"must be >= 0, got {self.obstacle_persist_s}")
        require(self.costmap_reach_m >= self.inflation_m, "planner.costmap_reach_m",
                f"must be >= the inflation radius ({self.inflation_m:.3f} m), got "
                f"{self.costmap_reach_m}")

    @property
    def inflation_m(self) -> float:
        """The inflation radius in use: `inflation_radius_m`, else footprint + safety margin."""
        if self.inflation_radius_m is not None:
            return self.inflation_radius_m
        return self.robot.footprint_radius_m + self.safety_margin_m
