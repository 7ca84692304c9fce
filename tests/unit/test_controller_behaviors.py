"""Unit tests of the recovery behaviors (spin, backup, wait) on a unicycle the test integrates
itself (sim time only)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.geometry import wrap_angle
from services.controller.behaviors import BehaviorRunner
from services.controller.config import ControllerConfig

CFG = ControllerConfig()


def run(kind: str, amount: float, pose0=(0.0, 0.0, 0.0), walls_x: tuple[float, ...] = (),
        stuck: bool = False, t_max_s: float = 60.0, pose_until_s: float = math.inf,
        cfg: ControllerConfig = CFG):
    """Run one behavior to its end; returns (last command, final pose, commands)."""
    b = BehaviorRunner(cfg)
    assert b.start(kind, amount) is None
    x, y, th = pose0
    t, dt = 0.0, CFG.period_s
    cmds = []
    while t <= t_max_s:
        pts = None
        if walls_x:
            ys = np.arange(-1.0, 1.0, 0.01)
            world = np.vstack([np.column_stack((np.full_like(ys, wx), ys)) for wx in walls_x])
            c, s = math.cos(th), math.sin(th)
            d = world - (x, y)
            pts = np.column_stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]))
        pose = (x, y, th) if t <= pose_until_s else None
        cmd = b.compute(pose, t, pts)
        cmds.append((t, cmd))
        if cmd.state != "recovering":
            break
        if not stuck:
            x += cmd.v * math.cos(th) * dt
            y += cmd.v * math.sin(th) * dt
            th = wrap_angle(th + cmd.w * dt)
        t = round(t + dt, 9)
    return cmds[-1][1], (x, y, th), cmds


@pytest.mark.parametrize("amount", [math.pi / 2, -math.pi / 2, 2 * math.pi, -3.5, 0.01])
def test_spin_turns_the_amount_unwrapped_and_stops(amount):
    last, (x, y, th), cmds = run("spin", amount, (1.0, 2.0, 3.0))
    assert last.state == "succeeded" and "spun" in last.reason
    turned = sum(c.w * CFG.period_s for _, c in cmds)
    assert turned == pytest.approx(amount, abs=CFG.spin_tolerance_rad + 0.01)
    assert abs(wrap_angle(th - (3.0 + amount))) <= CFG.spin_tolerance_rad + 0.01
    assert (x, y) == (1.0, 2.0)
    assert max(abs(c.w) for _, c in cmds) <= CFG.spin_speed_rps + 1e-9
    assert all(c.v == 0.0 for _, c in cmds)


def test_spin_is_refused_with_something_against_the_footprint():
    last, _, _ = run("spin", 1.0, walls_x=(0.11,))
    assert last.state == "failed" and "cannot spin" in last.reason
    # ... but an obstacle a few centimetres off is no reason not to turn in place.
    last, _, _ = run("spin", 1.0, walls_x=(0.14,))
    assert last.state == "succeeded"


def test_backup_drives_the_amount_straight_back():
    last, (x, y, th), cmds = run("backup", 0.3, (0.0, 0.0, 0.5))
    assert last.state == "succeeded"
    assert math.hypot(x, y) == pytest.approx(0.3, abs=0.01)
    assert x < 0 and y < 0 and th == 0.5  # backwards along the heading, no turn
    assert all(-CFG.backup_speed_mps - 1e-9 <= c.v <= 0.0 for _, c in cmds)


def test_backup_never_drives_into_what_is_behind():
    last, (x, _, _), _ = run("backup", 1.0, walls_x=(-0.5,))
    assert last.state == "failed" and "behind the footprint" in last.reason
    assert x - CFG.robot.footprint_radius_m > -0.5  # stopped before touching
    assert (last.v, last.w) == (0.0, 0.0)


def test_wait_holds_still_for_its_sim_time():
    last, pose, cmds = run("wait", 1.5)
    assert last.state == "succeeded" and cmds[-1][0] == pytest.approx(1.5, abs=CFG.period_s)
    assert all((c.v, c.w) == (0.0, 0.0) for _, c in cmds) and pose == (0.0, 0.0, 0.0)


def test_stuck_wheels_and_pose_outage_fail_with_a_reason():
    last, _, cmds = run("spin", 1.0, stuck=True)
    assert last.state == "failed" and "did not finish within" in last.reason
    limit = CFG.behavior_time_factor * 1.0 / CFG.spin_speed_rps + CFG.behavior_time_margin_s
    assert cmds[-1][0] == pytest.approx(limit, abs=2 * CFG.period_s)
    short = ControllerConfig(pose_outage_timeout_s=2.0)
    last, _, cmds = run("backup", 0.5, pose_until_s=0.5, cfg=short)
    assert last.state == "failed" and "no pose from localization for 2.0 s" in last.reason
    stale = [c for t, c in cmds if t > 0.5]
    assert all((c.v, c.w) == (0.0, 0.0) for c in stale)


@pytest.mark.parametrize("kind, amount, needle", [
    ("backup", -0.2, ">= 0 m"), ("wait", -1.0, ">= 0 s"), ("spin", 1e9, "max_behavior_amount"),
    ("dance", 1.0, "unknown behavior"),
])
def test_impossible_behaviors_are_refused(kind, amount, needle):
    b = BehaviorRunner(CFG)
    reason = b.start(kind, amount)
    assert reason is not None and needle in reason and not b.active


def test_a_turn_made_across_a_stale_pose_gap_is_counted_once():
    """On a loaded machine the pose goes stale mid-spin while the robot is still turning (its
    brakes and the command chain lag). The first fresh pose after the gap counts that turn, so
    the spin ends at its amount by truth instead of overshooting by every gap's turn."""
    amount = 2 * math.pi
    b = BehaviorRunner(CFG)
    assert b.start("spin", amount) is None
    th_true, t, dt, w_applied = 0.0, 0.0, CFG.period_s, 0.0
    gaps = [(0.6, 0.9), (1.4, 1.7), (2.0, 2.3)]
    while t <= 30.0:
        stale = any(a <= t < z for a, z in gaps)
        cmd = b.compute(None if stale else (0.0, 0.0, wrap_angle(th_true)), t, None)
        if cmd.state != "recovering":
            break
        if not stale:
            w_applied = cmd.w  # during a gap the robot rolls on at the last command it had
        th_true += w_applied * dt
        t = round(t + dt, 9)
    assert cmd.state == "succeeded", cmd.reason
    assert th_true == pytest.approx(amount, abs=CFG.spin_tolerance_rad + 0.01)


def test_backup_waits_for_a_walker_crossing_behind_it():
    """A walker (r 0.25 m, 0.8 m/s) crosses 0.45 m behind a robot backing up 0.3 m: the backup
    holds until it has passed (no overlap on any tick), then finishes the amount."""
    radius, speed = 0.25, 0.8
    angles = np.linspace(0.0, 2 * math.pi, 24, endpoint=False)
    ring = np.column_stack((np.cos(angles), np.sin(angles))) * radius

    def backup(cfg: ControllerConfig):
        b = BehaviorRunner(cfg)
        assert b.start("backup", 0.3) is None
        x, t, dt, least, held = 0.0, 0.0, CFG.period_s, math.inf, False
        while t <= 20.0:
            centre = np.array([-0.45, -1.6 + speed * t])
            pts = ring + centre - (x, 0.0)  # the robot faces +x: robot frame = map frame - x
            near = np.hypot(pts[:, 0], pts[:, 1]) <= 1.5
            movers = np.column_stack((pts[near], np.tile((0.0, speed), (int(near.sum()), 1))))
            cmd = b.compute((x, 0.0, 0.0), t, pts, movers_robot_frame=movers)
            held |= "something moving" in cmd.reason
            least = min(least, math.hypot(centre[0] - x, centre[1]) - radius
                        - cfg.robot.footprint_radius_m)
            if cmd.state != "recovering":
                return cmd, x, least, held
            x += cmd.v * dt
            t = round(t + dt, 9)
        raise AssertionError("the backup never ended")

    last, x, least, held = backup(CFG)
    assert last.state == "succeeded" and x == pytest.approx(-0.3, abs=0.01)
    assert held and least > 0.0, f"touched the walker (gap {least:.3f} m)"
    # the same crossing with the collision monitor off (the static stop margin alone) touches:
    # the check is what kept it clear
    _, _, least_off, _ = backup(ControllerConfig(collision_monitor=False))
    assert least_off <= 0.0
