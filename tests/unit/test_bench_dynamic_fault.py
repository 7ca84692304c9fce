"""bench_dynamic's at-fault rule: the robot drove itself toward the contact (its last command
moved it, along a heading toward the actor or the obstacle it touched)."""

from __future__ import annotations

import math

import numpy as np

from bench.bench_dynamic import Trace, at_fault
from common import messages as m

PILLAR = np.array([[0.12 + 0.02 * i, 0.0] for i in range(5)])   # cells east of the robot


def trace(v: float, theta: float, actor: m.Actor | None = None) -> Trace:
    t = Trace(occupied=PILLAR)
    for k in range(10):
        stamp = 9.9 + 0.02 * k
        t.truth.append((stamp, 0.0, 0.0))
        t.headings.append((stamp, theta))
    t.drive.append((9.95, v, 0.0))
    if actor is not None:
        t.actors.append(m.Actors(stamp=10.0, actors=[actor]))
    return t


def contact(with_: str, speed: float = 0.2) -> m.Collision:
    return m.Collision(stamp=10.0, x=0.0, y=0.0, with_=with_, robot_speed=speed)


def test_a_robot_stopped_and_pushed_into_a_pillar_is_not_at_fault():
    assert not at_fault(contact("map", 0.22), trace(0.0, 0.0))


def test_driving_into_a_pillar_is_at_fault_and_driving_away_from_it_is_not():
    assert at_fault(contact("map"), trace(0.2, 0.0))             # heading east, into it
    assert not at_fault(contact("map"), trace(0.2, math.pi))     # heading west, away
    assert at_fault(contact("map"), trace(-0.1, math.pi))        # backing east, into it


def test_an_actor_walking_into_a_robot_driving_away_is_not_its_fault():
    walker = m.Actor(id="w", x=0.3, y=0.0, theta=0.0, radius=0.2, vx=-0.7, vy=0.0)
    assert at_fault(contact("w"), trace(0.2, 0.0, walker))       # driving toward it
    assert not at_fault(contact("w"), trace(0.2, math.pi, walker))
    assert not at_fault(contact("w"), trace(0.0, 0.0, walker))   # stopped


def test_a_standing_robot_is_not_at_fault_whatever_its_newest_command_says():
    # lockstep: a command stamped before the contact can reach the sim after it, so the
    # robot stood (0.00 m/s) when the walker touched it, though that command drives it
    walker = m.Actor(id="w", x=0.3, y=0.0, theta=0.0, radius=0.2, vx=-0.7, vy=0.0)
    assert not at_fault(contact("w", 0.0), trace(0.06, 0.0, walker))
    assert not at_fault(contact("map", 0.01), trace(0.06, 0.0))
    assert at_fault(contact("w", 0.04), trace(0.06, 0.0, walker))  # starting off into it
