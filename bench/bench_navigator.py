"""What the navigator adds to a goal's start, next to a raw Zenoh relay in the same run.

    .venv/bin/python bench/bench_navigator.py [--trials 200]

One router; this process plays the planner (a queryable answering every PlanRequest at once with
a fixed 3-pose Path) and a minimal controller (on a non-empty `<ns>/path` it puts one Twist on
`<ns>/cmd_vel` and reports FollowState `succeeded`, so each goal ends before the next). Two
relays sit between the goal and the path, taking turns trial by trial:

* **navigator**: the real `services.navigator` process (decode and check the goal, the ledger,
  the behaviour tree, NavStatus, the planner query through a Zenoh callback, the Path);
* **raw**: a plain Zenoh process (no navstack import) that on each goal `get`s the planner with a
  msgpack PlanRequest and puts the reply's payload on `<ns>/path`: the floor of the same hops.

Figures (wall clock, `time.perf_counter` in this process, so no clock skew):

1. goal -> first cmd_vel: from `put` of the goal to the Twist arriving back here (goal to the
   relay, query to the planner, reply, Path to the controller, Twist);
2. path hand-off: from the planner's `reply` to the Path arriving at the controller (reply to
   the relay, its processing, Path out): the part the relay owns once the plan exists.

Target: the navigator adds at most 2 ms median to a goal's start (figure 1, navigator - raw).
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import messages as m  # noqa: E402
from common.keys import Keys  # noqa: E402
from tests.support import Router, ServiceProcess, client, wait_alive  # noqa: E402

RAW_RELAY = r"""
import json, sys, time, msgpack, zenoh
zenoh.init_log_from_env_or("error")
c = zenoh.Config()
c.insert_json5("mode", '"client"')
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
ns = sys.argv[2]
s = zenoh.open(c)
path = s.declare_publisher(ns + "/path")
def on_reply(reply):
    if reply.ok is not None:
        path.put(reply.ok.payload.to_bytes())
def on_goal(smp):
    g = msgpack.unpackb(smp.payload.to_bytes())
    req = msgpack.packb({"goal_id": g["id"], "goal": [g["x"], g["y"], g.get("theta")],
                         "planner": "astar", "heuristic": "diagonal"})
    s.get(ns + "/planner/plan", on_reply, payload=req, timeout=5.0)
sub = s.declare_subscriber(ns + "/goal", on_goal)
tok = s.liveliness().declare_token(ns + "/alive/raw")
while True:
    time.sleep(1)
"""


class Bench:
    """The planner and controller stand-ins, for both namespaces, and the stopwatches."""

    def __init__(self, session: zenoh.Session, namespaces: list[str]) -> None:
        self.s = session
        self.lock = threading.Lock()
        self.t_reply: dict[str, float] = {}
        self.t_path: dict[str, float] = {}
        self.t_cmd: dict[str, float] = {}
        self.done: dict[str, threading.Event] = {}
        self.decl: list = []
        self.pubs: dict[str, tuple] = {}
        poses = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]])
        for ns in namespaces:
            k = Keys(ns)
            cmd = session.declare_publisher(k.cmd_vel)
            state = session.declare_publisher(k.controller_state)
            self.pubs[ns] = (cmd, state)
            self.decl += [cmd, state]
            self.decl.append(session.declare_queryable(
                k.plan, lambda q, k=k: self._plan(q, k, poses)))
            self.decl.append(session.declare_subscriber(
                k.path, lambda smp, ns=ns: self._path(smp, ns)))
            self.decl.append(session.declare_subscriber(
                k.cmd_vel, lambda smp: self._cmd(smp)))
            for svc in ("planner", "controller"):
                self.decl.append(session.liveliness().declare_token(k.alive(svc)))

    def _plan(self, q: zenoh.Query, k: Keys, poses: np.ndarray) -> None:
        req = m.decode(m.PlanRequest, q.payload.to_bytes())
        payload = m.encode(m.Path(stamp=0.0, goal_id=req.goal_id, poses=poses,
                                  planner=req.planner, heuristic=req.heuristic, expanded=3,
                                  plan_ms=0.0, length=1.0, cost=1.0, goal_theta=req.goal[2]))
        with self.lock:
            self.t_reply.setdefault(req.goal_id, time.perf_counter())
        q.reply(k.plan, payload)

    def _path(self, smp: zenoh.Sample, ns: str) -> None:
        now = time.perf_counter()
        p = m.decode(m.Path, smp.payload.to_bytes())
        if len(p.poses) == 0:
            return
        with self.lock:
            if p.goal_id in self.t_path:
                return
            self.t_path[p.goal_id] = now
        cmd, state = self.pubs[ns]
        with self.lock:
            self.last_cmd_goal = p.goal_id  # before the put: its delivery here may be at once
        cmd.put(m.encode(m.Twist(stamp=0.0, v=0.1, w=0.0)))
        state.put(m.encode(m.FollowState(stamp=0.0, goal_id=p.goal_id, state="succeeded")))

    def _cmd(self, smp: zenoh.Sample) -> None:
        now = time.perf_counter()
        with self.lock:
            gid = getattr(self, "last_cmd_goal", None)
            if gid is not None and gid not in self.t_cmd:
                self.t_cmd[gid] = now
                ev = self.done.get(gid)
                if ev is not None:
                    ev.set()

    def trial(self, ns: str, goal_id: str) -> tuple[float, float] | None:
        ev = threading.Event()
        with self.lock:
            self.done[goal_id] = ev
        t0 = time.perf_counter()
        self.s.put(f"{ns}/goal", m.encode(m.Goal(x=1.0, y=0.0, id=goal_id)))
        if not ev.wait(2.0):
            return None
        with self.lock:
            return (self.t_cmd[goal_id] - t0, self.t_path[goal_id] - self.t_reply[goal_id])

    def close(self) -> None:
        for d in reversed(self.decl):
            d.undeclare()


def in_process_work_ms(n: int = 300) -> tuple[float, float]:
    """The navigator's own work on a goal's start, without Zenoh or threads: decode and check
    the goal, the ledger, the first tick and the PlanRequest; then decode the reply, tick and
    encode the Path. Medians over `n` goals (ms)."""
    from services.navigator import core
    from services.navigator.config import NavigatorConfig
    from services.navigator.ledger import Leg, Ledger
    from services.navigator.tree import LegContext, LegTree, PlanCall, Reply, SendPath

    cfg = NavigatorConfig()
    goal_b = m.encode(m.Goal(x=1.0, y=0.0, id="g"))
    ledger = Ledger(cfg.goal_timeout_s)
    first, second = [], []
    for i in range(n):
        tree = LegTree(LegContext(cfg, "", Leg(0.0, 0.0), "", ""))  # built ahead, as the node does
        a = time.perf_counter()
        goal = m.decode(m.Goal, goal_b)
        core.check_goal(goal, cfg.max_coordinate_m)
        legs = core.legs_of(goal)
        ledger.accept(f"g{i}", legs, 0.0)
        c = tree.ctx
        c.goal_id, c.leg, c.planner, c.heuristic = f"g{i}", legs[0], "astar", "diagonal"
        tree.tick(0.0)
        (call,) = c.drain()
        assert isinstance(call, PlanCall)
        m.encode(call.request)
        b = time.perf_counter()
        path = m.Path(stamp=0.0, goal_id=f"g{i}", poses=np.array([[0.0, 0.0], [1.0, 0.0]]),
                      planner="astar", heuristic="diagonal", expanded=2, plan_ms=0.0,
                      length=1.0, cost=1.0)
        reply = m.encode(path)
        b2 = time.perf_counter()
        c.deliver(Reply(call.seq, path=m.decode(m.Path, reply)))
        tree.tick(0.0)
        (send,) = c.drain()
        assert isinstance(send, SendPath)
        m.encode(send.path)
        d = time.perf_counter()
        first.append(b - a)
        second.append(d - b2)
    return statistics.median(first) * 1e3, statistics.median(second) * 1e3


def stats_ms(xs: list[float]) -> tuple[float, float, float]:
    ms = sorted(x * 1e3 for x in xs)
    return statistics.median(ms), ms[int(0.9 * (len(ms) - 1))], ms[-1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=200)
    args = ap.parse_args()
    # A SIGTERM (a `timeout`) still runs the finally below, so no relay is left running.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
    router = Router()
    session = client(router.endpoint)
    state_dir = tempfile.mkdtemp(prefix="bench-nav-")
    profile = Path(state_dir) / "profile.toml"
    profile.write_text(f'[navigator]\nstate_file = "{state_dir}/state.json"\n'
                       "replan_period_s = 0.0\n")
    nav = raw = None
    bench = Bench(session, ["nav", "raw"])
    try:
        nav = ServiceProcess("services.navigator", router.endpoint,
                             ["--config", str(profile), "--log-level", "warning"], ns="nav")
        raw = subprocess.Popen([sys.executable, "-c", RAW_RELAY, router.endpoint, "raw"],
                               env=dict(os.environ, PYTHONUNBUFFERED="1"))
        if not (wait_alive(session, "nav", ["navigator"], 30)
                and wait_alive(session, "raw", ["raw"], 30)):
            print("the relays did not come up:\n" + nav.text()[-2000:])
            return 1
        time.sleep(0.5)
        results: dict[str, list[tuple[float, float]]] = {"nav": [], "raw": []}
        lost = {"nav": 0, "raw": 0}
        for i in range(args.trials + 10):
            for ns in ("nav", "raw") if i % 2 == 0 else ("raw", "nav"):
                r = bench.trial(ns, f"{ns}-{i}")
                if r is None:
                    lost[ns] += 1
                elif i >= 10:  # the first ten warm both up
                    results[ns].append(r)
                time.sleep(0.01)
        if not results["nav"] or not results["raw"]:
            print("no trial completed:", lost, "\n" + nav.text()[-2000:])
            return 1
        print(f"\nnavigator overhead, {args.trials} goals each, interleaved; one router on "
              "loopback; wall clock in this process\n")
        print(f"{'figure':<34} {'relay':<10} {'median ms':>10} {'p90 ms':>8} {'max ms':>8}")
        med = {}
        for fig, idx, what in (("goal -> first cmd_vel", 0, "goal"),
                               ("path hand-off (reply -> path)", 1, "handoff")):
            for ns, label in (("nav", "navigator"), ("raw", "raw zenoh")):
                md, p90, mx = stats_ms([r[idx] for r in results[ns]])
                med[(what, ns)] = md
                print(f"{fig:<34} {label:<10} {md:>10.2f} {p90:>8.2f} {mx:>8.2f}")
        work_goal, work_reply = in_process_work_ms()
        print(f"{'navigator work, in process':<34} {'goal':<10} {work_goal:>10.3f}")
        print(f"{'navigator work, in process':<34} {'reply':<10} {work_reply:>10.3f}")
        add_goal = med[("goal", "nav")] - med[("goal", "raw")]
        add_hand = med[("handoff", "nav")] - med[("handoff", "raw")]
        print(f"\nthe navigator adds {add_goal:.2f} ms median to a goal's start "
              f"(target <= 2 ms: {'met' if add_goal <= 2.0 else 'NOT met'}) and {add_hand:.2f} ms "
              "to the path hand-off")
        print("how: goal -> first cmd_vel = put of a Goal here until the Twist that a stand-in "
              "controller puts on its first Path arrives back here; the planner stand-in answers "
              "at once with a fixed Path. path hand-off = the planner's reply() call until the "
              "Path arrives here (reply to the relay, its work, Path out). raw zenoh = a plain "
              "zenoh process doing only get + put of the reply for each goal, on the same router, "
              "interleaved trial by trial. navigator work, in process = the "
              "same steps called directly in this process (no Zenoh, no threads). The navigator "
              "takes the goal and the plan reply on Zenoh's receiving thread when its executor "
              "is idle (common/runtime.py now_if_idle), so the rest of the difference is its "
              "Python work on those threads (decode, tree, encode, NavStatus) and the GIL and "
              "scheduling of a loaded machine; the raw relay's callbacks use zenoh-python's "
              "default (one extra Python thread per subscriber and per get).")
        if any(lost.values()):
            print(f"lost trials (no cmd_vel within 2 s): {lost}")
        return 0
    finally:
        bench.close()
        if nav is not None:
            nav.stop()
        if raw is not None:
            raw.terminate()
            raw.wait(timeout=5)
        session.close()
        router.close()


if __name__ == "__main__":
    sys.exit(main())
