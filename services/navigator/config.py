"""Navigator configuration: one frozen dataclass, read from the `[navigator]` profile table.

Every duration is sim time (s): the tree ticks on `<ns>/clock`, never on the wall clock. The
tree's shape comes from here too: which recoveries run, in which order, with which amounts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from common.config import require

RECOVERIES = ("clear", "spin", "backup", "wait")
"""The recoveries the tree knows: clear the planner's obstacle layer, spin in place, back up,
wait. `[navigator] recoveries` lists those to run, in order."""


@dataclass(frozen=True)
class NavigatorConfig:
    tick_hz: float = 20.0
    """Behaviour-tree ticks per second of sim time."""
    status_rate_hz: float = 2.0
    """NavStatus of the active goal at least this often (sim time), besides on every change."""
    goal_timeout_s: float = 600.0
    """A goal not ended after this long (sim time since accepted) ends `failed`."""
    max_coordinate_m: float = 1.0e4
    """|x| or |y| of a goal or waypoint beyond this is rejected at once (no map is that big)."""
    planner: str = ""
    """Planner asked for when a goal names none; "" takes the `[planner]` table's default."""
    heuristic: str = ""
    """Heuristic asked for when a goal names none; "" takes the `[planner]` table's default."""

    # -- planning --------------------------------------------------------------------------
    plan_timeout_s: float = 5.0
    """A plan query not answered within this (sim time) counts as lost and is sent again,
    once `plan_timeout_wall_s` of wall time has passed too."""
    plan_timeout_wall_s: float = 2.0
    """The wall-time floor of `plan_timeout_s`: a planner slowed by a loaded machine is slow
    in wall time, which a high rtf shrinks in sim time (5 s of sim is 0.8 s of wall at rtf 6).
    On a robot (rtf 1) `plan_timeout_s` is the larger and decides alone."""
    plan_query_timeout_s: float = 10.0
    """Wall-clock bound of one Zenoh `get` (a resource bound only, never goal logic)."""
    replan_period_s: float = 2.0
    """While following, replan this often from the robot's pose (0: never on a timer)."""
    replan_min_distance_m: float = 0.5
    """No periodic replan closer than this to the leg's end, nor while the controller turns in
    place (a new path there only disturbs the final approach and alignment)."""
    replan_min_interval_s: float = 1.0
    """Event replans (blocked, the costmap blocks the path) at most this often (sim time); one
    wanted sooner waits for it. Nav2 replans at 1 Hz. Without it a controller flapping between
    `blocked` and `following` at a door frame's edge got 232 replans in one goal, and the
    controller fell seconds behind on the paths (session 9's benchmarks)."""
    no_path_wait_s: float = 10.0
    """Once a leg had a path (the static map reaches it), a `no_path` is live obstacles in the
    way (people, often): the attempt asks again every `no_path_retry_s` for this long before
    it fails and the next recovery runs."""
    no_path_retry_s: float = 1.0
    planner_ready_wait_s: float = 30.0
    """A goal the planner cannot take yet (no map, no pose: the stack is starting) is asked
    again every `no_path_retry_s` for this long, then ends `rejected` with the planner's
    reason."""
    plan_retries: int = 3
    """Plan queries lost (no answer, planner away) in a row before the leg fails."""

    # -- following -------------------------------------------------------------------------
    follow_start_timeout_s: float = 1.0
    """After a Path goes out, the controller must report following within this, else the Path
    is sent again (a lost sample, a controller that restarted)."""
    follow_resends: int = 5
    """Re-sends without an answer before the leg fails ("the controller does not follow")."""
    blocked_timeout_s: float = 10.0
    """The controller reporting `blocked` this long (after an immediate replan) fails the
    attempt, so the recoveries run. 10 s is Nav2's progress checker
    (`movement_time_allowance`), which a collision monitor's stop runs into there: a walker
    that does not yield passes within it. (At 3 s, session 7's corridor lost 2 goals of 40
    to walkers passing a robot held at the wall, each window of 3 s spending one recovery.)"""
    stall_s: float = 60.0
    progress_m: float = 0.5
    """An attempt fails after `stall_s` of sim time in which the leg's remaining distance (the
    controller's, along its path) never fell `progress_m` below its best: driving to and fro
    along a crate whose ends keep seeming open (marks seen only in passing are forgotten) is
    no way, and the recoveries run. A detour is progress once its remaining length passes the
    best; at 0.22 m/s 60 s allows 13 m more than the best before it. (At 30 s one pillars goal
    of 15 in bench_dynamic failed on it four times, walkers circling the robot 1.6 m from its
    goal.)"""
    lethal_cost: int = 99
    """A remaining path crossing a costmap cell of at least this cost (99 inscribed, 100 lethal)
    is blocked: replan at once."""

    # -- recoveries ------------------------------------------------------------------------
    recoveries: tuple[str, ...] = RECOVERIES
    """Run in this order, one per failed attempt; after the last the goal fails."""
    spin_rad: float = math.pi / 2.0
    backup_m: float = 0.15
    wait_s: float = 3.0
    behavior_timeout_s: float = 20.0
    """A recovery not reported finished within this counts as failed; the next attempt runs."""
    recovery_reset_m: float = 1.0
    """Once every recovery was tried, they start over if the robot got this much nearer the
    leg's end meanwhile (services/navigator/tree.py LegTree: rounds); else the leg fails."""

    # -- restarts --------------------------------------------------------------------------
    state_file: str = ""
    """Where the active goals are kept across a navigator restart ("" : the temp dir,
    navstack-navigator-<ns>.json)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and f.name not in ("replan_period_s",):
                require(v > 0.0 and math.isfinite(v), f"navigator.{f.name}",
                        f"must be a finite number > 0, got {v}")
        require(self.replan_period_s >= 0.0 and math.isfinite(self.replan_period_s),
                "navigator.replan_period_s", f"must be >= 0, got {self.replan_period_s}")
        for name in ("plan_retries", "follow_resends"):
            require(getattr(self, name) >= 1, f"navigator.{name}",
                    f"must be >= 1, got {getattr(self, name)}")
        require(1 <= self.lethal_cost <= 100, "navigator.lethal_cost",
                f"must be in 1..100, got {self.lethal_cost}")
        unknown = [r for r in self.recoveries if r not in RECOVERIES]
        require(not unknown, "navigator.recoveries",
                f"unknown recovery {', '.join(map(repr, unknown))}; known: {', '.join(RECOVERIES)}")

    @property
    def tick_period_s(self) -> float:
        return 1.0 / self.tick_hz
