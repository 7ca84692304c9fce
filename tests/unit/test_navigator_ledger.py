"""The goal ledger: every row of its transition table, preemption, cancel, via order, timeouts,
and exactly one terminal status per accepted goal."""

from __future__ import annotations

import pytest

from common.messages import TERMINAL_STATES, NavState
from services.navigator.ledger import (CANCELED_ON_REQUEST, NAVIGATOR_RESTARTED, PREEMPTED,
                                       TRANSITIONS, IllegalTransition, Ledger, Leg)

ONE = (Leg(1.0, 2.0),)
VIA = (Leg(0.5, 0.0), Leg(1.0, 0.5, 0.0), Leg(2.0, 1.0))


def drive(ledger: Ledger, *states: NavState) -> None:
    for s in states:
        ledger.move(s)


def test_a_usable_goal_is_accepted_and_becomes_active():
    ledger = Ledger(100.0)
    (tr,) = ledger.accept("a", ONE, now_s=5.0)
    assert (tr.goal_id, tr.state, tr.waypoint) == ("a", NavState.ACCEPTED, 0)
    assert ledger.active is not None and ledger.active.deadline_s == 105.0
    assert ledger.active_ids() == ["a"]


def test_a_rejected_goal_never_becomes_active_and_leaves_the_active_one_alone():
    ledger = Ledger(100.0)
    ledger.accept("a", ONE, 0.0)
    tr = ledger.reject("bad", "NaN")
    assert (tr.goal_id, tr.state, tr.reason) == ("bad", NavState.REJECTED, "NaN")
    assert tr.terminal and ledger.active is not None and ledger.active.goal_id == "a"


@pytest.mark.parametrize("path,end", [
    ((NavState.PLANNED,), NavState.SUCCEEDED),
    ((NavState.PLANNED, NavState.FOLLOWING), NavState.SUCCEEDED),
    ((), NavState.REJECTED), ((), NavState.NO_PATH), ((), NavState.FAILED),
    ((NavState.PLANNED, NavState.FOLLOWING), NavState.NO_PATH),
    ((NavState.PLANNED, NavState.FOLLOWING, NavState.RECOVERING), NavState.FAILED),
    ((NavState.PLANNED, NavState.FOLLOWING, NavState.RECOVERING, NavState.PLANNED,
      NavState.FOLLOWING), NavState.SUCCEEDED),
    ((NavState.RECOVERING,), NavState.REJECTED),
])
def test_every_allowed_path_through_the_table_ends_once(path, end):
    ledger = Ledger(100.0)
    ledger.accept("a", ONE, 0.0)
    for s in path:
        tr = ledger.move(s)
        assert tr is not None and tr.state == s
    tr = ledger.end(end, "why")
    assert tr is not None and tr.state == end and tr.terminal
    assert ledger.active is None and ledger.ended("a")
    assert ledger.end(NavState.FAILED) is None  # nothing left to end: no second terminal


@pytest.mark.parametrize("frm", list(TRANSITIONS))
def test_moves_outside_the_table_are_refused(frm):
    all_states = set(NavState)
    for to in all_states - TRANSITIONS[frm] - {frm, NavState.ACCEPTED}:
        ledger = Ledger(100.0)
        ledger.accept("a", ONE, 0.0)
        g = ledger.active
        assert g is not None
        g.state = frm
        with pytest.raises(IllegalTransition):
            if to in TERMINAL_STATES:
                ledger.end(to)
            else:
                ledger.move(to)


def test_succeeded_only_after_a_path():
    ledger = Ledger(100.0)
    ledger.accept("a", ONE, 0.0)
    with pytest.raises(IllegalTransition):
        ledger.end(NavState.SUCCEEDED)
    ledger.move(NavState.RECOVERING)
    with pytest.raises(IllegalTransition):
        ledger.end(NavState.SUCCEEDED)


def test_terminal_states_cannot_be_moved_to():
    ledger = Ledger(100.0)
    ledger.accept("a", ONE, 0.0)
    with pytest.raises(IllegalTransition):
        ledger.move(NavState.CANCELED)
    with pytest.raises(IllegalTransition):
        ledger.end(NavState.FOLLOWING)


def test_moving_to_the_same_state_is_no_transition_but_keeps_figures():
    ledger = Ledger(100.0)
    ledger.accept("a", ONE, 0.0)
    assert ledger.move(NavState.PLANNED, distance_remaining=3.0) is not None
    assert ledger.move(NavState.PLANNED, "again", 2.5) is None
    st = ledger.status()
    assert st is not None and st.distance_remaining == 2.5 and st.reason == "again"


def test_a_newer_goal_preempts_the_older_which_ends_canceled_preempted():
    ledger = Ledger(100.0)
    ledger.accept("a", ONE, 0.0)
    drive(ledger, NavState.PLANNED, NavState.FOLLOWING)
    out = ledger.accept("b", ONE, 1.0)
    assert [(t.goal_id, t.state, t.reason) for t in out] == [
        ("a", NavState.CANCELED, PREEMPTED), ("b", NavState.ACCEPTED, "")]
    assert ledger.active is not None and ledger.active.goal_id == "b"


def test_the_same_id_again_updates_the_goal_without_a_terminal_status():
    ledger = Ledger(100.0)
    ledger.accept("a", ONE, 0.0)
    drive(ledger, NavState.PLANNED, NavState.FOLLOWING)
    out = ledger.accept("a", VIA, 50.0)
    assert [(t.goal_id, t.state, t.reason) for t in out] == [("a", NavState.ACCEPTED, "updated")]
    g = ledger.active
    assert g is not None and g.legs == VIA and g.leg == 0 and g.deadline_s == 100.0


def test_cancel_by_id_and_of_the_active_goal():
    ledger = Ledger(100.0)
    ledger.accept("a", ONE, 0.0)
    assert ledger.cancel("other") is None and ledger.active is not None
    tr = ledger.cancel("a")
    assert tr is not None and (tr.state, tr.reason) == (NavState.CANCELED, CANCELED_ON_REQUEST)
    assert ledger.cancel(None) is None  # nothing active any more
    ledger.accept("b", ONE, 0.0)
    tr = ledger.cancel(None)
    assert tr is not None and tr.goal_id == "b" and tr.state == NavState.CANCELED


def test_via_legs_are_visited_in_order_and_the_waypoint_index_follows():
    ledger = Ledger(100.0)
    ledger.accept("a", VIA, 0.0)
    seen = []
    for i in range(len(VIA)):
        g = ledger.active
        assert g is not None
        seen.append((g.leg, g.target))
        tr = ledger.move(NavState.PLANNED)
        assert tr is not None and tr.waypoint == i
        ledger.move(NavState.FOLLOWING)
        more = ledger.next_leg()
        assert more == (i < len(VIA) - 1)
    assert seen == list(enumerate(VIA))
    tr = ledger.end(NavState.SUCCEEDED)
    assert tr is not None and tr.waypoint == len(VIA) - 1


def test_a_goal_times_out_on_sim_time():
    ledger = Ledger(10.0)
    ledger.accept("a", ONE, 100.0)
    assert ledger.expire(109.99) is None
    tr = ledger.expire(110.0)
    assert tr is not None and tr.state == NavState.FAILED and "timed out after 10 s" in tr.reason
    assert ledger.expire(200.0) is None


def test_restored_goals_end_failed_navigator_restarted_once():
    ledger = Ledger(10.0)
    out = ledger.restore(["a", "b"])
    assert [(t.goal_id, t.state, t.reason) for t in out] == [
        ("a", NavState.FAILED, NAVIGATOR_RESTARTED), ("b", NavState.FAILED, NAVIGATOR_RESTARTED)]
    assert ledger.restore(["a"]) == []


def test_exactly_one_terminal_status_per_accepted_goal_whatever_the_events():
    import random

    rng = random.Random(7)
    ledger = Ledger(5.0)
    lives: list[list] = []  # [goal_id, terminal statuses seen] per acceptance
    now = 0.0
    for _ in range(5000):
        now += rng.random()
        e = rng.randrange(5)
        out = []
        if e == 0:
            out = ledger.accept(f"g{rng.randrange(20)}", ONE, now)
        elif e == 1:
            out = [ledger.cancel(rng.choice([None, "g1", "g2"]))]
        elif e == 2:
            out = [ledger.expire(now)]
        elif e == 3 and ledger.active is not None:
            nxt = sorted(s for s in TRANSITIONS[ledger.active.state] if s not in TERMINAL_STATES)
            out = [ledger.move(rng.choice(nxt))]
        elif e == 4 and ledger.active is not None:
            ends = sorted(s for s in TRANSITIONS[ledger.active.state] if s in TERMINAL_STATES)
            out = [ledger.end(rng.choice(ends))]
        for tr in out:
            if tr is None:
                continue
            if tr.state == NavState.ACCEPTED and tr.reason != "updated":
                lives.append([tr.goal_id, 0])
            elif tr.terminal:
                life = next(lv for lv in reversed(lives) if lv[0] == tr.goal_id)
                life[1] += 1
    active = ledger.active.goal_id if ledger.active else None
    assert len(lives) > 100
    for n, (gid, terminals) in enumerate(lives):
        last_life_of_active = gid == active and all(lv[0] != gid for lv in lives[n + 1:])
        assert terminals == (0 if last_life_of_active else 1), (n, gid, terminals)
