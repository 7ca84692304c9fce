"""The goal ledger: every goal's life, from `put` to its one end (pure: no Zenoh, no clock).

One goal is *active* at a time; the ledger holds it, its legs (the `via` waypoints, then the
goal itself) and its deadline, and answers each event with the `Transition` to publish as a
NavStatus. Time enters as an argument (``now_s``, monotonic sim time, see `core.SimClock`).

Transition table (state of the active goal -> event -> new state, reason):

=================  =========================================  ==================================
from               event                                      to (reason)
=================  =========================================  ==================================
(none)             a goal that cannot be used                 rejected (why), never active
(none)             a usable goal                              accepted
any active         a newer goal (preemption: newest wins)     canceled ("preempted"), then the
                                                              new goal accepted
any active         the same id again (an update)              accepted ("updated"), new legs
any active         cancel naming it, or naming no id          canceled ("canceled on request")
any active         its deadline passes (sim time)             failed ("timed out after N s")
any active         the planner rejects a leg                  rejected (the planner's reason)
any active         no path to a leg                           no_path (the planner's reason)
any active         the tree gives up on a leg                 failed (what failed, what was
                                                              tried)
accepted           first path of a leg                        planned
following          next leg's path (waypoint + 1)             planned
recovering         path after a recovery                      planned
planned            the controller drives it                   following
planned/following  the tree runs a recovery                   recovering
recovering         the next recovery                          recovering
planned/following  the controller reached the last leg        succeeded
(restored)         the navigator restarted holding it         failed ("navigator restarted")
=================  =========================================  ==================================

Moving to the state a goal is already in is no transition (a periodic status refresh is the
node's business: `status()`). Every accepted goal ends exactly once: once ended it is no longer
active, so nothing can end it again, and ids ended lately are remembered so that a late event
for one is ignored (``end`` returns None) rather than publishing a second terminal status.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from common.messages import TERMINAL_STATES, NavState

PREEMPTED = "preempted"
CANCELED_ON_REQUEST = "canceled on request"
NAVIGATOR_RESTARTED = "navigator restarted"
ENDED_IDS_KEPT = 256

_ACTIVE = (NavState.ACCEPTED, NavState.PLANNED, NavState.FOLLOWING, NavState.RECOVERING)
_ENDS_ANY = frozenset({NavState.REJECTED, NavState.NO_PATH, NavState.FAILED, NavState.CANCELED})
TRANSITIONS: dict[NavState, frozenset[NavState]] = {
    NavState.ACCEPTED: frozenset({NavState.PLANNED, NavState.RECOVERING}) | _ENDS_ANY,
    NavState.PLANNED: frozenset({NavState.FOLLOWING, NavState.RECOVERING,
                                 NavState.SUCCEEDED}) | _ENDS_ANY,
    NavState.FOLLOWING: frozenset({NavState.PLANNED, NavState.RECOVERING,
                                   NavState.SUCCEEDED}) | _ENDS_ANY,
    NavState.RECOVERING: frozenset({NavState.PLANNED}) | _ENDS_ANY,
}
"""Allowed moves of an active goal (see the table above); ``accepted`` (an update) is allowed
from every active state and is handled by `Ledger.accept`."""


class IllegalTransition(RuntimeError):
    """A move the transition table does not allow: a bug in the caller, named."""


@dataclass(frozen=True)
class Leg:
    """One target of a goal: a `via` waypoint or the goal itself; theta None: any heading."""

    x: float
    y: float
    theta: float | None = None


@dataclass(frozen=True)
class Transition:
    """What to publish: one NavStatus of a goal (the node adds the stamp)."""

    goal_id: str
    state: NavState
    reason: str = ""
    distance_remaining: float = 0.0
    waypoint: int = 0

    @property
    def terminal(self) -> bool:
        return self.state in TERMINAL_STATES


@dataclass
class ActiveGoal:
    goal_id: str
    legs: tuple[Leg, ...]
    deadline_s: float
    accepted_s: float
    state: NavState = NavState.ACCEPTED
    leg: int = 0
    """Index of the leg being driven (NavStatus.waypoint)."""
    reason: str = ""
    distance_remaining: float = 0.0
    extra: dict[str, object] = field(default_factory=dict)

    @property
    def target(self) -> Leg:
        return self.legs[self.leg]

    @property
    def last_leg(self) -> bool:
        return self.leg == len(self.legs) - 1


class Ledger:
    """The active goal and the transitions of every goal (see the module docstring)."""

    def __init__(self, goal_timeout_s: float) -> None:
        if not goal_timeout_s > 0:
            raise ValueError(f"goal_timeout_s must be > 0, got {goal_timeout_s}")
        self.goal_timeout_s = goal_timeout_s
        self.active: ActiveGoal | None = None
        self._ended: deque[str] = deque(maxlen=ENDED_IDS_KEPT)

    # -- what is there -------------------------------------------------------------------

    def status(self) -> Transition | None:
        """The active goal's current status (for the periodic refresh)."""
        g = self.active
        if g is None:
            return None
        return Transition(g.goal_id, g.state, g.reason, g.distance_remaining, g.leg)

    def ended(self, goal_id: str) -> bool:
        return goal_id in self._ended

    def active_ids(self) -> list[str]:
        return [] if self.active is None else [self.active.goal_id]

    # -- events --------------------------------------------------------------------------

    def reject(self, goal_id: str, reason: str) -> Transition:
        """A goal that cannot be used: its one status, `rejected`; the active goal carries on."""
        return Transition(goal_id, NavState.REJECTED, reason)

    def accept(self, goal_id: str, legs: tuple[Leg, ...], now_s: float) -> list[Transition]:
        """A usable goal: it becomes the active one; an older one ends `canceled` "preempted".

        The same id as the active goal is an update: new legs, `accepted` ("updated"), and the
        goal keeps its deadline; no terminal status is published for it.
        """
        if not legs:
            raise ValueError("a goal has at least one leg")
        out: list[Transition] = []
        old = self.active
        if old is not None and old.goal_id == goal_id:
            old.legs, old.leg, old.state = legs, 0, NavState.ACCEPTED
            old.reason, old.distance_remaining, old.extra = "updated", 0.0, {}
            return [Transition(goal_id, NavState.ACCEPTED, "updated", 0.0, 0)]
        if old is not None:
            end = self.end(NavState.CANCELED, PREEMPTED)
            assert end is not None
            out.append(end)
        if goal_id in self._ended:
            self._ended.remove(goal_id)  # an id reused for a new goal
        self.active = ActiveGoal(goal_id, legs, now_s + self.goal_timeout_s, now_s)
        out.append(Transition(goal_id, NavState.ACCEPTED, "", 0.0, 0))
        return out

    def move(self, state: NavState, reason: str = "",
             distance_remaining: float | None = None) -> Transition | None:
        """The active goal moves to a non-terminal `state`; the Transition when it changed."""
        g = self.active
        if g is None:
            return None
        if state in TERMINAL_STATES:
            raise IllegalTransition(f"move to {state}: a terminal state; use end()")
        if distance_remaining is not None:
            g.distance_remaining = distance_remaining
        if state == g.state:
            if reason and reason != g.reason:
                g.reason = reason
            return None
        if state not in TRANSITIONS[g.state]:
            raise IllegalTransition(f"goal {g.goal_id}: {g.state} -> {state} is not allowed")
        g.state, g.reason = state, reason
        return Transition(g.goal_id, state, reason, g.distance_remaining, g.leg)

    def next_leg(self) -> bool:
        """The active goal's leg was reached: on to the next one (True), or it was the last."""
        g = self.active
        if g is None or g.last_leg:
            return False
        g.leg += 1
        return True

    def end(self, state: NavState, reason: str = "",
            distance_remaining: float | None = None) -> Transition | None:
        """The active goal ends in terminal `state`; None when there is none."""
        g = self.active
        if g is None:
            return None
        if state not in TERMINAL_STATES:
            raise IllegalTransition(f"end with {state}: not a terminal state")
        if state not in TRANSITIONS[g.state]:
            raise IllegalTransition(f"goal {g.goal_id}: {g.state} -> {state} is not allowed")
        self.active = None
        self._ended.append(g.goal_id)
        d = g.distance_remaining if distance_remaining is None else distance_remaining
        return Transition(g.goal_id, state, reason, d, g.leg)

    def cancel(self, goal_id: str | None) -> Transition | None:
        """Cancel the active goal (goal_id None, or its id); None when nothing matches."""
        g = self.active
        if g is None or (goal_id is not None and goal_id != g.goal_id):
            return None
        return self.end(NavState.CANCELED, CANCELED_ON_REQUEST)

    def expire(self, now_s: float) -> Transition | None:
        """End the active goal `failed` if its deadline has passed."""
        g = self.active
        if g is None or now_s < g.deadline_s:
            return None
        return self.end(NavState.FAILED, f"timed out after {self.goal_timeout_s:g} s "
                                         "(navigator.goal_timeout_s)")

    def restore(self, goal_ids: list[str]) -> list[Transition]:
        """Goals a previous run of the navigator held: each ends `failed` now."""
        out = []
        for gid in goal_ids:
            if gid in self._ended:
                continue
            self._ended.append(gid)
            out.append(Transition(gid, NavState.FAILED, NAVIGATOR_RESTARTED))
        return out
