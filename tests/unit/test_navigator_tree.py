"""The navigator's behaviour tree against a fake clock: plan, follow, replan, recover, verdicts.

The tree is pure: these tests play the planner and the controller by hand through the
LegContext (replies in, requests out), ticking on a sim time they advance themselves."""

from __future__ import annotations

import numpy as np
import pytest
from py_trees.common import Status

from common.messages import (BehaviorKind, FollowState, NavState, Path, PlanFailure,
                             OccupancyGrid)
from services.navigator import core
from services.navigator.config import NavigatorConfig
from services.navigator.ledger import Leg
from services.navigator.tree import (ClearCall, LegContext, LegTree, PlanCall, Reply,
                                     SendBehavior, SendPath, ascii_tree)
from common.config import ConfigError


def path(goal_id: str = "g", n: int = 3) -> Path:
    poses = np.column_stack([np.linspace(0, 1, n), np.zeros(n)])
    return Path(stamp=0.0, goal_id=goal_id, poses=poses, planner="astar", heuristic="diagonal",
                expanded=10, plan_ms=1.0, length=1.0, cost=1.0)


class Harness:
    def __init__(self, **cfg) -> None:
        self.cfg = NavigatorConfig(**cfg)
        self.ctx = LegContext(self.cfg, "g", Leg(1.0, 0.0, 0.5), "astar", "diagonal")
        self.tree = LegTree(self.ctx)
        self.now = 0.0
        self.sent: list = []

    def tick(self, dt: float = 0.05) -> Status:
        self.now += dt
        st = self.tree.tick(self.now)
        self.sent += self.ctx.drain()
        return st

    def last(self, kind):
        return next((r for r in reversed(self.sent) if isinstance(r, kind)), None)

    def answer_plan(self, **kw) -> None:
        call = self.last(PlanCall)
        assert call is not None
        self.ctx.deliver(Reply(call.seq, **kw))

    def answer_clear(self) -> None:
        call = self.last(ClearCall)
        assert call is not None
        self.ctx.deliver(Reply(call.seq, text="cleared"))

    def follow(self, state: str, reason: str = "", d: float = 0.5) -> None:
        self.ctx.follow = FollowState(stamp=self.now, goal_id="g", state=state, reason=reason,
                                      distance_remaining=d)

    def behaved(self, state: str, reason: str = "") -> None:
        """The controller's answer to the last Behavior: `recovering` with its start reason (a
        tick), then `state`."""
        self.follow("recovering", self.last(SendBehavior).behavior.started)
        self.tick()
        self.follow(state, reason)

    def count(self, kind) -> int:
        return sum(isinstance(r, kind) for r in self.sent)


def test_plan_then_follow_then_succeed():
    h = Harness()
    assert h.tick() == Status.RUNNING
    call = h.last(PlanCall)
    assert call.request.goal == (1.0, 0.0, 0.5) and call.request.planner == "astar"
    assert h.tree.running() == "plan 1"
    h.answer_plan(path=path())
    assert h.tick() == Status.RUNNING
    assert h.ctx.state == NavState.PLANNED and h.count(SendPath) == 1
    assert h.tree.running() == "follow 1"
    h.follow("following", d=0.8)
    h.tick()
    assert h.ctx.state == NavState.FOLLOWING and h.ctx.distance_remaining == 0.8
    h.follow("succeeded", d=0.02)
    assert h.tick() == Status.SUCCESS


def test_rejected_plan_is_a_verdict_and_no_recovery_runs():
    h = Harness()
    h.tick()
    h.answer_plan(failure=PlanFailure(goal_id="g", state="rejected", reason="goal inside an obstacle"))
    assert h.tick() == Status.FAILURE
    assert h.ctx.verdict == (NavState.REJECTED, "goal inside an obstacle")
    assert h.count(SendBehavior) == 0 and h.count(ClearCall) == 0


def test_no_path_clears_the_obstacle_layer_once_then_is_a_verdict():
    h = Harness()
    h.tick()
    h.answer_plan(failure=PlanFailure(goal_id="g", state="no_path", reason="no path"))
    h.tick()
    assert h.count(ClearCall) == 1
    h.answer_clear()
    h.tick()
    assert h.count(PlanCall) == 2
    h.answer_plan(failure=PlanFailure(goal_id="g", state="no_path", reason="no path"))
    assert h.tick() == Status.FAILURE
    state, reason = h.ctx.verdict
    assert state == NavState.NO_PATH and "cleared" in reason
    assert h.count(SendBehavior) == 0


def test_no_path_then_a_path_after_clearing_goes_on():
    h = Harness()
    h.tick()
    h.answer_plan(failure=PlanFailure(goal_id="g", state="no_path", reason="no path"))
    h.tick()
    h.answer_clear()
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    assert h.count(SendPath) == 1 and h.ctx.verdict is None


def test_a_way_closed_after_a_first_path_runs_every_recovery_then_fails_naming_them():
    # the static map reaches the goal (the first plan succeeded): a later no_path is a live
    # obstacle closing the way, so the recoveries run, and the goal ends failed, not no_path
    h = Harness(blocked_timeout_s=1.0, no_path_wait_s=1.0, no_path_retry_s=0.5,
                recoveries=("clear", "spin", "backup", "wait"))
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    h.follow("blocked", reason="obstacle 0.10 m ahead")
    for _ in range(int(1.2 / 0.05)):
        h.tick()
    assert h.count(ClearCall) == 1 and h.tree.running() == "clear"
    h.answer_clear()
    h.tick()
    for recovery in ("spin", "backup", "wait"):
        asked, started = h.count(PlanCall), h.now
        while h.tree.running() != recovery and h.now - started < 3.0:
            if h.ctx.pending is not None and h.ctx.reply is None:
                h.answer_plan(failure=PlanFailure(goal_id="g", state="no_path",
                                                  reason="no path"))
            h.tick()
            if h.tree.running().startswith("plan"):
                assert h.ctx.state == NavState.RECOVERING and "waiting" in h.ctx.reason
        # no path: asked again every 0.5 s for 1 s, then the next recovery
        assert h.tree.running() == recovery, h.tree.running()
        assert 1.0 <= h.now - started < 1.5 and h.count(PlanCall) - asked in (2, 3)
        h.behaved("succeeded")
        h.tick()
        h.tick()
    # the clear recovery, and one clear of stale marks as each later attempt starts waiting
    # out its no_path (after spin, backup, wait)
    assert h.count(ClearCall) == 4
    started = h.now
    while h.tree.status == Status.RUNNING and h.now - started < 3.0:
        if h.ctx.pending is not None and h.ctx.reply is None:
            h.answer_plan(failure=PlanFailure(goal_id="g", state="no_path", reason="no path"))
        h.tick()
    assert h.tree.status == Status.FAILURE
    assert h.ctx.verdict is None
    reason = h.tree.failure_reason()
    assert reason.startswith("no path for 1 s"), reason
    for tried in ("clear", "spin", "back up", "wait"):
        assert tried in reason, reason


def test_a_no_path_that_clears_while_waiting_goes_on():
    h = Harness(no_path_wait_s=5.0, no_path_retry_s=0.5)
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    h.follow("failed", reason="no progress")
    h.tick()
    h.answer_clear()
    h.tick()
    h.answer_plan(failure=PlanFailure(goal_id="g", state="no_path", reason="a person"))
    h.tick()
    for _ in range(int(0.6 / 0.05)):
        h.tick()
    h.answer_plan(path=path())
    h.tick()
    assert h.count(SendPath) == 2 and h.tree.status == Status.RUNNING


def test_a_lost_plan_is_asked_again_then_fails_after_the_retries():
    h = Harness(plan_retries=3, plan_timeout_s=1.0)
    h.tick()
    for _ in range(2):
        h.answer_plan(lost="nobody answered")
        h.tick()
    assert h.count(PlanCall) == 3
    h.tick(1.01)  # the third one is never answered: the sim-time timeout counts it lost
    assert h.tree.status == Status.FAILURE
    assert h.ctx.verdict[0] == NavState.FAILED and "did not answer 3" in h.ctx.verdict[1]


def test_an_unanswered_plan_is_lost_only_after_the_wall_time_floor_too():
    # at a high rtf on a loaded machine, plan_timeout_s of sim time is little wall time: the
    # ask is lost once both have passed
    h = Harness(plan_retries=1, plan_timeout_s=1.0, plan_timeout_wall_s=2.0)
    h.tree.tick(0.0, 100.0)
    h.sent += h.ctx.drain()
    assert h.count(PlanCall) == 1
    for now, wall_s in ((1.5, 100.3), (6.0, 101.0), (12.0, 101.99)):  # rtf 6 and more
        assert h.tree.tick(now, wall_s) == Status.RUNNING, (now, wall_s)
    assert h.tree.tick(12.1, 102.0) == Status.FAILURE
    assert "did not answer 1" in h.ctx.verdict[1]
    # on a robot (rtf 1) the sim-time bound is the larger and decides
    h = Harness(plan_retries=1, plan_timeout_s=5.0, plan_timeout_wall_s=2.0)
    h.tree.tick(0.0, 0.0)
    assert h.tree.tick(4.9, 4.9) == Status.RUNNING
    assert h.tree.tick(5.0, 5.0) == Status.FAILURE


def test_while_the_planner_is_away_the_tree_waits_then_asks_when_it_is_back():
    h = Harness(plan_timeout_s=1.0)
    h.ctx.planner_alive = False
    for _ in range(100):
        assert h.tick() == Status.RUNNING
    assert h.count(PlanCall) == 0
    h.ctx.planner_alive, h.ctx.planner_back = True, True
    h.tick()
    assert h.count(PlanCall) == 1


def test_following_replans_on_a_timer_and_sends_the_new_path():
    h = Harness(replan_period_s=1.0)
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    h.follow("following", d=2.0)
    for _ in range(19):
        h.tick()
    assert h.count(PlanCall) == 1
    h.tick(0.06)
    assert h.count(PlanCall) == 2
    h.answer_plan(path=path(n=5))
    h.tick()
    assert h.count(SendPath) == 2 and len(h.last(SendPath).path.poses) == 5
    assert h.ctx.state == NavState.FOLLOWING  # a replan is no new state


def test_a_failed_replan_keeps_the_current_path():
    h = Harness(replan_period_s=0.5)
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    h.follow("following", d=2.0)
    h.tick(0.5)
    assert h.count(PlanCall) == 2
    h.answer_plan(failure=PlanFailure(goal_id="g", state="no_path", reason="x"))
    assert h.tick() == Status.RUNNING
    assert h.count(SendPath) == 1 and h.ctx.verdict is None


def test_a_costmap_block_replans_at_once():
    h = Harness(replan_period_s=0.0)
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    h.follow("following")
    h.tick()
    assert h.count(PlanCall) == 1
    h.ctx.path_blocked = "(0.50, 0.00)"
    h.tick()
    assert h.count(PlanCall) == 2


def test_event_replans_come_at_most_once_per_interval_and_a_wanted_one_waits():
    # session 9: a controller flapping between blocked and following at a door frame's edge
    # got a replan at every entry to blocked, 232 in one goal
    h = Harness(replan_period_s=0.0, replan_min_interval_s=1.0)
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    for i in range(40):  # 2 s of sim time, blocked on every other tick
        h.follow("blocked" if i % 2 == 0 else "following", "blocked: obstacle 0.2 m ahead")
        h.tick()
        call = h.last(PlanCall)
        if call is not None and h.ctx.pending == call.seq:
            h.answer_plan(path=path())
    asks = h.count(PlanCall) - 1  # the first is the leg's plan
    assert asks == 2, asks  # at 0.15 s and at 1.15 s, not one per entry (20)
    h.follow("following")
    h.ctx.path_blocked = "(0.50, 0.00)"
    h.tick()  # 2.15 s: 1.0 s after the last ask
    assert h.count(PlanCall) == 4  # the costmap's block is asked at once: the interval is up
    h.answer_plan(path=path(n=4))
    h.ctx.path_blocked = "(0.50, 0.00)"
    h.tick()
    assert h.count(PlanCall) == 4  # wanted within the interval: it waits...
    for _ in range(17):
        h.tick()
    assert h.count(PlanCall) == 4
    for _ in range(3):  # past 1.0 s since the ask (the sum of 0.05 s ticks is not exact)
        h.tick()
    assert h.count(PlanCall) == 5  # ...and is asked once the interval has passed
    assert "costmap blocks the path" in h.tree.root.tip().replan_why


def test_no_answer_from_the_controller_resends_then_fails():
    h = Harness(follow_start_timeout_s=1.0, follow_resends=2, recoveries=())
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    for _ in range(int(4.0 / 0.05)):
        h.tick()
    assert h.count(SendPath) == 3
    assert h.tree.status == Status.FAILURE
    assert "did not take the path" in h.tree.failure_reason()


def test_a_controller_that_comes_back_gets_the_path_again():
    h = Harness()
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    h.follow("following")
    h.tick()
    h.ctx.controller_back = True
    h.tick()
    assert h.count(SendPath) == 2


def test_blocked_replans_then_runs_every_recovery_in_order_then_fails_naming_them():
    h = Harness(blocked_timeout_s=1.0, behavior_timeout_s=5.0)
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    kinds = []
    for attempt in range(5):
        h.follow("blocked", "blocked: obstacle 0.2 m ahead")  # the controller's own wording
        h.tick()
        assert h.ctx.state == NavState.FOLLOWING
        assert h.ctx.reason == "blocked: obstacle 0.2 m ahead"  # not "blocked: blocked: ..."
        h.answer_plan(path=path())  # the immediate replan when blocked
        for _ in range(25):
            h.tick()
        if attempt == 4:
            break
        assert h.ctx.state == NavState.RECOVERING
        if h.tree.running() == "clear":
            h.answer_clear()
        else:
            b = h.last(SendBehavior).behavior
            kinds.append(b.kind)
            h.behaved("succeeded")
        h.tick()
        h.answer_plan(path=path())
        h.tick()
        assert h.ctx.state == NavState.PLANNED
    assert kinds == [BehaviorKind.SPIN, BehaviorKind.BACKUP, BehaviorKind.WAIT]
    assert h.tree.status == Status.FAILURE
    reason = h.tree.failure_reason()
    assert reason.startswith("blocked for 1 s (obstacle 0.2 m ahead); tried: clear, spin")
    assert "back up 0.15 m" in reason and "wait 3 s" in reason


def _a_spin_after_the_first_attempt_failed(**cfg) -> Harness:
    """A leg planned and followed until the controller failed it: the spin recovery sent."""
    h = Harness(**cfg)
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    h.follow("failed", "no progress")
    h.tick()
    assert h.last(SendBehavior).behavior.kind == BehaviorKind.SPIN
    return h


def test_a_recovery_that_fails_moves_on_to_the_next():
    h = _a_spin_after_the_first_attempt_failed(recoveries=("spin", "wait"),
                                               behavior_timeout_s=2.0)
    h.behaved("failed", "spin impossible: obstacle")
    h.tick()
    assert h.last(SendBehavior).behavior.kind == BehaviorKind.WAIT
    for _ in range(45):  # the wait never reports: its timeout stops it and the tree fails
        h.tick()
    assert h.last(SendBehavior).behavior.kind == BehaviorKind.STOP
    assert h.tree.status == Status.FAILURE
    reason = h.tree.failure_reason()
    assert "the controller failed: no progress" in reason
    assert "spin 1.57 rad (failed: spin impossible: obstacle)" in reason
    assert "wait 3 s (no end within 2 s)" in reason


def test_a_late_end_of_the_behavior_before_is_not_taken_as_this_ones():
    # session 9, under load: the navigator gave up on a spin the controller had not even begun;
    # the controller's "spin did not finish" then reached it after it had sent the back-up
    h = _a_spin_after_the_first_attempt_failed(recoveries=("spin", "backup"),
                                               behavior_timeout_s=2.0)
    spin = h.last(SendBehavior).behavior
    assert spin.started == "spin 1.5708"
    for _ in range(41):  # no word from the controller: the spin times out
        h.tick()
    backup = h.last(SendBehavior).behavior
    assert backup.kind == BehaviorKind.BACKUP and backup.started == "backup 0.15"
    h.follow("recovering", spin.started)  # the controller, late, starts the spin...
    h.tick()
    h.follow("failed", "spin did not finish within 9.7 s")  # ...and ends it
    h.tick()
    assert h.tree.running() == "backup" and h.tree.status == Status.RUNNING
    h.behaved("succeeded")  # then runs the back-up
    h.tick()
    assert h.tree.running().startswith("plan")
    assert "back up 0.15 m (failed" not in ", ".join(h.ctx.tried)


def test_the_tree_describes_itself_and_names_the_running_node():
    h = Harness()
    h.tick()
    d = h.tree.describe()
    assert d["running"] == "plan 1"
    names = [c["name"] for c in d["root"]["children"]]
    assert names == ["attempt 1", "after clear", "after spin", "after backup", "after wait"]
    lines = ascii_tree(d)
    assert lines[0] == "[*] navigate" and any("[*] plan 1" in ln for ln in lines)


def test_the_shape_comes_from_the_config_and_bad_configs_are_refused():
    h = Harness(recoveries=("wait",))
    names = [c["name"] for c in h.tree.describe()["root"]["children"]]
    assert names == ["attempt 1", "after wait"]
    with pytest.raises(ConfigError, match="navigator.recoveries"):
        NavigatorConfig(recoveries=("dance",))
    with pytest.raises(ConfigError, match="navigator.tick_hz"):
        NavigatorConfig(tick_hz=0.0)


# -- the pure helpers ---------------------------------------------------------------------------


def test_costmap_blocks_the_path_ahead_only():
    data = np.zeros((20, 20), dtype=np.int8)
    data[10, 15] = 100
    grid = OccupancyGrid(stamp=0.0, resolution=0.1, origin_x=0.0, origin_y=0.0, width=20,
                         height=20, data=data)
    poses = np.array([[0.05, 1.05], [1.95, 1.05]])
    hit = core.blocked_on_path(grid, poses, 99)
    assert hit is not None and 1.5 <= hit[0] <= 1.6
    assert core.blocked_on_path(grid, core.remaining_path(poses, 1.7, 1.05), 99) is None
    assert core.blocked_on_path(grid, np.array([[0.05, 0.55], [1.95, 0.55]]), 99) is None


def test_sim_clock_never_goes_back():
    c = core.SimClock()
    assert c.advance(10.0) == 0.0
    assert c.advance(12.5) == 2.5
    assert c.advance(0.0) == 2.5  # the sim restarted
    assert c.advance(1.0) == 3.5


def test_goal_checks_and_ids_from_garbage():
    from common.messages import Goal
    import json
    import msgpack

    assert core.check_goal(Goal(x=1.0, y=2.0), 100.0) is None
    assert "beyond" in core.check_goal(Goal(x=1e9, y=2.0), 1e4)
    assert "via[0]" in core.check_goal(Goal(x=1.0, y=2.0, via=[(1e9, 0.0)]), 1e4)
    assert core.goal_id_of(json.dumps({"id": "j1", "x": "nope"}).encode()) == "j1"
    assert core.goal_id_of(msgpack.packb({"id": "m1", "x": None})) == "m1"
    assert core.goal_id_of(b"\xff\x00garbage") == ""
    assert core.legs_of(Goal(x=3.0, y=0.0, theta=1.0, via=[(1.0, 0.0), (2.0, 0.0, 0.5)])) == (
        Leg(1.0, 0.0, None), Leg(2.0, 0.0, 0.5), Leg(3.0, 0.0, 1.0))


def test_state_file_round_trip_and_a_corrupt_one(tmp_path):
    p = tmp_path / "nav.json"
    assert core.load_state(p) == (core.SavedState(), "")
    core.save_state(p, core.SavedState(("a",), 12.5))
    assert core.load_state(p) == (core.SavedState(("a",), 12.5), "")
    p.write_text("{not json")
    state, problem = core.load_state(p)
    assert state == core.SavedState() and "unreadable" in problem


def test_no_periodic_replan_near_the_end_nor_while_turning_in_place():
    h = Harness(replan_period_s=0.5, replan_min_distance_m=0.5)
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    h.follow("following", d=0.3)
    for _ in range(20):
        h.tick()
    h.follow("rotating", d=2.0)
    for _ in range(20):
        h.tick()
    assert h.count(PlanCall) == 1
    h.follow("following", d=2.0)
    for _ in range(11):
        h.tick()
    assert h.count(PlanCall) == 2


def test_a_rejection_after_a_first_path_is_waited_out_not_a_verdict():
    # a walker against the robot (the start inside its mark) or standing on the goal: the
    # planner rejects the leg it planned before; the tree asks again, as for a no_path
    h = Harness(no_path_wait_s=2.0, no_path_retry_s=0.5, blocked_timeout_s=1.0)
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    h.follow("blocked", reason="obstacle 0.00 m ahead")
    h.tick()                                               # blocked: an immediate replan
    h.answer_plan(failure=PlanFailure(goal_id="g", state="rejected",
                                      reason="the robot (0.50, 0.00) is inside the inflated zone"))
    for _ in range(int(1.2 / 0.05)):
        h.tick()
    assert h.tree.running() == "clear" and h.ctx.verdict is None
    h.answer_clear()
    h.tick()
    asked = h.count(PlanCall)
    h.answer_plan(failure=PlanFailure(goal_id="g", state="rejected", reason="start inside"))
    for _ in range(int(0.6 / 0.05)):
        h.tick()
    assert h.ctx.verdict is None and h.count(PlanCall) == asked + 1     # asked again
    assert h.ctx.state == NavState.RECOVERING and "waiting" in h.ctx.reason
    h.answer_plan(path=path())
    h.tick()
    assert h.tree.running() == "follow 2" and h.count(SendPath) == 2


def _fail_attempt(h: Harness, d: float) -> None:
    """Answer the plan, follow at distance d, then stay blocked until the attempt fails."""
    h.answer_plan(path=path())
    h.tick()
    h.follow("following", d=d)
    h.tick()
    h.follow("blocked", reason="obstacle ahead", d=d)
    running = h.tree.running()
    while h.tree.running() == running and h.tree.status == Status.RUNNING:
        if h.ctx.pending is not None and h.ctx.reply is None and h.last(PlanCall) is not None \
                and h.last(PlanCall).seq == h.ctx.pending:
            h.answer_plan(failure=PlanFailure(goal_id="g", state="no_path", reason="no path"))
        h.tick()


def test_the_recoveries_start_over_after_progress_and_not_without():
    h = Harness(blocked_timeout_s=1.0, no_path_wait_s=0.5, recoveries=("wait",),
                recovery_reset_m=0.5)
    h.tick()
    _fail_attempt(h, 3.0)                       # attempt 1 fails 3.0 m from the end
    assert h.tree.running() == "wait"
    h.behaved("succeeded")
    h.tick()
    _fail_attempt(h, 2.0)                       # attempt 2 fails 1.0 m nearer: a new round
    assert h.tree.status == Status.RUNNING and h.tree.rounds == 2
    assert any("recoveries again" in t for t in h.ctx.tried)
    assert h.tree.running() == "plan 1"
    _fail_attempt(h, 2.0)
    assert h.tree.running() == "wait"
    h.behaved("succeeded")
    h.tick()
    _fail_attempt(h, 1.9)                       # 0.1 m in a whole round: the leg fails
    assert h.tree.status == Status.FAILURE and h.tree.rounds == 2
    assert "tried: wait 3 s, (then 1.0 m nearer: the recoveries again), wait 3 s" in \
        h.tree.failure_reason()


def test_driving_up_to_what_stops_the_robot_is_not_progress_for_a_new_round():
    # the blocked corridor: 3 m driven before the crate stops the robot, none after
    h = Harness(blocked_timeout_s=1.0, no_path_wait_s=0.5, recoveries=("wait",),
                recovery_reset_m=0.5)
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    h.follow("following", d=5.0)
    h.tick()
    _fail_attempt(h, 2.0)
    assert h.tree.running() == "wait"
    h.behaved("succeeded")
    h.tick()
    _fail_attempt(h, 2.0)
    assert h.tree.status == Status.FAILURE and h.tree.rounds == 1


def test_a_first_no_path_the_obstacle_layer_alone_causes_is_waited_out():
    # walkers' marks close the corridor at the first plan: the planner says the static map
    # joins start and goal (cause "obstacles"), so the tree waits for the way, not a verdict
    h = Harness(no_path_wait_s=3.0, no_path_retry_s=0.5)
    h.tick()
    walkers = PlanFailure(goal_id="g", state="no_path", reason="not connected",
                          cause="obstacles")
    h.answer_plan(failure=walkers)
    h.tick()
    assert h.ctx.verdict is None and h.count(ClearCall) == 1
    assert h.ctx.state == NavState.RECOVERING and "way to clear" in h.ctx.reason
    for _ in range(int(0.6 / 0.05)):
        h.tick()
    assert h.count(PlanCall) == 2  # asked again after no_path_retry_s
    h.answer_plan(path=path())
    h.tick()
    assert h.count(SendPath) == 1 and h.ctx.verdict is None


def test_a_first_no_path_of_the_static_map_is_still_a_verdict():
    h = Harness()
    h.tick()
    h.answer_plan(failure=PlanFailure(goal_id="g", state="no_path", reason="walls",
                                      cause="static"))
    h.tick()
    h.answer_clear()
    h.tick()
    h.answer_plan(failure=PlanFailure(goal_id="g", state="no_path", reason="walls",
                                      cause="static"))
    assert h.tick() == Status.FAILURE and h.ctx.verdict[0] == NavState.NO_PATH


def test_a_planner_not_ready_is_waited_for_then_the_goal_goes_on():
    h = Harness(no_path_retry_s=0.5, planner_ready_wait_s=5.0)
    h.tick()
    h.answer_plan(failure=PlanFailure(goal_id="g", state="rejected", reason="no map yet",
                                      cause="not_ready"))
    h.tick()
    assert h.ctx.verdict is None and h.ctx.state == NavState.ACCEPTED
    assert "no map yet" in h.ctx.reason and h.count(ClearCall) == 0
    for _ in range(int(0.6 / 0.05)):
        h.tick()
    assert h.count(PlanCall) == 2
    h.answer_plan(path=path())
    h.tick()
    assert h.count(SendPath) == 1 and h.ctx.verdict is None


def test_a_planner_not_ready_for_too_long_rejects_with_its_reason():
    h = Harness(no_path_retry_s=0.5, planner_ready_wait_s=2.0)
    h.tick()
    for _ in range(int(3.0 / 0.05)):
        call = h.last(PlanCall)
        if call.seq == h.ctx.pending:
            h.answer_plan(failure=PlanFailure(goal_id="g", state="rejected",
                                              reason="no map yet", cause="not_ready"))
        if h.tick() == Status.FAILURE:
            break
    assert h.ctx.verdict == (NavState.REJECTED, "no map yet")
    assert 2.0 <= h.now <= 3.0


def test_a_late_answer_to_an_earlier_ask_is_taken():
    # a slow planner (a loaded machine) answers the first ask after the sim-time timeout
    # re-asked: that answer is as good as the second's
    h = Harness(plan_timeout_s=1.0, plan_retries=3)
    h.tick()
    first = h.last(PlanCall)
    h.tick(1.01)
    assert h.count(PlanCall) == 2
    h.ctx.deliver(Reply(first.seq, path=path()))
    h.tick()
    assert h.count(SendPath) == 1 and h.ctx.verdict is None


def test_a_late_loss_of_an_earlier_ask_is_not_the_current_asks():
    h = Harness(plan_timeout_s=1.0, plan_retries=3)
    h.tick()
    first = h.last(PlanCall)
    h.tick(1.01)
    h.ctx.deliver(Reply(first.seq, lost="nobody answered"))
    h.tick()
    assert h.count(PlanCall) == 2 and h.ctx.reply is None


def test_to_and_fro_without_getting_nearer_fails_the_attempt_after_stall_s():
    # a way that keeps seeming to open: following, blocked, a new path, following... and never
    # progress_m nearer; after stall_s the attempt fails and the first recovery runs
    h = Harness(stall_s=10.0, progress_m=0.5, blocked_timeout_s=100.0)
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    for k in range(int(9.5 / 0.5)):
        h.follow("following" if k % 2 else "blocked", reason="", d=3.0 + 0.3 * (k % 3))
        h.tick(0.5)
        assert h.tree.running() == "follow 1", k
    h.tick(2.0)  # 10 s after the first report of 3.3 m (the best: 3.0 is not 0.5 m nearer)
    assert "no progress for 10 s: never 0.5 m nearer than 3.30 m" in h.ctx.failure
    assert h.tree.running() != "follow 1"


def test_a_long_way_that_gets_nearer_never_stalls():
    h = Harness(stall_s=10.0, progress_m=0.5, blocked_timeout_s=100.0)
    h.tick()
    h.answer_plan(path=path())
    h.tick()
    for k in range(200):  # 0.11 m/s along a 30 m path, with stops for walkers now and then
        h.follow("blocked" if k % 7 == 0 else "following", d=30.0 - 0.11 * 0.5 * k)
        h.tick(0.5)
    assert h.tree.running() == "follow 1" and h.ctx.failure == ""
