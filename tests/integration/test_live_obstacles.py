"""Live obstacles end to end (issue 13, item 6): the whole stack through the launcher (sim,
localization, planner with its obstacle layer, controller with its collision monitor,
navigator) on small worlds whose obstacles the map does not show.

* a box across the planned path: the robot replans round it and arrives without touching it;
* a pedestrian crossing in front: the robot slows or stops, then carries on and succeeds;
* a corridor blocked for good: the goal ends `failed` with a reason that names every recovery
  tried (clear, spin, back up, wait), within the navigator's time (short recoveries here).

They need the navigator (services/navigator, issue 12's other half) in the stack: until it is
on this branch the module is skipped, with that reason.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from common import messages as m
from tests.support import Recorder, Stack

pytest.importorskip("services.navigator", reason="the navigator (services/navigator) is not "
                    "on this branch yet: the end-to-end live-obstacle tests need it")
pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]
RTF = 4.0
"""Not faster: at rtf 8 a controller starved for 50-100 ms of wall time on a loaded machine
(load 6 on 2 cores) is 0.4-0.8 s of sim time behind, the sim drives on its last command
(cmd_timeout_s 0.35 s), and the robot touched the crate at 0.22 m/s in two of these tests."""
ROBOT_RADIUS_M = 0.105

ROOM = """
name = "{name}"
spawn = [-4.5, 0.0, 0.0]
[grid]
resolution_m = 0.05
origin = [-5.5, -2.0]
size_m = [11.0, 4.0]
[[walls]]
points = [[-5.0, -1.5], [5.0, -1.5], [5.0, 1.5], [-5.0, 1.5]]
thickness_m = 0.1
closed = true
[[landmarks]]
at = [-4.5, 1.3]
[[landmarks]]
at = [-3.0, -1.3]
[[landmarks]]
at = [-1.5, 1.3]
[[landmarks]]
at = [0.0, -1.3]
[[landmarks]]
at = [1.5, 1.3]
[[landmarks]]
at = [3.0, -1.3]
[[landmarks]]
at = [4.5, 1.3]
"""
GOAL = (4.3, 0.0)
"""9 m from the spawn: what lies past the middle is beyond the lidar's 3.5 m at the start."""


def world(tmp_path: Path, name: str, extra: str) -> str:
    path = tmp_path / f"{name}.toml"
    path.write_text(ROOM.format(name=name) + extra)
    return str(path)


def test_a_box_across_the_path_makes_the_robot_replan_and_arrive_untouched(tmp_path):
    box = """
[[unmapped]]
shape = "box"
center = [1.0, 0.0]
size = [0.4, 1.2]
"""
    stack = Stack(world=world(tmp_path, "box_across", box), rtf=RTF)
    try:
        s = stack.goal(*GOAL, None, goal_id="around", timeout_s=150)
        with stack.run.lock:
            paths = [p for p in stack.run.paths if p.goal_id == "around" and len(p.poses)]
            truth = [(t.x, t.y) for t in stack.run.truth]
        assert s.state == "succeeded", (s.state, s.reason)
        assert s.collisions == 0 and not stack.run.collisions
        # the first path (the map alone shows no box) runs straight through it; a later one
        # goes round: it never comes within the robot's radius of the box
        first = paths[0].poses
        assert np.abs(first[:, 1]).max() < 0.3
        assert len(paths) >= 2
        assert any(np.abs(p.poses[:, 1]).max() > 0.6 for p in paths[1:])
        xy = np.array(truth)
        near = np.abs(xy[:, 0] - 1.0) <= 0.2 + ROBOT_RADIUS_M
        assert np.all(np.abs(xy[near, 1]) >= 0.6 + ROBOT_RADIUS_M - 0.01)
    finally:
        stack.close()


def test_a_pedestrian_crossing_in_front_slows_or_stops_the_robot_then_it_succeeds(tmp_path):
    # it steps out when the robot comes within 2 m, crosses x = 0.3 at 0.4 m/s and walks on
    # along the south wall (back 20 s later): it crosses about 1 m ahead of the robot
    walker = """
[[actors]]
id = "walker"
radius_m = 0.25
speed_mps = 0.4
waypoints = [[0.3, 1.2], [0.3, -1.2], [4.7, -1.2]]
mode = "cross"
start_within_m = 2.0
"""
    stack = Stack(world=world(tmp_path, "crossing", walker), rtf=RTF)
    assert stack.session is not None
    actors = Recorder(stack.session, stack.keys.actors, m.Actors)
    states = Recorder(stack.session, stack.keys.controller_state, m.FollowState)
    cmds = Recorder(stack.session, stack.keys.cmd_vel, m.Twist)
    try:
        s = stack.goal(*GOAL, None, goal_id="cross", timeout_s=150)
        assert s.state == "succeeded", (s.state, s.reason)
        with stack.run.lock:
            truth = list(stack.run.truth)
            collisions = list(stack.run.collisions)
        seen = actors.messages
        assert seen, "no <ns>/sim/actors"
        # when the pedestrian was in the robot's way ahead (across its lane, within 2 m)
        ts = np.array([t.stamp for t in truth])
        close = []
        for a in seen:
            i = int(np.clip(np.searchsorted(ts, a.stamp), 0, len(ts) - 1))
            w = a.actors[0]
            lane = w.radius + ROBOT_RADIUS_M + 0.1
            if abs(w.y - truth[i].y) < lane and 0.0 < w.x - truth[i].x < 2.0:
                close.append(a.stamp)
        assert close, "the pedestrian never came close: the scenario did not happen"
        v_near = [c.v for c in cmds.messages if close[0] <= c.stamp <= close[-1]]
        slowed = bool(v_near) and min(v_near) < 0.1
        stopped = any(st.state == "blocked" for st in states.messages)
        assert slowed or stopped, f"min v near the pedestrian {min(v_near, default=None)}"
        # no contact the robot drove into (the pedestrian does not yield: one walking into a
        # standing robot would not be the robot's fault)
        assert all(c.robot_speed <= 0.02 for c in collisions), [
            (c.stamp, c.robot_speed) for c in collisions]
    finally:
        for r in (actors, states, cmds):
            r.close()
        stack.close()


FAST_RECOVERIES = {"goal_timeout_s": 600.0, "blocked_timeout_s": 2.0, "spin_rad": 0.5,
                   "plan_timeout_s": 20.0, "no_path_wait_s": 2.0, "no_path_retry_s": 0.5,
                   "backup_m": 0.1, "wait_s": 1.0, "behavior_timeout_s": 10.0, "stall_s": 10.0}
"""The blocked corridor's navigator: the same recoveries (clear, spin, back up, wait), short."""


def profile(tmp_path: Path, navigator: dict[str, float]) -> str:
    """The headless profile with these `[navigator]` settings."""
    from launch.profile import profile_path

    text = profile_path("headless").read_text()
    head, sep, tail = text.partition("\n[navigator]\n")
    assert sep, "the headless profile has no [navigator] table"
    lines = "".join(f"{k} = {v!r}\n" for k, v in navigator.items())
    kept = "".join(line + "\n" for line in tail.splitlines()
                   if line.split("=")[0].strip() not in navigator)
    path = tmp_path / "fast_recoveries.toml"
    path.write_text(head + sep + lines + kept)
    return str(path)


def test_a_corridor_blocked_for_good_ends_failed_with_the_recoveries_named(tmp_path):
    crate = """
[[unmapped]]
shape = "box"
center = [1.0, 0.0]
size = [0.4, 3.0]
"""
    stack = Stack(world=world(tmp_path, "blocked", crate), rtf=RTF,
                  profile=profile(tmp_path, FAST_RECOVERIES))
    try:
        s = stack.goal(*GOAL, None, goal_id="never", timeout_s=120)
        # the static map reaches the goal: the way closed by the crate ends `failed` once the
        # recoveries are spent (Nav2's semantics), never `no_path`
        log = "\n".join(line for line in stack.launcher.text().splitlines()
                        if "planner" in line or "navigator" in line)[-6000:]
        print(f"blocked corridor: {s.state} after {s.time_to_goal_s:.0f} s of sim time")
        assert s.state == "failed", (s.state, s.reason, log)
        for tried in ("clear", "spin", "back up", "wait"):
            assert tried in s.reason, (s.reason, log)
        # never driven into the crate: a contact only at a standstill (pressed by the tyres)
        with stack.run.lock:
            collisions = list(stack.run.collisions)
            truth = [(t.x, t.y) for t in stack.run.truth]
        assert all(c.robot_speed <= 0.02 for c in collisions), [
            (c.stamp, c.robot_speed) for c in collisions]
        assert max(x for x, _ in truth) < 1.0 - 0.2 - ROBOT_RADIUS_M
        assert s.time_to_goal_s < FAST_RECOVERIES["goal_timeout_s"]
    finally:
        stack.close()
