"""The planner's configuration: the `[planner]` table of the stack profile."""

from __future__ import annotations

from dataclasses import dataclass

from common.config import require
from common.gridops import ROBOT_RADIUS_M, SAFETY_MARGIN_M
from common.messages import HEURISTICS
from services.planner import registry


@dataclass(frozen=True)
class PlannerConfig:
    """Search, configuration space, costmap and snapping; validated once at start-up."""

    planner: str = "astar"
    """Default algorithm when a request names none: a registered name
    (`services.planner.registry`: "astar", "dijkstra", ...)."""
    heuristic: str = "diagonal"
    """Default A* heuristic: "manhattan", "diagonal" (octile) or "euclidean"."""
    connectivity: int = 8
    """8 (cardinal + diagonal moves, no corner cutting) or 4 (cardinal moves only)."""
    inflation_radius_m: float = ROBOT_RADIUS_M + SAFETY_MARGIN_M
    """Cells whose centre lies within this distance of an obstacle cell's centre are not
    traversable (the configuration space of a disc robot)."""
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
    costmap_period_s: float = 0.5
    """Publish ``<ns>/costmap`` at most this often (sim time) while it changes (2 Hz)."""
    map_wait_log_s: float = 5.0
    """While no map has arrived, log that the planner waits at most this often (wall time)."""

    @property
    def inflation_m(self) -> float:
        """The inflation radius in use (the name `common.gridops.CSpaceSpec` reads)."""
        return self.inflation_radius_m

    def __post_init__(self) -> None:
        known = registry.names()
        require(self.planner in known, "planner.planner",
                f"expected one of the registered planners {', '.join(known)}, got "
                f"{self.planner!r}")
        if self.planner in known:
            why = registry.get(self.planner).unsupported(self.cost_weight, self.connectivity)
            require(why is None, "planner.planner", why or "")
        require(self.heuristic in HEURISTICS, "planner.heuristic",
                f"expected one of {', '.join(HEURISTICS)}, got {self.heuristic!r}")
        require(self.connectivity in (4, 8), "planner.connectivity",
                f"expected 4 or 8, got {self.connectivity}")
        require(self.inflation_radius_m >= 0.0, "planner.inflation_radius_m",
                f"must be >= 0, got {self.inflation_radius_m}")
        require(self.cost_weight >= 0.0, "planner.cost_weight",
                f"must be >= 0, got {self.cost_weight}")
        require(self.cost_decay_m > 0.0, "planner.cost_decay_m",
                f"must be > 0, got {self.cost_decay_m}")
        require(self.goal_tolerance_m >= 0.0, "planner.goal_tolerance_m",
                f"must be >= 0, got {self.goal_tolerance_m}")
        require(self.time_limit_s > 0.0, "planner.time_limit_s",
                f"must be > 0, got {self.time_limit_s}")
        require(self.costmap_period_s > 0.0, "planner.costmap_period_s",
                f"must be > 0, got {self.costmap_period_s}")
        require(self.map_wait_log_s > 0.0, "planner.map_wait_log_s",
                f"must be > 0, got {self.map_wait_log_s}")
