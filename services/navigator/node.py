"""navigator: owns every goal from `put` to its one end, and drives it with a behaviour tree.

Listens to `<ns>/goal` (raw: an undecodable goal is still answered), `<ns>/goal/cancel`,
`<ns>/controller/state`, `<ns>/costmap`, `<ns>/pose`, `<ns>/clock` and the liveliness tokens
`<ns>/alive/*`; queries `<ns>/planner/plan` and `<ns>/planner/clear`; publishes
`<ns>/nav/status` (the only publisher), `<ns>/path` and `<ns>/controller/behavior`; answers
`<ns>/navigator/tree` with JSON (the active goal and the running node of its tree).

The goal ledger (`ledger.py`) decides what each goal's status is; the tree (`tree.py`) drives
the active goal's current leg. Both are pure; this module only moves data between them and
Zenoh. Every callback runs on the runtime's one executor thread; planner queries are Zenoh
`get`s with a callback handler, whose replies are posted back to the executor, so a query never
blocks it. The tree ticks on sim time (`svc.every`), and also at once after every input that
can move it (a goal, a reply, a FollowState), so a goal's first query leaves without waiting for
a tick.

Restarts: the active goal id is kept in a state file; a navigator that starts and finds goals
there ends each `failed` ("navigator restarted") and publishes an empty Path, so the robot stops
and no client waits on silence. A controller or planner whose liveliness token comes back after
a loss gets the path again, or a replan.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import threading
import time
from pathlib import Path as FilePath
from typing import Any

import numpy as np
import zenoh
from py_trees.common import Status

from common import messages as m
from common.config import ConfigError, read_toml
from common.messages import NavState
from common.runtime import Service, ServiceSpec
from services.navigator import core
from services.navigator.config import NavigatorConfig
from services.navigator.ledger import Ledger, Leg, Transition
from services.navigator.tree import (ClearCall, LegContext, LegTree, PlanCall, Reply, SendBehavior,
                                     SendPath)

INTERNAL_ERROR_EXIT = 70
PATH_BLOCKED_SKIP_M = 0.1
"""The first 0.1 m of the path ahead is not checked against the costmap (the robot's own cell)."""


def planner_defaults(cfg: NavigatorConfig, profile: str | None) -> tuple[str, str]:
    """The planner and heuristic to ask for when a goal names none: the `[navigator]` table's,
    else the `algorithm` and `heuristic` of the profile's `[planner]` table (read as data: no
    service imports another), else the contract's defaults. The planner validates the names."""
    planner, heuristic = cfg.planner, cfg.heuristic
    table: dict[str, Any] = {}
    if profile and not (planner and heuristic):
        try:
            raw = read_toml(profile).get("planner", {})
            table = raw if isinstance(raw, dict) else {}
        except ConfigError:
            table = {}
    planner = planner or str(table.get("algorithm") or m.DEFAULT_PLANNER)
    heuristic = heuristic or str(table.get("heuristic") or m.DEFAULT_HEURISTIC)
    return planner, heuristic


def state_file_for(cfg: NavigatorConfig, ns: str, connect: list[str] | None) -> FilePath:
    """The configured state file, or one in the temp dir keyed by the namespace and the router
    (two stacks on one host with the same namespace do not share it)."""
    if cfg.state_file:
        return FilePath(cfg.state_file)
    base = core.default_state_file(ns)
    if connect:
        tag = hashlib.sha1(",".join(sorted(connect)).encode()).hexdigest()[:8]
        base = base.with_name(f"{base.stem}-{tag}{base.suffix}")
    return base


def empty_path(goal_id: str, stamp: float) -> m.Path:
    return m.Path(stamp=stamp, goal_id=goal_id, poses=np.zeros((0, 2)), planner="",
                  heuristic="", expanded=0, plan_ms=0.0, length=0.0, cost=0.0)


class NavigatorNode:
    def __init__(self, svc: Service[NavigatorConfig]) -> None:
        self.svc = svc
        self.cfg = cfg = svc.config
        self.log = svc.log
        k = svc.keys
        self.clock = core.SimClock()
        self.ledger = Ledger(cfg.goal_timeout_s)
        self.tree: LegTree | None = None
        self.seq = itertools.count(1)
        self.spare: LegTree | None = self._spare_tree()
        self.pose: m.PoseWithCovariance | None = None
        self.alive: dict[str, bool] = {}
        self.next_status_s = 0.0
        self._last_logged: tuple[str, str, str] | None = None
        """(goal, state, reason) of the last status logged."""
        self.last_stamp = 0.0
        self.planner, self.heuristic = planner_defaults(cfg, getattr(svc.args, "config", None))
        self.state_path = state_file_for(cfg, svc.ns, getattr(svc.args, "connect", None))

        self.status_pub = svc.publisher(k.nav_status, reliable=True)
        self.path_pub = svc.publisher(k.path, reliable=True)
        self.behavior_pub = svc.publisher(k.behavior, reliable=True)
        self._saving = threading.Condition()
        self._to_save: core.SavedState | None = None
        self._write_lock = threading.Lock()
        self._written_final = False
        self._restore()
        svc.spawn(self._state_writer, name="navigator-state")

        # A goal and a plan reply are handled at once on Zenoh's thread when the executor is
        # idle (common/runtime.py `post`): each saves a thread hand-off on a goal's start.
        svc.subscribe_raw_batch(k.goal, self.on_goals_raw, now_if_idle=True)
        svc.subscribe(k.goal_cancel, m.Cancel, self.on_cancel)
        svc.subscribe(k.controller_state, m.FollowState, self.on_follow)
        svc.subscribe(k.costmap, m.OccupancyGrid, self.on_costmap)
        svc.subscribe(k.pose, m.PoseWithCovariance, self.on_pose)
        svc.watch_liveliness(k.alive_all, self.on_alive)
        svc.on_clock(self.on_clock)
        svc.every(cfg.tick_period_s, self.tick)
        self.tree_queryable = svc.session.declare_queryable(k.navigator_tree, self.on_tree_query)
        svc.publishes.append(f"{k.navigator_tree} (queryable)")
        self.log.info("planner %s / %s unless a goal names one; state file %s", self.planner,
                      self.heuristic, self.state_path)

    # -- time and output ---------------------------------------------------------------------

    def stamp(self) -> float:
        return self.clock.stamp if self.clock.stamp is not None else self.last_stamp

    def publish(self, tr: Transition) -> None:
        self.status_pub.put(m.NavStatus(stamp=self.stamp(), goal_id=tr.goal_id, state=tr.state,
                                        reason=tr.reason,
                                        distance_remaining=float(tr.distance_remaining),
                                        waypoint=tr.waypoint))
        said = (tr.goal_id, tr.state, tr.reason)
        if (tr.terminal or tr.state == NavState.ACCEPTED) and said != self._last_logged:
            # once per change: the 2 Hz repeats of a waiting goal's status are not news
            self._last_logged = said
            log = self.log.warning if tr.state == NavState.FAILED else self.log.info
            log("goal %s: %s%s", tr.goal_id, tr.state, f" ({tr.reason})" if tr.reason else "")
        self.next_status_s = self.clock.now_s + 1.0 / self.cfg.status_rate_hz

    def save(self) -> None:
        """Hand the held goals to the state-file writer (a file write takes about a millisecond
        on a busy machine: it must not delay the next reply on the executor)."""
        with self._saving:
            self._to_save = core.SavedState(tuple(self.ledger.active_ids()), self.stamp())
            self._saving.notify()

    def _write_state(self, state: core.SavedState, final: bool = False) -> None:
        """Write `state` now; after the `final` write (on stop) nothing is written again."""
        with self._write_lock:
            if self._written_final:
                return
            self._written_final = final
            try:
                core.save_state(self.state_path, state)
            except OSError as exc:
                self.log.warning("%s: cannot save the navigator state: %s", self.state_path, exc)

    def _state_writer(self) -> None:
        """Writes the latest state handed over by `save` (older ones are skipped)."""
        while True:
            with self._saving:
                while self._to_save is None and not self.svc.stopping.is_set():
                    self._saving.wait(0.2)
                state, self._to_save = self._to_save, None
            if state is not None:
                self._write_state(state)
            elif self.svc.stopping.is_set():
                return

    def _restore(self) -> None:
        saved, problem = core.load_state(self.state_path)
        if problem:
            self.log.warning("%s", problem)
        self.last_stamp = saved.stamp
        ended = self.ledger.restore(list(saved.goal_ids))
        for tr in ended:
            self.publish(tr)
        if ended:
            self.path_pub.put(empty_path(ended[-1].goal_id, self.stamp()))
        self._write_state(core.SavedState((), self.stamp()))

    # -- the goal's life ---------------------------------------------------------------------

    def _spare_tree(self) -> LegTree:
        return LegTree(LegContext(self.cfg, "", Leg(0.0, 0.0), "", "", seq=self.seq))

    def _start_leg(self) -> None:
        """The active goal's current leg gets a fresh tree: the spare one built in idle time
        (some twenty behaviours take about a millisecond to build; a goal's first query should
        not wait for them), or a new one."""
        g = self.ledger.active
        assert g is not None
        tree, self.spare = (self.spare or self._spare_tree()), None
        ctx = tree.ctx
        ctx.goal_id, ctx.leg = g.goal_id, g.target
        ctx.planner, ctx.heuristic = str(g.extra.get("planner")), str(g.extra.get("heuristic"))
        ctx.now_s = self.clock.now_s
        ctx.planner_alive = self.alive.get("planner") is not False
        ctx.controller_alive = self.alive.get("controller") is not False
        self.tree = tree

    def _drop_tree(self, stop_robot: bool, goal_id: str) -> None:
        """Stop the tree; with `stop_robot`, an empty Path (and a stop Behavior if one ran)."""
        tree, self.tree = self.tree, None
        behaving = False
        if tree is not None:
            behaving = tree.ctx.behaving
            tree.stop()
        if stop_robot:
            if behaving:
                self.behavior_pub.put(m.Behavior(goal_id=goal_id, kind=m.BehaviorKind.STOP))
            self.path_pub.put(empty_path(goal_id, self.stamp()))

    def _end(self, tr: Transition | None) -> None:
        if tr is None:
            return
        self._drop_tree(True, tr.goal_id)
        self.publish(tr)
        self.save()
        if self.spare is None:
            self.spare = self._spare_tree()

    def step(self) -> None:
        """Tick the active leg's tree now and act on what it asked for and where it got."""
        try:
            self._step()
        except Exception as exc:  # a bug: the goal must still end, or the process must go
            g = self.ledger.active
            self.log.exception("goal %s: the navigator failed", g.goal_id if g else "-")
            try:
                if self.ledger.active is not None:
                    self._end(self.ledger.end(NavState.FAILED, f"navigator error: {exc}"))
            except Exception:
                self.log.exception("cannot end the goal after an error; exiting so that the "
                                   "launcher restarts the navigator")
                os._exit(INTERNAL_ERROR_EXIT)

    def _step(self) -> None:
        for _ in range(len(self.ledger.active.legs) + 1 if self.ledger.active else 0):
            tree = self.tree
            if tree is None:
                return
            status = tree.tick(self.clock.now_s, time.monotonic())
            self._act(tree)
            if tree.ctx.state != NavState.ACCEPTED:
                tr = self.ledger.move(tree.ctx.state, tree.ctx.reason,
                                      tree.ctx.distance_remaining)
                if tr is not None:
                    self.publish(tr)
            if status == Status.RUNNING:
                return
            g = self.ledger.active
            assert g is not None
            if status == Status.SUCCESS:
                if self.ledger.next_leg():
                    self.log.info("goal %s: waypoint %d of %d reached", g.goal_id, g.leg,
                                  len(g.legs) - 1)
                    self._start_leg()
                    continue  # the next leg's first query leaves now
                self._end(self.ledger.end(NavState.SUCCEEDED, "", tree.ctx.distance_remaining))
                return
            where = f"waypoint {g.leg}: " if len(g.legs) > 1 else ""
            if tree.ctx.verdict is not None:
                state, reason = tree.ctx.verdict
                self._end(self.ledger.end(state, where + reason))
            else:
                self._end(self.ledger.end(NavState.FAILED, where + tree.failure_reason()))
            return

    def _act(self, tree: LegTree) -> None:
        for req in tree.ctx.drain():
            if isinstance(req, PlanCall):
                self._query(self.svc.keys.plan, req.seq, m.encode(req.request), plan=True)
            elif isinstance(req, ClearCall):
                self._query(self.svc.keys.planner_clear, req.seq, None, plan=False)
            elif isinstance(req, SendPath):
                self.path_pub.put(req.path)
            elif isinstance(req, SendBehavior):
                self.behavior_pub.put(req.behavior)

    def _query(self, key: str, seq: int, payload: bytes | None, plan: bool) -> None:
        """A `get` whose reply (or its absence) is posted back to the executor as a `Reply`."""
        answered = [False]
        svc = self.svc

        def deliver(reply: Reply) -> None:
            tree = self.tree
            if tree is not None:
                tree.ctx.deliver(reply)
                self.step()

        def on_reply(reply: zenoh.Reply) -> None:
            if answered[0]:
                return
            answered[0] = True
            r: Reply
            try:
                if reply.ok is not None:
                    data = reply.ok.payload.to_bytes()
                    if plan:
                        path = m.decode(m.Path, data)
                        r = (Reply(seq, path=path) if len(path.poses) else
                             Reply(seq, lost="the planner answered an empty path"))
                    else:
                        r = Reply(seq, text=data.decode("utf-8", "replace"))
                else:
                    data = reply.err.payload.to_bytes() if reply.err is not None else b""
                    if plan:
                        r = Reply(seq, failure=m.decode(m.PlanFailure, data))
                    else:
                        r = Reply(seq, lost=data.decode("utf-8", "replace") or "error reply")
            except m.MessageError as exc:
                r = Reply(seq, lost=f"undecodable answer ({exc})")
            svc.post(key, lambda: deliver(r), now_if_idle=True)

        def on_done() -> None:
            if not answered[0]:
                svc.post(key, lambda: deliver(Reply(seq, lost=f"nobody answered on {key}")))

        try:
            # indirect=False: the reply is handled on Zenoh's own thread, which decodes it and
            # runs it there if the executor is idle or posts it (never waits), saving a thread
            # hop per reply, or two.
            svc.session.get(key, zenoh.handlers.Callback(on_reply, on_done, indirect=False),
                            payload=payload, timeout=self.cfg.plan_query_timeout_s)
        except zenoh.ZError as exc:
            svc.post(key, lambda: deliver(Reply(seq, lost=f"get failed: {exc}")))

    # -- inputs ------------------------------------------------------------------------------

    def on_goals_raw(self, batch: list[tuple[str, bytes]]) -> None:
        """The goals that arrived since the last call (a flood comes in bursts). Each one is
        answered; every usable goal but the newest is accepted and at once preempted by the
        next (`accepted`, then `canceled` "preempted"), without a tree or a plan query; the
        newest gets the full treatment of `on_goal_raw`."""
        goals = [(key, self._usable_goal(key, payload)) for key, payload in batch]
        last = max((i for i, (_, g) in enumerate(goals) if g is not None), default=-1)
        for i, (key, usable) in enumerate(goals):
            if usable is None:
                continue
            gid, goal = usable
            if i == last:
                self.on_goal(key, gid, goal)
                continue
            old = self.ledger.active
            if old is not None and self.tree is not None and old.goal_id != gid:
                self._drop_tree(False, old.goal_id)  # a newer goal follows: no stop in between
            for tr in self.ledger.accept(gid, core.legs_of(goal), self.clock.now_s):
                self.publish(tr)

    def on_goal_raw(self, key: str, payload: bytes) -> None:
        usable = self._usable_goal(key, payload)
        if usable is not None:
            self.on_goal(key, *usable)

    def _usable_goal(self, key: str, payload: bytes) -> tuple[str, m.Goal] | None:
        """(id, goal), or None when it was rejected (the `rejected` status published)."""
        try:
            goal = m.decode(m.Goal, payload)
        except m.MessageError as exc:
            gid = core.goal_id_of(payload, key)
            self.log.warning("%s: goal %r rejected: %s", key, gid, exc)
            self.publish(self.ledger.reject(gid, f"undecodable goal: {exc}"))
            return None
        gid = goal.id or f"nav-{os.urandom(4).hex()}"
        why = core.check_goal(goal, self.cfg.max_coordinate_m)
        if why is not None:
            self.log.warning("%s: goal %s rejected: %s", key, gid, why)
            self.publish(self.ledger.reject(gid, why))
            return None
        return gid, goal

    def on_goal(self, key: str, gid: str, goal: m.Goal) -> None:
        old = self.ledger.active
        update = old is not None and old.goal_id == gid
        if old is not None:
            self._drop_tree(not update, old.goal_id)
        legs = core.legs_of(goal)
        accepted = self.ledger.accept(gid, legs, self.clock.now_s)
        g = self.ledger.active
        assert g is not None
        g.extra["planner"] = goal.planner or self.planner
        g.extra["heuristic"] = goal.heuristic or self.heuristic
        self._start_leg()
        # The first plan query leaves before the bookkeeping: its answer cannot come back
        # before `accepted` is out, as it is handled on this same thread.
        tree = self.tree
        assert tree is not None
        tree.tick(self.clock.now_s, time.monotonic())
        self._act(tree)
        for tr in accepted:
            self.publish(tr)
        self.save()
        self.log.info("goal %s: to (%.2f, %.2f)%s%s", gid, goal.x, goal.y,
                      "" if goal.theta is None else f" heading {goal.theta:.2f} rad",
                      f" via {len(legs) - 1} waypoint(s)" if len(legs) > 1 else "")
        self.step()

    def on_cancel(self, msg: m.Cancel) -> None:
        tr = self.ledger.cancel(msg.id)
        if tr is None:
            g = self.ledger.active
            self.log.info("%s: nothing to cancel%s (active: %s)", self.svc.keys.goal_cancel,
                          f" with id {msg.id!r}" if msg.id is not None else "",
                          g.goal_id if g else "none")
            return
        self._end(tr)

    def on_follow(self, msg: m.FollowState) -> None:
        tree = self.tree
        if tree is None or msg.goal_id != tree.ctx.goal_id:
            return
        tree.ctx.follow = msg
        self.step()

    def on_pose(self, msg: m.PoseWithCovariance) -> None:
        self.pose = msg

    def on_costmap(self, grid: m.OccupancyGrid) -> None:
        tree, pose = self.tree, self.pose
        if tree is None or pose is None or tree.ctx.path is None:
            return
        if not tree.running().startswith("follow"):
            return
        ahead = core.remaining_path(np.asarray(tree.ctx.path.poses), pose.x, pose.y)
        hit = core.blocked_on_path(grid, ahead, self.cfg.lethal_cost, PATH_BLOCKED_SKIP_M)
        if hit is not None:
            tree.ctx.path_blocked = f"({hit[0]:.2f}, {hit[1]:.2f})"
            self.log.info("goal %s: the costmap blocks the path at %s: replanning",
                          tree.ctx.goal_id, tree.ctx.path_blocked)
            self.step()

    def on_alive(self, key: str, up: bool) -> None:
        name = key.rsplit("/", 1)[-1]
        was = self.alive.get(name)
        self.alive[name] = up
        if was == up or name not in ("planner", "controller"):
            return
        tree = self.tree
        if not up:
            self.log.warning("%s lost%s", name, f" (goal {tree.ctx.goal_id} waits for it)"
                             if tree is not None else "")
        elif was is False:
            self.log.info("%s is back%s", name, f": goal {tree.ctx.goal_id} carries on"
                          if tree is not None else "")
        if tree is None:
            return
        if name == "planner":
            tree.ctx.planner_alive = up
            tree.ctx.planner_back = up and was is False
            if not up and tree.running().startswith("plan"):
                # Lost mid-plan, with no path out for this attempt: make sure nothing drives.
                self.path_pub.put(empty_path(tree.ctx.goal_id, self.stamp()))
        else:
            tree.ctx.controller_alive = up
            tree.ctx.controller_back = up and was is False
        self.step()

    def on_clock(self, stamp: float) -> None:
        self.clock.advance(stamp)

    def tick(self, _stamp: float) -> None:
        now = self.clock.now_s
        expired = self.ledger.expire(now)
        if expired is not None:
            self._end(expired)
            return
        if self.tree is not None:
            self.step()
        if self.spare is None:
            self.spare = self._spare_tree()
        if self.ledger.active is not None and now >= self.next_status_s:
            st = self.ledger.status()
            if st is not None:
                self.publish(st)

    # -- introspection -----------------------------------------------------------------------

    def describe(self) -> dict[str, Any]:
        g = self.ledger.active
        out: dict[str, Any] = {"goal": None, "running": "", "tree": None,
                               "alive": sorted(n for n, up in self.alive.items() if up),
                               "sim_time": self.clock.stamp}
        if g is not None:
            out["goal"] = {"id": g.goal_id, "state": str(g.state), "reason": g.reason,
                           "waypoint": g.leg, "legs": len(g.legs),
                           "target": [g.target.x, g.target.y, g.target.theta],
                           "distance_remaining": g.distance_remaining,
                           "time_left_s": round(g.deadline_s - self.clock.now_s, 3)}
        if self.tree is not None:
            d = self.tree.describe()
            out["running"], out["tree"] = d["running"], d["root"]
            out["tried"] = list(self.tree.ctx.tried)
        return out

    def on_tree_query(self, query: zenoh.Query) -> None:
        try:
            with self.svc.lock:
                text = json.dumps(self.describe(), allow_nan=False, default=str)
            query.reply(self.svc.keys.navigator_tree, text)
        except Exception:
            self.log.exception("%s: query failed", self.svc.keys.navigator_tree)

    def close(self) -> None:
        """On a clean stop: end the held goal now (a kill -9 leaves it to the next start)."""
        with self.svc.lock:
            g = self.ledger.active
            if g is not None:
                self._end(self.ledger.end(NavState.FAILED, "navigator stopped"))
            self._write_state(core.SavedState(tuple(self.ledger.active_ids()), self.stamp()),
                              final=True)
        try:
            self.tree_queryable.undeclare()
        except Exception:
            pass


SPEC = ServiceSpec("navigator", NavigatorConfig, NavigatorNode, description=__doc__)
