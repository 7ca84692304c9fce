"""The behaviour tree that drives one leg of a goal (py_trees), pure: no Zenoh, no clock.

Shape (built from the `[navigator]` table; the recoveries and their order are data)::

    navigate (Selector, memory)                      first child that succeeds wins
    +-- attempt 1 (Sequence, memory)
    |   +-- plan 1          ComputePath: get <ns>/planner/plan, wait for the answer
    |   +-- follow 1        FollowPath: publish <ns>/path, watch <ns>/controller/state,
    |                       replan on a timer, when blocked, when the costmap blocks the path
    +-- after clear (Sequence, memory)
    |   +-- clear           Clear: get <ns>/planner/clear (the obstacle layer)
    |   +-- attempt 2       plan 2, follow 2
    +-- after spin          Behavior spin on <ns>/controller/behavior, then attempt 3
    +-- after backup        Behavior backup, then attempt 4
    +-- after wait          Behavior wait, then attempt 5

The root fails when every attempt failed; the reason names the last failure and every
recovery tried. A *verdict* (the planner rejected the leg, or its first plan finds no path even
with the obstacle layer cleared, or the planner does not answer) ends the goal at once: each later
node sees it and fails without acting, so no recovery runs for a goal that cannot be reached.

The leaves talk to the world through a `LegContext`: the node writes what arrived (plan and
clear replies, the controller's FollowState for this goal, a costmap that blocks the path,
services that came back) and reads what the leaves asked for (`requests`), so a test can drive
the tree with a fake clock and no network. Leaves never block: a query is a request now and a
reply on a later tick.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from typing import Any

import py_trees
from py_trees.common import Status

from common.messages import (Behavior, BehaviorKind, FollowPhase, FollowState, NavState, Path,
                             PlanFailure, PlanFailureCause, PlanFailureState, PlanRequest)
from services.navigator.config import NavigatorConfig
from services.navigator.ledger import Leg

# -- what the tree asks the node to do --------------------------------------------------------


@dataclass(frozen=True)
class PlanCall:
    seq: int
    request: PlanRequest


@dataclass(frozen=True)
class ClearCall:
    seq: int


@dataclass(frozen=True)
class SendPath:
    path: Path


@dataclass(frozen=True)
class SendBehavior:
    behavior: Behavior


Request = PlanCall | ClearCall | SendPath | SendBehavior


@dataclass(frozen=True)
class Reply:
    """The answer to a PlanCall or ClearCall: `path` (ok), `failure`, or `lost` (why none)."""

    seq: int
    path: Path | None = None
    failure: PlanFailure | None = None
    text: str = ""
    lost: str = ""


@dataclass
class LegContext:
    """Everything the leaves of one leg read and write (see the module docstring)."""

    cfg: NavigatorConfig
    goal_id: str
    leg: Leg
    planner: str
    heuristic: str
    seq: Iterator[int] = field(default_factory=lambda: itertools.count(1))
    now_s: float = 0.0
    wall_s: float | None = None
    """Monotonic wall time at the tick (None: not kept, as in the pure tests), for the
    wall-time floor of `overdue`."""
    # -- inputs, written by the node -----------------------------------------------------
    follow: FollowState | None = None
    """The controller's latest FollowState for this goal since the last path or behavior."""
    reply: Reply | None = None
    path_blocked: str = ""
    """Where the costmap blocks the remaining path ("" : it does not)."""
    controller_back: bool = False
    planner_back: bool = False
    planner_alive: bool = True
    controller_alive: bool = True
    # -- outputs, read by the node -------------------------------------------------------
    requests: list[Request] = field(default_factory=list)
    path: Path | None = None
    """The path the controller was last sent for this leg."""
    state: NavState = NavState.ACCEPTED
    """What NavStatus should say (planned, following, recovering)."""
    distance_remaining: float = 0.0
    reason: str = ""
    verdict: tuple[NavState, str] | None = None
    """Set when the leg cannot be reached whatever is tried: the goal ends so."""
    failure: str = ""
    """Why the last attempt failed."""
    tried: list[str] = field(default_factory=list)
    behaving: bool = False
    """A Behavior is running on the controller (a stop must follow when the goal ends)."""
    pending: int | None = None
    """The seq of the query the tree waits for."""
    earlier: set[int] = field(default_factory=set)
    """Seqs of earlier asks of the pending question whose answers are still taken."""
    had_path: bool = False
    """A plan for this leg succeeded once: the static map reaches it, so a later `no_path` is
    a live obstacle in the way (an attempt failed, a recovery runs), never the verdict."""

    def ask_plan(self, again: bool = False) -> int:
        """A PlanCall for the leg. `again`: the same question re-asked after a timeout, so a
        late answer to the earlier ask (a slow planner, not a lost one) is still taken."""
        seq = next(self.seq)
        if again and self.pending is not None:
            self.earlier.add(self.pending)
        else:
            self.earlier.clear()
        self.pending = seq
        self.reply = None
        self.requests.append(PlanCall(seq, PlanRequest(
            goal_id=self.goal_id, goal=(self.leg.x, self.leg.y, self.leg.theta),
            planner=self.planner, heuristic=self.heuristic)))
        return seq

    def ask_clear(self) -> int:
        seq = next(self.seq)
        self.earlier.clear()
        self.pending = seq
        self.reply = None
        self.requests.append(ClearCall(seq))
        return seq

    def asked(self) -> tuple[float, float | None]:
        """The (sim, wall) times of a question asked now, for `overdue`."""
        return self.now_s, self.wall_s

    def overdue(self, asked: tuple[float, float | None]) -> bool:
        """No answer to a question asked at `asked` is to be waited for any longer: it is
        `plan_timeout_s` of sim time old and, when wall time is kept, `plan_timeout_wall_s`
        of wall time too. A slow answer is slow in wall time: at rtf 6 on a loaded machine,
        5 s of sim time was 0.8 s of wall, and three plan requests of a goal given as the
        stack started counted as lost in 2.8 s of wall while every process was busy."""
        sim_s, wall_s = asked
        if self.now_s - sim_s < self.cfg.plan_timeout_s:
            return False
        return wall_s is None or self.wall_s is None or \
            self.wall_s - wall_s >= self.cfg.plan_timeout_wall_s

    def take_reply(self, seq: int | None) -> Reply | None:
        r = self.reply
        if r is None or seq is None or r.seq != seq:
            return None
        self.reply = None
        self.pending = None
        self.earlier.clear()
        return r

    def deliver(self, reply: Reply) -> None:
        """A reply arrived (node side); one for an older query is dropped, unless it answers
        an earlier ask of the same question (`ask_plan(again=True)`)."""
        if reply.seq == self.pending:
            self.reply = reply
        elif reply.seq in self.earlier and not reply.lost and self.pending is not None:
            self.reply = replace(reply, seq=self.pending)

    def send_path(self, path: Path) -> None:
        self.path = path
        self.follow = None
        self.requests.append(SendPath(path))

    def send_behavior(self, kind: BehaviorKind, amount: float) -> None:
        self.follow = None
        self.behaving = kind != BehaviorKind.STOP
        self.requests.append(SendBehavior(Behavior(goal_id=self.goal_id, kind=kind,
                                                   amount=amount)))

    def drain(self) -> list[Request]:
        out, self.requests = self.requests, []
        return out


class _Leaf(py_trees.behaviour.Behaviour):
    def __init__(self, name: str, ctx: LegContext) -> None:
        super().__init__(name)
        self.ctx = ctx


class ComputePath(_Leaf):
    """Ask the planner for a path to the leg; SUCCESS with ``ctx.path`` set (not yet sent).

    A failure whose cause (PlanFailure.cause) is `not_ready` (no map or no pose yet, the
    planner stopping) is asked again every `no_path_retry_s` for `planner_ready_wait_s`, then
    the verdict `rejected`. A `no_path`, or a start or goal inside a live mark, is the live
    world in the way when the planner says the static map alone serves the request (cause
    `obstacles`) or a plan of this leg succeeded before: the obstacle layer is cleared once
    (stale marks; the scans mark again what is there), and the leg asked again every
    `no_path_retry_s` (people walk on) for `no_path_wait_s`, then the attempt fails (the
    recoveries run, and the goal ends `failed` naming them, as in Nav2). Otherwise a
    `no_path` clears the obstacle layer once and asks again, then is the verdict `no_path`
    (the static map does not reach the goal: no recovery can help), and a `rejected` is the
    verdict `rejected` (the planner's reason). No answer (lost, or none within
    `plan_timeout_s` of sim time) while the planner is alive is asked again, `plan_retries`
    times, then the verdict `failed`; a late answer to an earlier ask is still taken (a slow
    planner on a loaded machine answers, only later); while the planner is away the leaf
    waits for it.
    """

    def initialise(self) -> None:
        self.cleared = False
        self.lost = 0
        self.path: Path | None = None
        self.no_path_since: float | None = None
        self.not_ready_since: float | None = None
        self.retry_s: float | None = None
        self._ask()

    def _ask(self, again: bool = False) -> None:
        c = self.ctx
        self.asked_s = c.asked()
        self.seq = c.ask_plan(again) if c.planner_alive else None
        self.clearing = False

    def update(self) -> Status:
        c = self.ctx
        if c.verdict is not None:
            return Status.FAILURE
        if self.retry_s is not None:  # waiting out a no_path: ask again when it is time
            if c.now_s < self.retry_s:
                return Status.RUNNING
            self.retry_s = None
            self._ask()
            return Status.RUNNING
        if self.seq is None or c.planner_back:  # the planner was away: ask it now
            if c.planner_alive:
                c.planner_back = False
                self._ask()
            return Status.RUNNING
        r = c.take_reply(self.seq)
        if r is None:
            if not c.overdue(self.asked_s):
                return Status.RUNNING
            r = Reply(self.seq, lost=f"no answer within {c.cfg.plan_timeout_s:g} s")
        if self.clearing:  # the obstacle layer is clear (or the clear got lost): plan again
            self._ask()
            return Status.RUNNING
        if r.path is not None:
            self.path = r.path
            c.had_path = True
            c.state, c.reason = NavState.PLANNED, ""
            c.distance_remaining = float(r.path.length)
            return Status.SUCCESS
        if r.failure is not None:
            cause = r.failure.cause
            if cause == PlanFailureCause.NOT_READY:
                # no map or no pose yet (a goal sent as the stack starts): wait for them
                if self.not_ready_since is None:
                    self.not_ready_since = c.now_s
                if c.now_s - self.not_ready_since >= c.cfg.planner_ready_wait_s:
                    c.verdict = (NavState.REJECTED, r.failure.reason)
                    return Status.FAILURE
                if c.state != NavState.ACCEPTED:
                    c.state = NavState.RECOVERING
                c.reason = f"waiting for the planner: {r.failure.reason}"
                self.retry_s = c.now_s + c.cfg.no_path_retry_s
                self.seq = None
                return Status.RUNNING
            if c.had_path or cause == PlanFailureCause.OBSTACLES:
                # The static map reaches this leg (a plan of it succeeded once, or the planner
                # says so): a no_path, or a start or goal now inside a live mark (someone
                # standing on it, walkers closing a corridor, a walker against the robot), is
                # the live world in the way, not a verdict.
                if self.no_path_since is None:
                    self.no_path_since = c.now_s
                    if not self.cleared and "clear" in c.cfg.recoveries:
                        # marks left where no beam passes again (a walker's shadow, a scan
                        # taken while the pose estimate was off after a shove) must not close
                        # the way: clear the layer once; the next scans mark what is really
                        # there before the next ask, no_path_retry_s on
                        self.cleared = True
                        c.tried.append("clear (for a no_path)")
                        c.ask_clear()
                if c.now_s - self.no_path_since >= c.cfg.no_path_wait_s:
                    c.failure = (f"no path for {c.now_s - self.no_path_since:.0f} s: "
                                 f"{r.failure.reason}")
                    return Status.FAILURE
                c.state, c.reason = NavState.RECOVERING, "waiting for the way to clear"
                self.retry_s = c.now_s + c.cfg.no_path_retry_s
                self.seq = None
                return Status.RUNNING
            if r.failure.state == PlanFailureState.NO_PATH and not self.cleared \
                    and "clear" in c.cfg.recoveries:
                self.cleared = True
                self.clearing = True
                self.seq = c.ask_clear()
                c.tried.append("clear (for a no_path)")
                return Status.RUNNING
            state = (NavState.REJECTED if r.failure.state == PlanFailureState.REJECTED
                     else NavState.NO_PATH)
            reason = r.failure.reason
            if self.cleared and state == NavState.NO_PATH:
                reason += " (also with the obstacle layer cleared)"
            c.verdict = (state, reason)
            return Status.FAILURE
        if not c.planner_alive:  # it died with our question: ask again once it is back
            self.seq = None
            return Status.RUNNING
        self.lost += 1
        if self.lost >= c.cfg.plan_retries:
            c.verdict = (NavState.FAILED, f"the planner did not answer {self.lost} plan "
                                          f"requests ({r.lost})")
            return Status.FAILURE
        self._ask(again=True)
        return Status.RUNNING


class FollowPath(_Leaf):
    """Send the planned path and watch the controller until it reports the end of the path.

    SUCCESS on `succeeded`. FAILURE (so a recovery runs) on `failed`, on `blocked` for longer
    than `blocked_timeout_s` after an immediate replan, on `stall_s` of following, turning and
    stopping without the leg's remaining distance falling `progress_m` below its best, or
    when the controller does not take the path after `follow_resends` re-sends. While following it replans every `replan_period_s`,
    at once when the costmap blocks the rest of the path or the planner came back, and sends
    each new path (same goal id: the controller switches without a stop); a failed replan keeps
    the current path. A controller that came back gets the path again.
    """

    def __init__(self, name: str, ctx: LegContext, plan: ComputePath) -> None:
        super().__init__(name, ctx)
        self.plan = plan

    def initialise(self) -> None:
        c = self.ctx
        assert self.plan.path is not None, "FollowPath runs after a successful ComputePath"
        c.send_path(self.plan.path)
        self.sent_s = c.now_s
        self.resends = 0
        self.blocked_since: float | None = None
        self.best_m = math.inf
        """The leg's least remaining distance in this attempt (the controller's)."""
        self.best_s = c.now_s
        """When `best_m` last fell by `progress_m`."""
        self.replan_seq: int | None = None
        self.replan_s = c.now_s + c.cfg.replan_period_s if c.cfg.replan_period_s > 0 else None
        self.replan_wanted = ""
        """An event replan waiting for `replan_min_interval_s` since the last ask (its why)."""
        self.replan_last_s = -math.inf
        c.path_blocked = ""

    def _resend(self) -> None:
        c = self.ctx
        assert c.path is not None
        c.send_path(c.path)
        self.sent_s = c.now_s

    def _replan(self, why: str, now: bool = False) -> None:
        """Ask for a new path, at most once per `replan_min_interval_s` unless `now`: a replan
        wanted sooner waits (`replan_wanted`) and is asked once the interval has passed."""
        c = self.ctx
        if not now and c.now_s - self.replan_last_s < c.cfg.replan_min_interval_s:
            self.replan_wanted = self.replan_wanted or why
            return
        if self.replan_seq is None and c.planner_alive:
            self.replan_why = why
            self.replan_wanted = ""
            self.replan_last_s = c.now_s
            self.replan_seq = c.ask_plan()
            self.replan_asked_s = c.asked()

    def update(self) -> Status:
        c = self.ctx
        if c.verdict is not None:
            return Status.FAILURE
        if c.controller_back:
            c.controller_back = False
            self._resend()
        if c.planner_back:
            c.planner_back = False
            self.replan_seq = None
            self._replan("the planner came back", now=True)
        if c.path_blocked:
            self._replan(f"the costmap blocks the path at {c.path_blocked}")
            c.path_blocked = ""
        if self.replan_wanted:
            self._replan(self.replan_wanted)
        if self.replan_s is not None and c.now_s >= self.replan_s:
            f = c.follow
            if (f is not None and f.state == FollowPhase.FOLLOWING
                    and f.distance_remaining > c.cfg.replan_min_distance_m):
                self._replan("periodic", now=True)
            self.replan_s = c.now_s + c.cfg.replan_period_s
        self._take_replan()

        f = c.follow
        phase = f.state if f is not None else None
        if phase in (FollowPhase.FOLLOWING, FollowPhase.ROTATING, FollowPhase.BLOCKED) \
                and c.now_s - self.best_s >= c.cfg.stall_s:
            # driving, stopping and turning for stall_s and never progress_m nearer: a way
            # that keeps seeming to open (a crate's ends whose marks, seen only in passing,
            # were forgotten) is no way; the recoveries run
            c.failure = (f"no progress for {c.now_s - self.best_s:.0f} s: never "
                         f"{c.cfg.progress_m:g} m nearer than {self.best_m:.2f} m")
            return Status.FAILURE
        if phase in (FollowPhase.FOLLOWING, FollowPhase.ROTATING):
            assert f is not None
            self.resends = 0
            self.blocked_since = None
            if not f.distance_remaining > self.best_m - c.cfg.progress_m:
                self.best_m, self.best_s = f.distance_remaining, c.now_s
            c.state, c.reason = NavState.FOLLOWING, ""
            c.distance_remaining = f.distance_remaining
            return Status.RUNNING
        if phase == FollowPhase.SUCCEEDED:
            assert f is not None
            c.distance_remaining = f.distance_remaining
            return Status.SUCCESS
        if phase == FollowPhase.FAILED:
            assert f is not None
            c.failure = f"the controller failed: {f.reason or 'no reason given'}"
            return Status.FAILURE
        if phase == FollowPhase.BLOCKED:
            assert f is not None
            # the controller's reason says "blocked: ..." itself (docs/controller.md); said once
            why = f.reason.removeprefix("blocked: ")
            c.state, c.reason = NavState.FOLLOWING, f"blocked: {why}" if why else "blocked"
            if self.blocked_since is None:
                self.blocked_since = c.now_s
                self._replan("the controller is blocked")
            elif c.now_s - self.blocked_since >= c.cfg.blocked_timeout_s:
                c.failure = (f"blocked for {c.cfg.blocked_timeout_s:g} s"
                             + (f" ({why})" if why else ""))
                return Status.FAILURE
            return Status.RUNNING
        # No word yet (or a stale idle/recovering): the path may be lost, or the controller away.
        if c.now_s - self.sent_s >= c.cfg.follow_start_timeout_s:
            if not c.controller_alive:
                self.sent_s = c.now_s  # wait for it to come back (the launcher restarts it)
                return Status.RUNNING
            self.resends += 1
            if self.resends > c.cfg.follow_resends:
                c.failure = (f"the controller did not take the path ({self.resends - 1} "
                             "re-sends without an answer)")
                return Status.FAILURE
            self._resend()
        return Status.RUNNING

    def _take_replan(self) -> None:
        c = self.ctx
        if self.replan_seq is None:
            return
        r = c.take_reply(self.replan_seq)
        if r is None:
            if c.overdue(self.replan_asked_s):
                self.replan_seq = None  # lost; the next trigger asks again
                c.pending = None
            return
        self.replan_seq = None
        if r.path is not None and len(r.path.poses) > 0:
            # the same path too: `<ns>/path` is volatile, and a viewer that joined late (rviz's
            # /plan) sees the plan only when one is sent, as Nav2's planner sends each result
            c.path = r.path
            c.requests.append(SendPath(r.path))  # the same goal: no stop, no state reset
        # A failed replan keeps the current path: the controller reports what it meets.

    def terminate(self, new_status: Status) -> None:
        if self.replan_seq is not None and self.ctx.pending == self.replan_seq:
            self.ctx.pending = None
        self.replan_seq = None


class Clear(_Leaf):
    """Recovery: clear the planner's obstacle layer (`get <ns>/planner/clear`)."""

    def initialise(self) -> None:
        c = self.ctx
        self.seq: int | None = None
        if c.verdict is None:
            c.state, c.reason = NavState.RECOVERING, "clearing the obstacle layer"
            c.tried.append("clear")
            self.seq = c.ask_clear()
            self.asked_s = c.asked()

    def update(self) -> Status:
        c = self.ctx
        if c.verdict is not None or self.seq is None:
            return Status.FAILURE
        r = c.take_reply(self.seq)
        if r is not None:
            if r.lost:
                c.tried[-1] = f"clear (failed: {r.lost})"
                return Status.FAILURE
            return Status.SUCCESS
        if c.overdue(self.asked_s):
            c.tried[-1] = "clear (no answer)"
            return Status.FAILURE
        return Status.RUNNING


class RunBehavior(_Leaf):
    """Recovery: one Behavior on the controller (spin, backup, wait) until it reports its end."""

    def __init__(self, name: str, ctx: LegContext, kind: BehaviorKind, amount: float,
                 label: str) -> None:
        super().__init__(name, ctx)
        self.kind, self.amount, self.label = kind, amount, label

    def initialise(self) -> None:
        c = self.ctx
        self.started = c.verdict is None
        self.expected = Behavior(c.goal_id, self.kind, self.amount).started
        self.acknowledged = False
        """The controller reported this behavior `recovering` (`expected`): the end it
        reports after that is this behavior's. One it reports before is the behavior before's,
        late (session 9: a controller seconds behind on a loaded machine ended a spin the
        navigator had given up on, and the back-up sent next took its "failed" as its own)."""
        if self.started:
            c.state, c.reason = NavState.RECOVERING, self.label
            c.tried.append(self.label)
            c.send_behavior(self.kind, self.amount)
            self.sent_s = c.now_s

    def update(self) -> Status:
        c = self.ctx
        if c.verdict is not None or not self.started:
            return Status.FAILURE
        if c.controller_back:  # it restarted mid-behavior: that recovery is lost
            c.controller_back = False
            c.behaving = False
            c.tried[-1] = f"{self.label} (the controller restarted)"
            return Status.FAILURE
        f = c.follow
        if f is not None and f.state == FollowPhase.RECOVERING and f.reason == self.expected:
            self.acknowledged = True
        if not self.acknowledged:
            f = None  # a late word about something else: wait (behavior_timeout_s bounds it)
        if f is not None and f.state == FollowPhase.SUCCEEDED:
            c.behaving = False
            return Status.SUCCESS
        if f is not None and f.state == FollowPhase.FAILED:
            c.behaving = False
            c.tried[-1] = f"{self.label} (failed: {f.reason or 'no reason given'})"
            return Status.FAILURE
        if c.now_s - self.sent_s >= c.cfg.behavior_timeout_s:
            c.tried[-1] = f"{self.label} (no end within {c.cfg.behavior_timeout_s:g} s)"
            c.send_behavior(BehaviorKind.STOP, 0.0)
            c.behaving = False
            return Status.FAILURE
        return Status.RUNNING


def _recovery(ctx: LegContext, name: str) -> py_trees.behaviour.Behaviour:
    cfg = ctx.cfg
    if name == "clear":
        return Clear("clear", ctx)
    if name == "spin":
        return RunBehavior("spin", ctx, BehaviorKind.SPIN, cfg.spin_rad,
                           f"spin {cfg.spin_rad:.2f} rad")
    if name == "backup":
        return RunBehavior("backup", ctx, BehaviorKind.BACKUP, cfg.backup_m,
                           f"back up {cfg.backup_m:.2f} m")
    if name == "wait":
        return RunBehavior("wait", ctx, BehaviorKind.WAIT, cfg.wait_s, f"wait {cfg.wait_s:g} s")
    raise ValueError(f"unknown recovery {name!r}")  # NavigatorConfig validated the names


def _attempt(ctx: LegContext, n: int) -> py_trees.composites.Sequence:
    plan = ComputePath(f"plan {n}", ctx)
    return py_trees.composites.Sequence(f"attempt {n}", memory=True,
                                        children=[plan, FollowPath(f"follow {n}", ctx, plan)])


def build_tree(ctx: LegContext) -> py_trees.composites.Selector:
    """The tree of one leg (see the module docstring for its shape)."""
    children: list[py_trees.behaviour.Behaviour] = [_attempt(ctx, 1)]
    for i, name in enumerate(ctx.cfg.recoveries):
        children.append(py_trees.composites.Sequence(
            f"after {name}", memory=True, children=[_recovery(ctx, name), _attempt(ctx, i + 2)]))
    return py_trees.composites.Selector("navigate", memory=True, children=children)


class LegTree:
    """One leg's tree and context: `tick(now_s)` -> RUNNING, SUCCESS or FAILURE.

    Rounds: when every attempt of the tree failed (no verdict) but the robot came
    `recovery_reset_m` nearer the leg's end than it had ever been before the round's first
    recovery (a new nearest approach: driving up to what stopped it, or a replanned path's
    length going up and down, does not count), the
    recoveries start over with a fresh tree (a crowd met 5 m on is a new situation, not the
    same one tried again); a round without that progress ends the leg. `goal_timeout_s`
    bounds the whole.
    """

    def __init__(self, ctx: LegContext) -> None:
        self.ctx = ctx
        self.root = build_tree(ctx)
        self.status = Status.INVALID
        self.rounds = 1
        self._round_tried = 0
        """len(ctx.tried) when this round began: a longer list means its first recovery ran."""
        self._round_start_m: float | None = None
        """The leg's nearest approach to its end when this round's first recovery began."""
        self._round_best_m = math.inf
        """The leg's nearest approach to its end so far (distance_remaining while following)."""

    def tick(self, now_s: float, wall_s: float | None = None) -> Status:
        c = self.ctx
        c.now_s, c.wall_s = now_s, wall_s
        if self.status in (Status.SUCCESS, Status.FAILURE):
            return self.status
        self.root.tick_once()
        self.status = self.root.status
        if c.state == NavState.FOLLOWING and math.isfinite(c.distance_remaining):
            self._round_best_m = min(self._round_best_m, c.distance_remaining)
        if self._round_start_m is None and len(c.tried) > self._round_tried:
            self._round_start_m = self._round_best_m
        start = self._round_start_m
        if (self.status == Status.FAILURE and c.verdict is None and start is not None
                and math.isfinite(start) and start - self._round_best_m >= c.cfg.recovery_reset_m):
            c.tried.append(f"(then {start - self._round_best_m:.1f} m nearer: "
                           "the recoveries again)")
            self.rounds += 1
            self.root = build_tree(c)
            self._round_tried = len(c.tried)
            self._round_start_m = None
            self.root.tick_once()
            self.status = self.root.status
        return self.status

    def failure_reason(self) -> str:
        """Why the leg failed: the last failure and every recovery tried."""
        c = self.ctx
        why = c.failure or "every attempt failed"
        tried = [t for t in c.tried if not t.startswith("clear (for")]
        return f"{why}; tried: {', '.join(tried) if tried else 'no recovery'}"

    def stop(self) -> None:
        if self.root.status == Status.RUNNING:
            self.root.stop(Status.INVALID)

    def running(self) -> str:
        tip = self.root.tip()
        return tip.name if tip is not None and self.root.status == Status.RUNNING else ""

    def describe(self) -> dict[str, Any]:
        """The tree as JSON-friendly data: every node's name, kind and status, and the running
        leaf (for `<ns>/navigator/tree` and `navstack status`)."""

        def node(b: py_trees.behaviour.Behaviour) -> dict[str, Any]:
            out: dict[str, Any] = {"name": b.name, "kind": type(b).__name__,
                                   "status": b.status.value}
            if b.children:
                out["children"] = [node(ch) for ch in b.children]
            return out

        return {"running": self.running(), "root": node(self.root)}


def ascii_tree(tree: dict[str, Any]) -> list[str]:
    """`LegTree.describe()` as indented lines (for `navstack status`)."""
    marks = {"RUNNING": "*", "SUCCESS": "+", "FAILURE": "x", "INVALID": " "}
    lines: list[str] = []

    def walk(n: dict[str, Any], depth: int) -> None:
        lines.append(f"{'  ' * depth}[{marks.get(n.get('status', ''), '?')}] {n.get('name')}")
        for ch in n.get("children", []):
            walk(ch, depth + 1)

    if "root" in tree:
        walk(tree["root"], 0)
    return lines
