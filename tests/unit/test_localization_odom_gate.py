"""The odometry plausibility gate (services/localization/odom_gate.py), alone."""

from __future__ import annotations

import math
import random

import pytest

from common.config import ConfigError
from services.localization.config import LocalizationConfig
from services.localization.node import gate_limits
from services.localization.odom_gate import GateVerdict, OdometryGate, OdomSample

CFG = LocalizationConfig()
DT = 0.02  # the sim's 50 Hz odometry


def drive(n: int, t0: float = 0.0, x0: float = 0.0, v: float = 0.2, w: float = 0.5,
          theta0: float = 0.0) -> list[OdomSample]:
    """A TurtleBot3-like odometry stream: unicycle at (v, w), 50 Hz."""
    out, x, y, th = [], x0, 0.0, theta0
    for i in range(n):
        x += v * DT * math.cos(th)
        y += v * DT * math.sin(th)
        th = math.remainder(th + w * DT, 2 * math.pi)
        out.append(OdomSample(t0 + (i + 1) * DT, x, y, th, v, w))
    return out


def garbage(rng: random.Random, stamp: float) -> OdomSample:
    """What tests/integration/test_floods.py's rogue puts: poses anywhere in +-3 m."""
    return OdomSample(stamp, rng.uniform(-3, 3), rng.uniform(-3, 3),
                      rng.uniform(-math.pi, math.pi), rng.uniform(-1, 1), rng.uniform(-3, 3))


def test_the_limits_are_the_robots_times_the_margin() -> None:
    lim = gate_limits(CFG)
    assert lim.max_speed_mps == pytest.approx(2.0 * 0.22)
    assert lim.max_turn_radps == pytest.approx(2.0 * 2.84)


def test_a_robot_driving_at_its_limits_passes_every_message() -> None:
    gate = OdometryGate(gate_limits(CFG))
    for v, w in ((0.22, 0.0), (0.0, 2.84), (-0.22, -2.84), (0.22, 2.84)):
        gate = OdometryGate(gate_limits(CFG))
        verdicts = [gate.check(s)[0] for s in drive(500, v=v, w=w)]
        assert set(verdicts) == {GateVerdict.PASS}, (v, w)


def test_a_pose_jump_and_an_impossible_twist_are_dropped_and_counted() -> None:
    gate = OdometryGate(gate_limits(CFG))
    stream = drive(10)
    for s in stream:
        assert gate.check(s)[0] is GateVerdict.PASS
    last = stream[-1]
    jump = OdomSample(last.stamp + DT, last.x + 0.5, last.y, last.theta, 0.2, 0.5)
    verdict, why = gate.check(jump)
    assert verdict is GateVerdict.JUMP and "pose jumped 0.5 m" in why
    spin = OdomSample(last.stamp + DT, last.x, last.y, last.theta + 1.0, 0.2, 0.5)
    verdict, why = gate.check(spin)
    assert verdict is GateVerdict.JUMP and "heading jumped" in why
    fast = OdomSample(last.stamp + DT, last.x, last.y, last.theta, 1.0, 0.0)
    verdict, why = gate.check(fast)
    assert verdict is GateVerdict.TWIST and "v=1 m/s" in why
    assert gate.dropped == {GateVerdict.JUMP: 2, GateVerdict.TWIST: 1}
    # the reference is still the genuine stream: it carries on
    nxt = OdomSample(last.stamp + 2 * DT, last.x + 0.004, last.y, last.theta, 0.2, 0.5)
    assert gate.check(nxt)[0] is GateVerdict.PASS


def test_stamps_not_after_the_reference_are_left_to_the_filter_and_a_restart_reanchors() -> None:
    gate = OdometryGate(gate_limits(CFG))
    stream = drive(100, t0=50.0)
    for s in stream:
        gate.check(s)
    last = stream[-1]
    assert gate.check(last)[0] is GateVerdict.STAMP                 # duplicate
    assert gate.check(stream[-3])[0] is GateVerdict.STAMP           # out of order
    assert gate.reference == last
    # the sim restarted: stamps from 0 again, the robot at the spawn; taken after a chain
    n = CFG.odom_reanchor_count
    respawn = drive(n + 2, t0=0.0)
    verdicts = [gate.check(s)[0] for s in respawn]
    assert verdicts == [GateVerdict.JUMP] * (n - 1) + [GateVerdict.RESTART] + \
        [GateVerdict.PASS] * 2


def test_a_publisher_whose_clock_lags_cannot_restart_the_gate() -> None:
    """Garbage stamped seconds behind (a rogue on a loaded machine reading an old clock) is
    dropped; it never becomes the reference, and the genuine stream keeps passing."""
    rng = random.Random(11)
    gate = OdometryGate(gate_limits(CFG))
    genuine = drive(1000, t0=100.0)
    assert gate.check(genuine[0])[0] is GateVerdict.PASS
    passed = 0
    for s in genuine[1:]:
        for _ in range(5):
            verdict, why = gate.check(garbage(rng, s.stamp - rng.uniform(1.5, 3.0)))
            assert verdict.dropped, verdict
        passed += gate.check(s)[0] is GateVerdict.PASS
    assert passed == len(genuine) - 1
    assert gate.reanchored == 0


def test_garbage_at_5x_the_rate_is_dropped_and_the_genuine_stream_all_passes() -> None:
    rng = random.Random(15)
    gate = OdometryGate(gate_limits(CFG))
    genuine = drive(2000, v=0.2, w=0.3)
    assert gate.check(OdomSample(0.0, 0.0, 0.0, 0.0, 0.0, 0.0))[0] is GateVerdict.PASS
    passed = dropped_garbage = 0
    for s in genuine:
        for _ in range(5):  # the rogue, stamped with the latest clock, between two genuine ones
            verdict, _ = gate.check(garbage(rng, s.stamp - DT / 2))
            dropped_garbage += verdict.dropped or verdict is GateVerdict.STAMP
        verdict, _ = gate.check(s)
        passed += verdict is GateVerdict.PASS
    assert passed == len(genuine)
    assert dropped_garbage == 5 * len(genuine)
    assert gate.reanchored == 0


def test_a_foreign_first_reference_is_left_once_the_genuine_stream_shows_itself() -> None:
    """The first message came from the rogue: the genuine stream, plausible message after
    message, becomes the reference after odom_reanchor_count of them, rogue or not between."""
    rng = random.Random(3)
    gate = OdometryGate(gate_limits(CFG))
    genuine = drive(50, x0=2.0)
    assert gate.check(OdomSample(0.0, -2.0, -2.0, 1.0, 0.0, 0.0))[0] is GateVerdict.PASS
    verdicts = []
    for s in genuine:
        for _ in range(5):
            gate.check(garbage(rng, s.stamp - DT / 2))
        verdicts.append(gate.check(s)[0])
    n = CFG.odom_reanchor_count
    assert verdicts[:n - 1] == [GateVerdict.JUMP] * (n - 1)
    assert verdicts[n - 1] is GateVerdict.REANCHORED
    assert set(verdicts[n:]) == {GateVerdict.PASS}
    assert gate.reanchored == 1


def test_random_garbage_alone_never_anchors_a_chain() -> None:
    rng = random.Random(7)
    gate = OdometryGate(gate_limits(CFG))
    gate.check(drive(1)[0])
    t = 1.0
    for _ in range(20000):
        t += 0.004
        gate.check(garbage(rng, t))
    assert gate.reanchored == 0


@pytest.mark.parametrize("key, value", [("odom_speed_margin", 0.5), ("odom_slack_m", -0.1),
                                        ("odom_reanchor_count", 1)])
def test_bad_gate_config_is_refused_naming_the_key(key: str, value: float) -> None:
    with pytest.raises(ConfigError, match=key):
        LocalizationConfig(**{key: value})
