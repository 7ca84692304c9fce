"""Key expressions of the navstack contract, built from the robot's namespace (one home)."""

from __future__ import annotations

from dataclasses import dataclass

from common import messages as m

DEFAULT_NS = "tb3"


@dataclass(frozen=True)
class Keys:
    """Every key of ARCHITECTURE.md for one namespace; no leading slash."""

    ns: str = DEFAULT_NS

    def __post_init__(self) -> None:
        if not self.ns or self.ns.startswith("/") or self.ns.endswith("/") or any(
                c in self.ns for c in "*$?#"):
            raise ValueError(f"namespace {self.ns!r}: must be a non-empty key expression chunk "
                             "without leading/trailing '/' or wildcards")

    def _k(self, suffix: str) -> str:
        return f"{self.ns}/{suffix}"

    @property
    def clock(self) -> str: return self._k("clock")
    @property
    def truth(self) -> str: return self._k("sim/truth")
    @property
    def collision(self) -> str: return self._k("sim/collision")
    @property
    def actors(self) -> str: return self._k("sim/actors")
    @property
    def wheels(self) -> str: return self._k("wheels")
    @property
    def odom(self) -> str: return self._k("odom")
    @property
    def scan(self) -> str: return self._k("scan")
    @property
    def landmarks(self) -> str: return self._k("landmarks")
    @property
    def map(self) -> str: return self._k("map")
    @property
    def landmark_map(self) -> str: return self._k("landmark_map")
    @property
    def pose(self) -> str: return self._k("pose")
    @property
    def initialpose(self) -> str: return self._k("initialpose")
    @property
    def goal(self) -> str: return self._k("goal")
    @property
    def goal_cancel(self) -> str: return self._k("goal/cancel")
    @property
    def plan(self) -> str: return self._k("planner/plan")
    @property
    def planner_clear(self) -> str: return self._k("planner/clear")
    @property
    def navigator_tree(self) -> str: return self._k("navigator/tree")
    @property
    def costmap(self) -> str: return self._k("costmap")
    @property
    def path(self) -> str: return self._k("path")
    @property
    def controller_state(self) -> str: return self._k("controller/state")
    @property
    def behavior(self) -> str: return self._k("controller/behavior")
    @property
    def controller_zones(self) -> str: return self._k("controller/zones")
    @property
    def mapping_correction(self) -> str: return self._k("mapping/correction")
    @property
    def cmd_vel(self) -> str: return self._k("cmd_vel")
    @property
    def nav_status(self) -> str: return self._k("nav/status")
    @property
    def all(self) -> str: return self._k("**")
    @property
    def alive_all(self) -> str: return self._k("alive/*")

    def alive(self, service: str) -> str:
        return self._k(f"alive/{service}")

    def message_types(self) -> dict[str, type]:
        """Which message travels on which key (for `navstack echo` and viz)."""
        return {
            self.clock: m.Clock, self.truth: m.Pose2D, self.collision: m.Collision,
            self.actors: m.Actors, self.wheels: m.WheelState,
            self.odom: m.Odometry, self.scan: m.LaserScan, self.landmarks: m.LandmarkObservations,
            self.map: m.OccupancyGrid, self.landmark_map: m.LandmarkMap,
            self.pose: m.PoseWithCovariance, self.initialpose: m.Pose2D, self.goal: m.Goal,
            self.goal_cancel: m.Cancel, self.path: m.Path, self.cmd_vel: m.Twist,
            self.costmap: m.OccupancyGrid, self.controller_state: m.FollowState,
            self.behavior: m.Behavior, self.nav_status: m.NavStatus,
            self.mapping_correction: m.Pose2D, self.controller_zones: m.MonitorZones,
        }

    def message_type(self, key: str) -> type | None:
        return self.message_types().get(key)
