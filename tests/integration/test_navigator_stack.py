"""The navigator end to end: the headless stack through the launcher (sim, localization,
planner server, controller server, navigator as real processes over a real router), judged
against the sim's ground truth. One representative case each: a three-waypoint goal, a goal
preempted mid-drive, and kill -9 of each service mid-goal."""

from __future__ import annotations

import itertools
import math
import os
import signal
import time

import pytest

from common import messages as m
from tests.support import (Stack, pids_with, robot_moving, terminal_statuses, wait_alive,
                           wait_until)

pytestmark = pytest.mark.integration

RTF = float(os.environ.get("NAVSTACK_TEST_RTF", "5"))
WAYPOINT_TOLERANCE_M = 0.10
SERVICES = ["sim", "localization", "planner", "controller", "navigator"]
PLACES = [(0.55, -1.6), (-1.1, -0.5)]


@pytest.fixture(scope="module")
def stack():
    s = Stack(world="turtlebot3_world", rtf=RTF)
    try:
        yield s
    finally:
        s.close()


def moving(stack: Stack) -> bool:
    return robot_moving(stack, min_speed_mps=0.1, samples=8)


terminals = terminal_statuses


def closest_approach_m(stack: Stack, x: float, y: float, since: float) -> float:
    with stack.run.lock:
        truth = [t for t in stack.run.truth if t.stamp >= since]
    return min((math.hypot(t.x - x, t.y - y) for t in truth), default=math.inf)


@pytest.mark.timeout(200)
def test_a_three_waypoint_goal_visits_each_within_tolerance(stack):
    via = [(-1.1, -0.5), (-0.5, -1.6)]
    goal = m.Goal(x=0.55, y=-1.6, theta=0.0, via=via, id="via-3")
    start = stack.put_goal(goal)
    end = stack.wait_end(goal.id, 150)
    assert end is not None and end.state == m.NavState.SUCCEEDED, (end, stack.launcher.text()[-3000:])
    statuses = stack.run.status_of(goal.id)
    # each waypoint planned, in order; a leg planned again after a recovery repeats its
    # `planned` (on a loaded machine: [0, 1, 1, 2])
    planned = [s.waypoint for s in statuses if s.state == m.NavState.PLANNED]
    assert [w for w, _ in itertools.groupby(planned)] == [0, 1, 2], planned
    # each waypoint reached: the robot stopped within tolerance of it, in order
    for x, y in via:
        assert closest_approach_m(stack, x, y, start) <= WAYPOINT_TOLERANCE_M, (x, y)
    truth = stack.truth()
    assert truth is not None
    assert math.hypot(truth.x - goal.x, truth.y - goal.y) <= WAYPOINT_TOLERANCE_M
    assert len(terminals(stack, goal.id)) == 1


@pytest.mark.timeout(150)
def test_a_goal_preempted_mid_drive_ends_canceled_preempted(stack):
    first = m.Goal(x=-1.6, y=1.2, id="pre-1")
    stack.put_goal(first)
    assert wait_until(lambda: moving(stack), 60), "the robot never moved"
    second = m.Goal(x=-1.1, y=-0.5, id="pre-2")
    stack.put_goal(second)
    end = stack.wait_end(first.id, 10)
    assert end is not None and (end.state, end.reason) == (m.NavState.CANCELED, "preempted"), end
    end2 = stack.wait_end(second.id, 120)
    assert end2 is not None and end2.state == m.NavState.SUCCEEDED, end2
    time.sleep(0.5)
    assert len(terminals(stack, first.id)) == 1 and len(terminals(stack, second.id)) == 1


@pytest.mark.timeout(400)
@pytest.mark.parametrize("victim", ["controller", "planner", "localization", "navigator", "sim"])
def test_kill_9_mid_goal_ends_the_goal_once_and_a_next_goal_succeeds(stack, victim):
    here = stack.truth()
    assert here is not None
    # Two points 2 m apart in the open: drive to the farther one, come back to the other.
    (x, y), back = sorted(PLACES, key=lambda p: -math.hypot(p[0] - here.x, p[1] - here.y))
    goal = m.Goal(x=x, y=y, id=f"kill-{victim}")
    stack.put_goal(goal)
    assert wait_until(lambda: moving(stack), 60), "the robot never moved"
    pids = pids_with(f"services.{victim}", stack.endpoint)
    assert pids, victim
    os.kill(pids[0], signal.SIGKILL)
    assert stack.session is not None
    assert wait_until(lambda: pids_with(f"services.{victim}", stack.endpoint) not in ([], pids),
                      30), f"{victim} was not restarted"
    assert wait_alive(stack.session, "tb3", SERVICES, 60), f"{victim} did not come back"
    if victim == "sim":
        # The sim restarts at its spawn; re-initialise the EKF there (RViz2's "2D Pose Estimate").
        assert wait_until(lambda: stack.truth() is not None and stack.truth().stamp < 5.0, 20)
        t = stack.truth()
        stack.session.put(stack.keys.initialpose,
                          m.encode(m.Pose2D(stamp=0.0, x=t.x, y=t.y, theta=t.theta)))
    end = stack.wait_end(goal.id, 150)
    assert end is not None, f"goal {goal.id} never ended\n" + stack.launcher.text()[-4000:]
    print(f"kill -9 {victim}: goal {goal.id} {end.state} ({end.reason})")
    if victim == "navigator":
        assert (end.state, end.reason) == (m.NavState.FAILED, "navigator restarted"), end
    else:
        assert end.state in (m.NavState.SUCCEEDED, m.NavState.FAILED), end
        if end.state == m.NavState.FAILED:
            assert end.reason
    time.sleep(1.0)
    assert len(terminals(stack, goal.id)) == 1, terminals(stack, goal.id)
    assert f"{victim} exited with code -9; restarting" in stack.launcher.text()
    nxt = stack.goal(*back, goal_id=f"after-{victim}", timeout_s=150)
    assert nxt.state == m.NavState.SUCCEEDED, (nxt, stack.launcher.text()[-3000:])
