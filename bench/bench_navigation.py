"""Navigation on each world: seeded goals through the whole stack, with the motor drive and
the kinematic one side by side.

    .venv/bin/python bench/bench_navigation.py [--goals 20] [--rtf 6] [--worlds paper house ...]
                                               [--drives kinematic motor]

For each world and drive the stack is started through the launcher (sim, localization, planner,
controller as real processes; the headless profile with ``[sim] drive`` set) and driven through
`--goals` goals on `<ns>/goal`, each followed on `<ns>/nav/status` to its end. The goals are
drawn with a fixed seed uniformly from the free space the robot's centre can reach (the
configuration space of its 0.105 m footprint, the spawn's connected component): nothing is
filtered out in advance, and the share the planner rejects (`rejected` or `no_path`) is
reported. Both drives get the same goals.

Each goal is judged against a reference computed apart from the planner (bench/reference.py):
the any-angle shortest footprint-safe path from where the robot stood to where it stopped (the
goal, within its tolerance), through the C-space's visibility graph; its ideal time is that
length at 0.22 m/s (turns and ramps cost nothing). "watchdog" counts the sim's command-watchdog
stops (a cmd_vel stream that paused for 0.35 s of sim time: at rtf 6 that is 58 ms of wall
time on a loaded machine).
Per world it prints the goals reached within 0.10 m (of those accepted), collisions, the
median time and driven length against the reference, the worst final error; the EKF against
`<ns>/sim/truth` over the same runs (bench/bench_localization.py); then the control-loop
latency: from a `<ns>/pose` or `<ns>/scan` message to the next `<ns>/cmd_vel` (each received
by this process, wall clock), next to a raw Zenoh round trip measured in the same run.
Targets: every accepted goal reached within 0.10 m, zero collisions, driven length at most
1.05x and time at most 1.3x the reference (medians).
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.bench_codec import RAW_ECHO, round_trips  # noqa: E402
from bench.bench_localization import ekf_figures, print_ekf_table  # noqa: E402
from bench.reference import Reference  # noqa: E402
from common import messages as m  # noqa: E402
from common.robot import RobotModel  # noqa: E402
from services.sim.worlds import load_world  # noqa: E402
from tests.support import Stack, wait_alive  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MAX_SPEED_MPS = RobotModel().max_linear_mps
FOOTPRINT_M = RobotModel().footprint_radius_m
REACHED_M = 0.10
REJECTED = ("rejected", "no_path")


def draw_goals(reference: Reference, spawn: tuple[float, float], n: int, seed: int
               ) -> list[tuple[float, float]]:
    """`n` goals uniform over the free C-space cells connected to the spawn."""
    cells = reference.reachable_cells(*spawn)
    rng = np.random.default_rng(seed)
    picks = rng.integers(len(cells), size=n)
    return [(float(cells[i, 0]), float(cells[i, 1])) for i in picks]


def drive_profile(drive: str, directory: str) -> str:
    """The headless profile with `[sim] drive` set: a TOML file path for `--profile`."""
    text = (ROOT / "launch" / "profiles" / "headless.toml").read_text()
    if "\n[sim]\n" not in text:
        raise RuntimeError("launch/profiles/headless.toml has no [sim] table")
    path = Path(directory) / f"bench-{drive}.toml"
    path.write_text(text.replace("\n[sim]\n", f'\n[sim]\ndrive = "{drive}"\n', 1))
    return str(path)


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


def run_world(world: str, n: int, rtf: float, seed: int, drive: str = "motor",
              latency: bool = True) -> dict:
    w = load_world(world)
    reference = Reference(w.occupancy_grid(), FOOTPRINT_M)
    goals = draw_goals(reference, (w.spawn[0], w.spawn[1]), n, seed)
    rows: list[dict] = []
    rt: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        stack = Stack(world=world, rtf=rtf, profile=drive_profile(drive, tmp))
        loop = LoopLatency(stack)
        try:
            for i, (x, y) in enumerate(goals):
                here = stack.truth()
                start = (here.x, here.y) if here is not None else (w.spawn[0], w.spawn[1])
                s = stack.goal(x, y, None, goal_id=f"bench-{world}-{drive}-{i}", timeout_s=200)
                end = stack.truth()
                # against where it stopped (within the goal tolerance) when it got there
                ref_m = reference.shortest(start, (end.x, end.y) if s.state == "succeeded"
                                           and end is not None else (x, y))
                rows.append({"state": s.state, "time_s": s.time_to_goal_s,
                             "driven_m": s.driven_length_m, "ref_m": ref_m,
                             "error_m": s.position_error_m, "collisions": s.collisions})
                print(f"  {world} {drive} {i + 1:2d}/{len(goals)} ({x:5.2f}, {y:5.2f}) "
                      f"{s.state:9s} t {s.time_to_goal_s:5.1f} s (ideal "
                      f"{ref_m / MAX_SPEED_MPS:5.1f}) driven {s.driven_length_m:5.2f} / "
                      f"reference {ref_m:5.2f} m err {s.position_error_m:.3f} m"
                      + (f" ({s.reason})" if s.reason else ""), flush=True)
            if latency:  # raw Zenoh round trip on the same router, for scale
                raw = subprocess.Popen([sys.executable, "-c", RAW_ECHO, stack.endpoint])
                try:
                    assert stack.session is not None
                    wait_alive(stack.session, "raw", ["echo"], 20)
                    rt = round_trips(stack.session, "raw/echo_in", "raw/echo_out",
                                     lambda k: m.encode(m.Pose2D(float(k), 0.0, 0.0, 0.0)),
                                     300)
                finally:
                    raw.terminate()
                    raw.wait(5)
        finally:
            loop.close()
            collisions = len(stack.run.collisions)
            watchdog = stack.launcher.text().count("stopping the robot")
            with stack.run.lock:
                truth, poses = list(stack.run.truth), list(stack.run.poses)
            stack.close()
    accepted = [r for r in rows if r["state"] not in REJECTED]
    ok = [r for r in accepted if r["state"] == "succeeded" and r["ref_m"] > 0]
    reached = [r for r in accepted if r["state"] == "succeeded" and r["error_m"] <= REACHED_M]
    time_ratios = [r["time_s"] / (r["ref_m"] / MAX_SPEED_MPS) for r in ok]
    length_ratios = [r["driven_m"] / r["ref_m"] for r in ok]
    return {
        "world": world, "drive": drive, "goals": len(rows),
        "rejected": len(rows) - len(accepted), "accepted": len(accepted),
        "reached": len(reached), "collisions": collisions, "watchdog": watchdog,
        "time_ratio": statistics.median(time_ratios) if ok else math.nan,
        "length_ratio": statistics.median(length_ratios) if ok else math.nan,
        "length_ratio_max": max(length_ratios, default=math.nan),
        "error_max": max([r["error_m"] for r in accepted if r["state"] == "succeeded"],
                         default=math.nan),
        "ekf": ekf_figures(truth, poses),
        "pose_ms": loop.samples["pose"], "scan_ms": loop.samples["scan"],
        "raw_ms": [t / 1e3 for t in rt],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--goals", type=int, default=20)
    ap.add_argument("--rtf", type=float, default=6.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--worlds", nargs="+", default=["paper", "turtlebot3_world", "house"])
    ap.add_argument("--drives", nargs="+", default=["kinematic", "motor"],
                    choices=["kinematic", "motor"])
    a = ap.parse_args()
    results = []
    for world in a.worlds:
        for drive in a.drives:
            print(f"{world}, {drive} drive: {a.goals} goals, rtf {a.rtf}, seed {a.seed}",
                  flush=True)
            results.append(run_world(world, a.goals, a.rtf, a.seed, drive))

    print("\nnavigation, kinematic drive (before) and motor drive (after), same goals; ratios "
          "are medians over succeeded goals, against the visibility-graph reference")
    print(f"{'world':<18}{'drive':<11}{'rejected':>9}{'reached':>9}{'collisions':>11}"
          f"{'t/ref':>7}{'len/ref':>9}{'max':>7}{'max err m':>11}{'watchdog':>10}")
    for r in results:
        print(f"{r['world']:<18}{r['drive']:<11}{r['rejected']:>4}/{r['goals']:<4}"
              f"{r['reached']:>4}/{r['accepted']:<4}{r['collisions']:>11}{r['time_ratio']:>7.2f}"
              f"{r['length_ratio']:>9.3f}{r['length_ratio_max']:>7.3f}{r['error_max']:>11.3f}"
              f"{r['watchdog']:>10}")
    print(f"targets: reached {REACHED_M} m on every accepted goal, 0 collisions, t/ref <= 1.3, "
          "len/ref <= 1.05")

    print("\nEKF on the real sim, over the same runs")
    print_ekf_table([(r["world"], r["drive"], r["ekf"]) for r in results])

    print("\ncontrol loop latency, wall ms: input received -> next cmd_vel received "
          f"(rtf {a.rtf}; cmd_vel runs at 20 Hz of sim time)")
    print(f"{'world':<18}{'drive':<11}{'pose med':>10}{'pose p99':>10}{'scan med':>10}"
          f"{'scan p99':>10}{'raw RT med':>12}{'raw RT p99':>12}")
    for r in results:
        print(f"{r['world']:<18}{r['drive']:<11}{pct(r['pose_ms'], .5):>10.2f}"
              f"{pct(r['pose_ms'], .99):>10.2f}{pct(r['scan_ms'], .5):>10.2f}"
              f"{pct(r['scan_ms'], .99):>10.2f}{pct(r['raw_ms'], .5):>12.2f}"
              f"{pct(r['raw_ms'], .99):>12.2f}")


if __name__ == "__main__":
    main()
