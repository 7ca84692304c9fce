"""Navigation on each world: a fixed, seeded set of goals through the whole stack.

    .venv/bin/python bench/bench_navigation.py [--goals 20] [--rtf 6] [--worlds paper house ...]

For each world the stack is started through the launcher (sim, localization, planner,
controller as real processes) and driven through `--goals` goals drawn with a fixed seed from
the free space the robot can reach with 0.35 m of clearance, each at least 1.5 m from the
previous one. Per world it prints the success rate, collisions, time to goal against the ideal
(planned length / 0.22 m/s), driven length against the planned (optimal, shortcut) path, and
final error; then the control-loop latency: from a `<ns>/pose` or `<ns>/scan` message to the
next `<ns>/cmd_vel` (each received by this process, wall clock), next to a raw Zenoh round trip
measured in the same run. Targets: 100 % success, zero collisions, driven length within 5 % of
the optimal path.
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.bench_codec import RAW_ECHO, round_trips  # noqa: E402
from common import messages as m  # noqa: E402
from services.planner.config import PlannerConfig  # noqa: E402
from services.planner.core import Planner  # noqa: E402
from services.sim.worlds import load_world  # noqa: E402
from tests.support import Stack, wait_alive  # noqa: E402

MAX_SPEED_MPS = 0.22
CLEARANCE_M = 0.35


def draw_goals(world: str, n: int, seed: int) -> list[tuple[float, float]]:
    """`n` goals in the spawn's reachable component with CLEARANCE_M from obstacles."""
    w = load_world(world)
    grid = w.occupancy_grid()
    planner = Planner(grid, PlannerConfig(inflation_radius_m=CLEARANCE_M))
    rng = np.random.default_rng(seed)
    rows, cols = np.nonzero(~planner.blocked)
    xs = grid.origin_x + (cols + 0.5) * grid.resolution
    ys = grid.origin_y + (rows + 0.5) * grid.resolution
    goals: list[tuple[float, float]] = []
    here = (w.spawn[0], w.spawn[1])
    tries = 0
    while len(goals) < n and tries < 100 * n:
        tries += 1
        i = int(rng.integers(len(xs)))
        g = (float(xs[i]), float(ys[i]))
        if math.hypot(g[0] - here[0], g[1] - here[1]) < 1.5:
            continue
        try:
            planner.plan(here, g)
        except Exception:
            continue
        goals.append(g)
        here = g
    return goals


class LoopLatency:
    """Wall time from the newest pose / scan received to the next cmd_vel received."""

    def __init__(self, stack: Stack) -> None:
        assert stack.session is not None
        self.last = {"pose": None, "scan": None}
        self.samples: dict[str, list[float]] = {"pose": [], "scan": []}
        self.lock = threading.Lock()
        k = stack.keys
        s = stack.session
        self.subs = [s.declare_subscriber(k.pose, lambda _s: self._mark("pose")),
                     s.declare_subscriber(k.scan, lambda _s: self._mark("scan")),
                     s.declare_subscriber(k.cmd_vel, self._cmd)]

    def _mark(self, what: str) -> None:
        with self.lock:
            self.last[what] = time.perf_counter()

    def _cmd(self, _sample) -> None:
        now = time.perf_counter()
        with self.lock:
            for what, t in self.last.items():
                if t is not None:
                    self.samples[what].append((now - t) * 1e3)
                    self.last[what] = None  # one sample per input message

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


def pct(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    v = sorted(values)
    return v[min(len(v) - 1, int(q * (len(v) - 1)))]


def run_world(world: str, n: int, rtf: float, seed: int) -> dict:
    goals = draw_goals(world, n, seed)
    stack = Stack(world=world, rtf=rtf)
    latency = LoopLatency(stack)
    rows = []
    try:
        for i, (x, y) in enumerate(goals):
            s = stack.goal(x, y, None, goal_id=f"bench-{world}-{i}", timeout_s=200)
            rows.append(s)
            ideal = s.planned_length_m / MAX_SPEED_MPS
            print(f"  {world} {i + 1:2d}/{len(goals)} ({x:5.2f}, {y:5.2f}) {s.state:9s} "
                  f"t {s.time_to_goal_s:5.1f} s (ideal {ideal:5.1f}) "
                  f"driven {s.driven_length_m:5.2f} / planned {s.planned_length_m:5.2f} m "
                  f"err {s.position_error_m:.3f} m", flush=True)
        # raw Zenoh round trip on the same router, for scale
        raw = subprocess.Popen([sys.executable, "-c", RAW_ECHO, stack.endpoint])
        try:
            assert stack.session is not None
            wait_alive(stack.session, "raw", ["echo"], 20)
            rt = round_trips(stack.session, "raw/echo_in", "raw/echo_out",
                             lambda i: m.encode(m.Pose2D(float(i), 0.0, 0.0, 0.0)), 300)
        finally:
            raw.terminate()
            raw.wait(5)
    finally:
        latency.close()
        collisions = len(stack.run.collisions)
        stack.close()
    ok = [r for r in rows if r.state == "succeeded"]
    return {
        "world": world, "goals": len(rows), "succeeded": len(ok), "collisions": collisions,
        "time_ratio": statistics.median([r.time_to_goal_s / (r.planned_length_m / MAX_SPEED_MPS)
                                         for r in ok]) if ok else math.nan,
        "length_ratio": statistics.median([r.driven_length_m / r.planned_length_m
                                           for r in ok]) if ok else math.nan,
        "length_ratio_max": max([r.driven_length_m / r.planned_length_m for r in ok],
                                default=math.nan),
        "error_max": max([r.position_error_m for r in ok], default=math.nan),
        "pose_ms": latency.samples["pose"], "scan_ms": latency.samples["scan"],
        "raw_ms": [t / 1e3 for t in rt],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--goals", type=int, default=20)
    ap.add_argument("--rtf", type=float, default=6.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--worlds", nargs="+", default=["paper", "turtlebot3_world", "house"])
    a = ap.parse_args()
    results = []
    for world in a.worlds:
        print(f"{world}: {a.goals} goals, rtf {a.rtf}, seed {a.seed}", flush=True)
        results.append(run_world(world, a.goals, a.rtf, a.seed))

    print("\nnavigation (time and length ratios: median over succeeded goals)")
    print(f"{'world':<18}{'success':>9}{'collisions':>12}{'t/ideal':>9}{'driven/planned':>16}"
          f"{'max':>7}{'max err m':>11}")
    for r in results:
        print(f"{r['world']:<18}{r['succeeded']:>4}/{r['goals']:<4}{r['collisions']:>12}"
              f"{r['time_ratio']:>9.2f}{r['length_ratio']:>16.3f}{r['length_ratio_max']:>7.3f}"
              f"{r['error_max']:>11.3f}")
    print("\ncontrol loop latency, wall ms: input received -> next cmd_vel received "
          f"(rtf {a.rtf}; cmd_vel runs at 20 Hz of sim time)")
    print(f"{'world':<18}{'pose med':>10}{'pose p99':>10}{'scan med':>10}{'scan p99':>10}"
          f"{'raw RT med':>12}{'raw RT p99':>12}")
    for r in results:
        print(f"{r['world']:<18}{pct(r['pose_ms'], .5):>10.2f}{pct(r['pose_ms'], .99):>10.2f}"
              f"{pct(r['scan_ms'], .5):>10.2f}{pct(r['scan_ms'], .99):>10.2f}"
              f"{pct(r['raw_ms'], .5):>12.2f}{pct(r['raw_ms'], .99):>12.2f}")


if __name__ == "__main__":
    main()
