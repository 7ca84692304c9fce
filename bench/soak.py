"""Soak: the headless stack (plus viz) through the launcher at a high rtf, a stream of goals for a
stretch of sim time (an hour by default), and the memory of every service watched.

    python bench/soak.py                       # 3600 s of sim time at rtf 10 (about 6 min wall
                                               # when the machine keeps up)
    python bench/soak.py --sim-s 600 --rtf 8   # a shortened run

Goals go back and forth between open points of turtlebot3_world, each one sent when the previous
one ended (and, every `--preempt-every` goals, one sent mid-drive to preempt the running one).
After `--warm-up-s` of sim time the resident memory (VmRSS from /proc) of every service is
taken as its reference; at the end each must be within `--rss-tolerance` (10 %) of it. Every
goal sent must have exactly one terminal NavStatus. Printed: the counts (goals sent, succeeded,
canceled, failed, ...), the rss of each service after warm-up and at the end, the sim and wall
time, the achieved rtf. Exit 0 when every check holds, 1 otherwise.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import messages as m  # noqa: E402
from tests.support import Stack, pids_with, wait_until  # noqa: E402

PLACES = [(-1.1, -0.5), (0.55, -1.6), (-0.5, -1.6), (1.6, 0.55)]
SERVICES = ["sim", "localization", "planner", "controller", "navigator", "viz"]
WARM_UP_S = 600.0
"""Sim seconds before the memory reference: until every bounded buffer is full. The longest to
fill are viz's two trails (`trail_max_points` 5000 at `trail_min_step_m` 0.02: 100 m of
driving, about 500-700 s of sim time of this soak's goals); viz's memory follows the length of
the strips it re-logs, so it rises until then (179 to 212 MB from 139 to 696 s of sim time on
2026-12-16) and is flat after (212-219 MB from 696 to 2600 s). 120 s took a reference
before that and charged the trails' filling as growth."""


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return math.nan


def service_rss(stack: Stack) -> dict[str, tuple[int, float]]:
    out = {}
    for name in SERVICES:
        pids = pids_with(f"services.{name}", stack.endpoint)
        if len(pids) == 1:
            out[name] = (pids[0], rss_mb(pids[0]))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sim-s", type=float, default=3600.0, help="sim seconds to run (3600)")
    ap.add_argument("--rtf", type=float, default=10.0, help="real-time factor (10)")
    ap.add_argument("--warm-up-s", type=float, default=WARM_UP_S,
                    help=f"sim seconds before the memory reference is taken ({WARM_UP_S:g})")
    ap.add_argument("--rss-tolerance", type=float, default=0.10,
                    help="allowed relative rss change after warm-up (0.10)")
    ap.add_argument("--preempt-every", type=int, default=5,
                    help="every N-th goal is preempted mid-drive by the next (5; 0: never)")
    ap.add_argument("--goal-timeout-s", type=float, default=120.0,
                    help="wall seconds a goal may take before the soak counts it as lost")
    args = ap.parse_args(argv)

    # a SIGTERM (a CI timeout, `kill`) unwinds like an exception: the stack is stopped below
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    t_wall0 = time.monotonic()
    stack = Stack(world="turtlebot3_world", rtf=args.rtf, profile="default",
                  extra=["--no-ros2", "--record", "/tmp/navstack-soak.rrd"])
    sent: list[str] = []
    lost: list[str] = []
    reference: dict[str, tuple[int, float]] = {}
    try:
        sim0 = stack.run.clock
        i = 0
        while stack.run.clock - sim0 < args.sim_s:
            if not reference and stack.run.clock - sim0 >= args.warm_up_s:
                reference = service_rss(stack)
                print(f"soak: warm-up done at {stack.run.clock - sim0:.0f} s sim: " + ", ".join(
                    f"{n} {r:.1f} MB" for n, (_, r) in reference.items()), flush=True)
            elif reference and i % 10 == 0:
                now = service_rss(stack)
                print(f"soak: {stack.run.clock - sim0:.0f} s sim, {i} goals: " + ", ".join(
                    f"{n} {r:.1f} MB" for n, (_, r) in now.items()), flush=True)
            x, y = PLACES[i % len(PLACES)]
            goal = m.Goal(x=x, y=y, id=f"soak-{i:05d}")
            stack.put_goal(goal)
            sent.append(goal.id)
            i += 1
            if args.preempt_every and i % args.preempt_every == 0:
                # preempt it once it is under way
                wait_until(lambda: any(s.state == "following"
                                       for s in stack.run.status_of(goal.id)), 30, 0.05)
                continue
            if stack.wait_end(goal.id, args.goal_timeout_s) is None:
                lost.append(goal.id)
                print(f"soak: goal {goal.id} has no end after {args.goal_timeout_s:.0f} s wall",
                      flush=True)
        if sent:
            stack.wait_end(sent[-1], args.goal_timeout_s)
        time.sleep(2.0)
        final = service_rss(stack)
        sim_s = stack.run.clock - sim0
        with stack.run.lock:
            statuses = list(stack.run.statuses)
        launcher_text = stack.launcher.text()
    finally:
        stack.close()
    wall_s = time.monotonic() - t_wall0

    ends: dict[str, list[m.NavStatus]] = {}
    for s in statuses:
        if s.state in m.TERMINAL_STATES:
            ends.setdefault(s.goal_id, []).append(s)
    counts = Counter(ends[g][0].state if g in ends else "no end" for g in sent)
    not_once = [g for g in sent if len(ends.get(g, [])) != 1]
    print(f"soak: {sim_s:.0f} s sim in {wall_s:.0f} s wall (achieved rtf {sim_s / wall_s:.2f}, "
          f"requested {args.rtf:g})")
    print(f"soak: {len(sent)} goals sent; " + ", ".join(f"{k} {v}" for k, v in
                                                     sorted(counts.items())))
    print(f"soak: {len(statuses)} NavStatus seen; goals without exactly one terminal status: "
          f"{len(not_once)}" + (f" (e.g. {not_once[:5]})" if not_once else ""))
    restarts = launcher_text.count("; restarting in")
    print(f"soak: service restarts {restarts}")
    ok = not not_once and not lost and restarts == 0
    if not reference:
        print("soak: the run was shorter than the warm-up; no memory reference")
        ok = False
    print(f"{'service':<13} {'after warm-up':>14} {'end':>10} {'change':>8}")
    for name, (pid, ref) in reference.items():
        if name not in final or final[name][0] != pid:
            print(f"{name:<13} {ref:>11.1f} MB {'restarted':>10}")
            ok = False
            continue
        end = final[name][1]
        change = (end - ref) / ref
        flag = "" if abs(change) <= args.rss_tolerance else "  over the tolerance"
        print(f"{name:<13} {ref:>11.1f} MB {end:>7.1f} MB {change:>+7.1%}{flag}")
        ok = ok and abs(change) <= args.rss_tolerance
    print(f"soak: {'ok' if ok else 'FAILED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
