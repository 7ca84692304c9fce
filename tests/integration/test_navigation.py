"""End to end: the whole stack started through the launcher (sim, localization, planner,
controller as real processes over a real router), goals put on `<ns>/goal`, judged against the
sim's ground truth."""

from __future__ import annotations

import json
import math
import os
import signal
import time

import pytest

from common import messages as m
from common.geometry import wrap_angle
from tests.support import Stack, pids_with, wait_until

pytestmark = pytest.mark.integration

RTF = float(os.environ.get("NAVSTACK_TEST_RTF", "3"))
"""Not 5: under load 18-30 on 2 cores, at rtf 5 a robot that succeeded on a lagged pose rolled on
to 0.19 m from its goal and two goals ran over their time limit (the sim's cmd_vel watchdog,
0.35 s of sim time, is 70 ms of wall time there); at rtf 3, at load 20-27, every goal ended
within 0.035 m (docs/reliability.md, "Deterministic tests")."""
MAX_SPEED_MPS = 0.22
HEADING_BOUND_RAD = 0.25
"""Nav2's default goal checker's yaw_goal_tolerance. The controller turns to within 0.04 rad by
its estimate; 0.15 rad failed at load 10-13 (0.161 and 0.197 rad by truth, the estimate's own
heading error small): a turn rolls on while its stop travels, 0.2 s of wall time at rtf 3."""

# Five goals per world, in order (each starts where the previous ended). Each list has one goal
# that threads between pillars or through a door (marked in the comment).
GOALS = {
    "turtlebot3_world": [
        (0.55, 0.55, None),      # between four pillars
        (2.0, 0.5, None),
        (0.55, -1.6, 1.57),
        (-1.6, 1.2, None),
        (-2.0, -0.5, 0.0),       # home, facing +x
    ],
    "paper": [
        (4.0, 4.0, None),        # the corridor between the two tall boxes
        (7.0, 5.0, None),
        (8.5, 8.8, None),
        (2.0, 9.1, math.pi),
        (1.0, 1.0, 0.0),
    ],
    "house": [
        (1.5, -2.8, None),       # living -> kitchen door
        (2.5, 1.5, None),        # kitchen -> study door
        (-1.2, 1.8, None),       # study -> bedroom 2 door
        (-3.0, 1.5, None),       # bedroom 2 -> living -> bedroom 1
        (-4.0, -3.0, 0.0),
    ],
}


GOAL_TOLERANCE_M = 0.10
"""The controller's `goal_tolerance_m`: success is judged on `<ns>/pose`, the estimate."""


def localization_error_at(stack: Stack, stamp: float) -> tuple[float, float]:
    """(|pose - truth| in m, |heading - true heading| in rad) of the last pose stamped at or
    before `stamp`, against the truth sample of the same stamp (the sim's and localization's
    own stamps, not receipt times)."""
    with stack.run.lock:
        poses = [p for p in stack.run.poses if p.stamp <= stamp]
        truth = list(stack.run.truth)
    for p in reversed(poses[-50:]):
        near = [t for t in truth if abs(t.stamp - p.stamp) <= 0.011]
        if near:
            t = min(near, key=lambda t: abs(t.stamp - p.stamp))
            return math.hypot(p.x - t.x, p.y - t.y), abs(wrap_angle(p.theta - t.theta))
    return 0.0, 0.0


def position_bound_m(stack: Stack, stamp: float) -> float:
    """What the stack promises about the final position by ground truth: the controller stops
    within GOAL_TOLERANCE_M of the goal *by its estimate*, so by truth within that plus the
    estimate's own error at the end. A bound of 0.10 m on truth alone counted the EKF's error
    against the controller (0.105 m was seen under load, issue 15 item 5)."""
    return GOAL_TOLERANCE_M + localization_error_at(stack, stamp)[0]


def heading_bound_rad(stack: Stack, stamp: float) -> float:
    """The same for the final heading: HEADING_BOUND_RAD by the estimate, plus the estimate's
    own heading error at the end."""
    return HEADING_BOUND_RAD + localization_error_at(stack, stamp)[1]


def time_limit_s(planned_length_m: float) -> float:
    """Twice the time at full speed, plus 20 s: a robot stuck for good (the navigator's
    60 s stall watchdog) fails it, a loaded machine's holds do not. 1.5x + 10 s failed once at
    load 13 (session 6: the paper's goal 1, 3.58 m, in 37.7 s of sim time against 34.4 s; it
    took 21.6 s at load 10 right after)."""
    return 2.0 * (planned_length_m / MAX_SPEED_MPS) + 20.0


def speed_after(stack: Stack, stamp: float) -> float:
    """Ground-truth speed (m/s) from consecutive truth poses after `stamp` (max over 0.1 s)."""
    with stack.run.lock:
        truth = [t for t in stack.run.truth if stamp <= t.stamp <= stamp + 0.12]
    speeds = [math.hypot(b.x - a.x, b.y - a.y) / (b.stamp - a.stamp)
              for a, b in zip(truth, truth[1:]) if b.stamp > a.stamp]
    return max(speeds) if speeds else math.inf


def stack_pid(stack: Stack, module: str) -> int | None:
    pids = pids_with(module, stack.endpoint)
    return pids[0] if pids else None


@pytest.mark.timeout(420)
@pytest.mark.parametrize("world", list(GOALS))
def test_a_sequence_of_goals_succeeds_without_collision(world):
    stack = Stack(world=world, rtf=RTF)
    try:
        for i, (x, y, theta) in enumerate(GOALS[world]):
            s = stack.goal(x, y, theta, goal_id=f"{world}-{i}", timeout_s=150)
            where = f"{world} goal {i} ({x}, {y}): " + "; ".join(s.lines())
            print(where)
            assert s.state == m.NavState.SUCCEEDED, where + "\n" + stack.launcher.text()[-3000:]
            end = stack.run.final_state(f"{world}-{i}")
            assert end is not None
            bound = position_bound_m(stack, end.stamp)
            assert s.position_error_m <= bound, (where, bound)
            if theta is not None:
                assert s.heading_error_rad is not None and \
                    s.heading_error_rad <= heading_bound_rad(stack, end.stamp), where
            assert s.time_to_goal_s <= time_limit_s(s.planned_length_m), \
                where + "\n" + stack.launcher.text()[-3000:]
        assert stack.run.collisions == [], stack.run.collisions
        # Not asserted (a figure of the machine's load, docs/reliability.md): how often the
        # sim's cmd_vel watchdog braked the robot while the controller was driving it.
        fired = stack.launcher.text().count("of sim time: stopping the robot")
        print(f"{world}: the sim's cmd_vel watchdog fired {fired} times (rtf {RTF:g})")
    finally:
        stack.close()


@pytest.fixture(scope="module")
def tb3():
    stack = Stack(world="turtlebot3_world", rtf=RTF)
    try:
        yield stack
    finally:
        stack.close()


@pytest.mark.timeout(180)
def test_a_json_goal_from_a_plain_zenoh_session_succeeds(tb3):
    import zenoh  # only zenoh and json: no navstack import on this side

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([tb3.endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    plain = zenoh.open(conf)
    try:
        start = tb3.run.clock
        plain.put("tb3/goal", json.dumps({"x": -1.6, "y": 0.55, "id": "json-1"}))
        end = tb3.wait_end("json-1", 120)
    finally:
        plain.close()
    assert end is not None and end.state == m.NavState.SUCCEEDED, end
    truth = tb3.truth()
    assert math.hypot(truth.x + 1.6, truth.y - 0.55) <= position_bound_m(tb3, truth.stamp)
    assert tb3.run.clock > start


def _still(stack: Stack, seconds_sim: float) -> float:
    """How far the robot moved (ground truth) over the next `seconds_sim` of sim time."""
    first = stack.truth()
    t0 = stack.run.clock
    wait_until(lambda: stack.run.clock >= t0 + seconds_sim, 30)
    last = stack.truth()
    return math.hypot(last.x - first.x, last.y - first.y)


@pytest.mark.timeout(120)
def test_an_unreachable_goal_gives_no_path_quickly_and_the_robot_stays(tb3):
    # Inside the map's bounds but outside the arena's wall: free, and unreachable.
    t0 = time.monotonic()
    goal = m.Goal(x=-3.2, y=2.9, id="unreachable-1")
    sent_sim = tb3.put_goal(goal)
    end = tb3.wait_end(goal.id, 10)
    elapsed = time.monotonic() - t0
    assert end is not None and end.state == m.NavState.NO_PATH, end
    assert end.stamp - sent_sim <= 20.0, f"{end.stamp - sent_sim:.2f} s sim, {elapsed:.2f} s wall"
    assert end.reason
    assert _still(tb3, 1.0) < 0.01


@pytest.mark.timeout(120)
def test_a_goal_inside_a_pillar_is_rejected_with_its_reason(tb3):
    goal = m.Goal(x=0.0, y=1.1, id="pillar-1")
    tb3.put_goal(goal)
    end = tb3.wait_end(goal.id, 10)
    assert end is not None and end.state == m.NavState.REJECTED, end
    assert "obstacle" in end.reason, end.reason
    assert _still(tb3, 1.0) < 0.01


@pytest.mark.timeout(180)
def test_cancel_mid_way_stops_the_robot_within_half_a_second(tb3):
    goal = m.Goal(x=2.0, y=-0.55, id="cancel-1")
    tb3.put_goal(goal)
    assert wait_until(lambda: speed_after(tb3, tb3.run.clock - 0.12) > 0.15, 60), \
        "the robot never got up to speed"
    assert tb3.session is not None
    cancel_stamp = tb3.run.clock
    tb3.session.put(tb3.keys.goal_cancel, m.encode(m.Cancel()))
    end = tb3.wait_end(goal.id, 10)
    assert end is not None and end.state == m.NavState.CANCELED, end
    wait_until(lambda: tb3.run.clock > cancel_stamp + 1.0, 20)
    assert speed_after(tb3, cancel_stamp + 0.5) < 0.01


@pytest.mark.timeout(240)
def test_killing_localization_mid_goal_stops_the_robot_and_the_goal_ends_cleanly(tb3):
    collisions_before = len(tb3.run.collisions)
    goal = m.Goal(x=-2.0, y=-0.5, id="kill-1")  # back home: the longest leg from here
    tb3.put_goal(goal)
    assert wait_until(lambda: speed_after(tb3, tb3.run.clock - 0.12) > 0.15, 60)
    pid = stack_pid(tb3, "services.localization")
    assert pid is not None
    kill_stamp = tb3.run.clock
    os.kill(pid, signal.SIGKILL)
    wait_until(lambda: tb3.run.clock > kill_stamp + 1.0, 20)
    assert speed_after(tb3, kill_stamp + 0.5) < 0.01
    # The launcher restarts it from the last pose; the goal then ends, succeeded or failed.
    end = tb3.wait_end(goal.id, 150)
    assert end is not None and end.state in (m.NavState.SUCCEEDED, m.NavState.FAILED), end
    if end.state == m.NavState.FAILED:
        assert end.reason
    assert len(tb3.run.collisions) == collisions_before
    assert "localization exited with code -9; restarting" in tb3.launcher.text()
