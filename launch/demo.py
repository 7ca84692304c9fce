"""`navstack demo`: the whole stack on the default world, one goal sent with a Zenoh put, a summary.

It starts `navstack up` as a child process on a free loopback port (so it never clashes with a
stack already running), waits for every service, puts a JSON goal on `<ns>/goal` exactly as any
Zenoh client would (one waypoint first, then the goal: `via`), follows `<ns>/nav/status` to the
end, and prints what happened: time to goal, planned and driven length, final position and
heading error against ground truth, localization RMSE, nodes expanded, collisions, and where the
rerun recording is. It stops everything and exits 0 when the goal succeeded.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zenoh

from common import messages as m
from common.geometry import wrap_angle
from common.client import Client, terminal_status
from common.keys import Keys

DEFAULT_GOAL = (1.6, 0.55, 0.0)
"""On turtlebot3_world, from the spawn (-2.0, -0.5): across the arena, between the pillars."""
DEFAULT_VIA = ((0.55, -1.6),)
"""... by way of the lower gap between the pillars (one waypoint, visited first)."""


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Run:
    """Everything observed during one goal, for the summary (and the end-to-end tests)."""

    truth: list[m.Pose2D] = field(default_factory=list)
    poses: list[m.PoseWithCovariance] = field(default_factory=list)
    paths: list[m.Path] = field(default_factory=list)
    statuses: list[m.NavStatus] = field(default_factory=list)
    collisions: list[m.Collision] = field(default_factory=list)
    clock: float = 0.0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def subscribe(self, client: Client) -> None:
        """Record from `client`'s keys (the subscriptions end with the client)."""
        keys = client.keys
        client.collect(keys.truth, m.Pose2D, self.truth, self.lock)
        client.collect(keys.pose, m.PoseWithCovariance, self.poses, self.lock)
        client.collect(keys.path, m.Path, self.paths, self.lock)
        client.collect(keys.nav_status, m.NavStatus, self.statuses, self.lock)
        client.collect(keys.collision, m.Collision, self.collisions, self.lock)

        def on_clock(msg: m.Clock) -> None:
            self.clock = msg.stamp

        client.subscribe(keys.clock, m.Clock, on_clock)

    def status_of(self, goal_id: str) -> list[m.NavStatus]:
        with self.lock:
            return [s for s in self.statuses if s.goal_id == goal_id]

    def final_state(self, goal_id: str) -> m.NavStatus | None:
        return terminal_status(self.status_of(goal_id), goal_id)


@dataclass
class Summary:
    goal_id: str
    state: str
    reason: str
    time_to_goal_s: float
    planned_length_m: float
    driven_length_m: float
    position_error_m: float
    heading_error_rad: float | None
    localization_rmse_m: float
    expanded: int
    plan_ms: float
    collisions: int

    def lines(self) -> list[str]:
        heading = ("-" if self.heading_error_rad is None
                   else f"{math.degrees(self.heading_error_rad):.1f} deg")
        return [
            f"goal {self.goal_id}: {self.state}" + (f" ({self.reason})" if self.reason else ""),
            f"  time to goal          {self.time_to_goal_s:8.2f} s (sim time)",
            f"  path planned          {self.planned_length_m:8.2f} m "
            f"({self.expanded} nodes expanded in {self.plan_ms:.1f} ms)",
            f"  path driven           {self.driven_length_m:8.2f} m",
            f"  final position error  {self.position_error_m:8.3f} m (ground truth)",
            f"  final heading error   {heading:>8}",
            f"  localization RMSE     {self.localization_rmse_m:8.3f} m",
            f"  collisions            {self.collisions:8d}",
        ]


def summarise(run: Run, goal: m.Goal, start_stamp: float) -> Summary:
    """Figures for one goal from what was observed (truth from `<ns>/sim/truth`)."""
    final = run.final_state(goal.id or "")
    end_stamp = final.stamp if final else run.clock
    with run.lock:
        truth = [t for t in run.truth if start_stamp <= t.stamp <= end_stamp]
        poses = [p for p in run.poses if start_stamp <= p.stamp <= end_stamp]
        paths = [p for p in run.paths if p.goal_id == goal.id]
        collisions = [c for c in run.collisions if start_stamp <= c.stamp <= end_stamp + 0.5]
    driven = 0.0
    if len(truth) > 1:
        xy = np.array([[t.x, t.y] for t in truth])
        driven = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
    last = truth[-1] if truth else None
    pos_err = math.hypot(last.x - goal.x, last.y - goal.y) if last else math.inf
    head_err = (abs(wrap_angle(last.theta - goal.theta))
                if last is not None and goal.theta is not None else None)
    rmse = math.nan
    if truth and poses:
        ts = np.array([t.stamp for t in truth])
        txy = np.array([[t.x, t.y] for t in truth])
        errs = []
        for p in poses:
            i = int(np.clip(np.searchsorted(ts, p.stamp), 0, len(ts) - 1))
            if abs(ts[i] - p.stamp) <= 0.011:
                errs.append((p.x - txy[i, 0]) ** 2 + (p.y - txy[i, 1]) ** 2)
        if errs:
            rmse = math.sqrt(sum(errs) / len(errs))
    first_path = paths[0] if paths else None
    # One leg per `via` waypoint and the goal: the first path towards each end point counts.
    planned = 0.0
    ends: list[tuple[float, float]] = []
    for leg_path in paths:
        if len(leg_path.poses) == 0:
            continue
        end = (float(leg_path.poses[-1][0]), float(leg_path.poses[-1][1]))
        if not ends or math.hypot(end[0] - ends[-1][0], end[1] - ends[-1][1]) > 0.05:
            ends.append(end)
            planned += leg_path.length
    return Summary(goal_id=goal.id or "", state=final.state if final else "timeout",
                   reason=final.reason if final else "", time_to_goal_s=end_stamp - start_stamp,
                   planned_length_m=planned if first_path else math.nan,
                   driven_length_m=driven, position_error_m=pos_err, heading_error_rad=head_err,
                   localization_rmse_m=rmse, expanded=first_path.expanded if first_path else 0,
                   plan_ms=first_path.plan_ms if first_path else math.nan,
                   collisions=len(collisions))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="default", help="stack profile (default: %(default)s)")
    p.add_argument("--world", default=None, help="world (default: the profile's)")
    p.add_argument("--goal", type=float, nargs=3, metavar=("X", "Y", "THETA"),
                   default=DEFAULT_GOAL, help="goal pose (default: %(default)s)")
    p.add_argument("--via", type=_waypoint, action="append", metavar="X,Y[,THETA]",
                   help=f"a waypoint before the goal, repeatable (default: {DEFAULT_VIA})")
    p.add_argument("--rtf", type=float, default=2.0,
                   help="sim real-time factor (default: %(default)s)")
    p.add_argument("--record", default="navstack-demo.rrd",
                   help="rerun recording written by the viz service (default: %(default)s)")
    p.add_argument("--timeout", type=float, default=180.0,
                   help="wall seconds to wait for the goal (default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="do not show the services' output")


def _waypoint(text: str) -> tuple[float, ...]:
    from launch.cli import waypoint

    return waypoint(text)


def cmd_demo(args: argparse.Namespace) -> int:
    import subprocess

    from launch.profile import load_profile

    profile = load_profile(args.profile)
    keys = Keys(profile.ns)
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    record = Path(args.record).resolve()
    has_viz = profile.service("viz") is not None
    cmd = [sys.executable, "-u", "-m", "launch", "up", "--profile", args.profile, "--listen",
           endpoint, "--rtf", str(args.rtf), "--log-level", args.log_level,
           # the first run on a machine compiles the planner's kernels (cached afterwards)
           "--ready-timeout", "120"]
    if args.world:
        cmd += ["--world", args.world]
    env = dict(os.environ)
    if has_viz:
        cmd += ["--record", str(record)]
    print(f"demo: starting the stack ({', '.join(s.name for s in profile.services)}) "
          f"on {endpoint}, rtf {args.rtf}", flush=True)
    out = subprocess.DEVNULL if args.quiet else None
    stack = subprocess.Popen(cmd, stdout=out, stderr=out, env=env, start_new_session=True)
    client: Client | None = None
    try:
        deadline = time.monotonic() + 30
        while client is None:
            try:
                client = Client.open(keys.ns, "client", [endpoint])
            except zenoh.ZError:
                if stack.poll() is not None or time.monotonic() > deadline:
                    print("demo: the stack's router did not start", flush=True)
                    return 1
                time.sleep(0.2)
        missing = client.wait_alive([s.name for s in profile.services], 150,
                                    still_trying=lambda: stack.poll() is None)
        if missing:
            print(f"demo: the stack did not come up (missing: {', '.join(sorted(missing))})",
                  flush=True)
            return 1
        session = client.session
        run = Run()
        run.subscribe(client)
        time.sleep(1.0)  # let the planner see a pose and the subscriptions settle
        gx, gy, gth = args.goal
        goal_id = "demo-1"
        via = [list(p) for p in (args.via or DEFAULT_VIA)]
        goal = m.Goal(x=gx, y=gy, theta=gth, id=goal_id, via=[tuple(p) for p in via])
        start = run.clock
        # Exactly what any Zenoh client would do: a JSON put on <ns>/goal.
        session.put(keys.goal, json.dumps({"x": gx, "y": gy, "theta": gth, "id": goal.id,
                                           "via": via}))
        print(f"demo: goal put on {keys.goal}: x={gx} y={gy} theta={gth} via {via}", flush=True)
        deadline = time.monotonic() + args.timeout
        seen = 0
        while time.monotonic() < deadline and run.final_state(goal_id) is None:
            sts = run.status_of(goal_id)
            for st in sts[seen:]:
                if st.state != m.NavState.FOLLOWING or int(st.stamp * 2) % 4 == 0:
                    print(f"demo: [{st.stamp:7.2f}] {st.state}"
                          + (f" (waypoint {st.waypoint})" if st.waypoint else "")
                          + (f" {st.distance_remaining:.2f} m to go" if st.state == m.NavState.FOLLOWING
                             else "") + (f": {st.reason}" if st.reason else ""), flush=True)
            seen = len(sts)
            time.sleep(0.1)
        time.sleep(0.5)
        summary = summarise(run, goal, start)
        print("\n".join(["", "navstack demo summary"] + summary.lines()), flush=True)
        ok = summary.state == m.NavState.SUCCEEDED and summary.collisions == 0
    finally:
        if client is not None:
            client.close()
        if stack.poll() is None:
            stack.terminate()
        try:
            stack.wait(timeout=15)
        except subprocess.TimeoutExpired:
            stack.kill()
            stack.wait()
    if has_viz and record.exists():
        print(f"  rerun recording       {record}  (open it with: rerun {record})")
    return 0 if ok else 1
