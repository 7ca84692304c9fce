"""Floods (issue 15): a goal flood from one client, and a rogue publisher on the sensor keys,
on the headless stack through the launcher.

* 1000 goals/s for 10 s of wall time (the rate achieved is printed: one Python client on a
  loaded machine may fall short): the newest goal wins (it succeeds, at its place), every goal
  ends with exactly one terminal NavStatus (each put is reliable and blocking, so none is lost
  on the way; the check is per goal id over every NavStatus seen), and the navigator's and the
  planner's resident memory stays within `RSS_BOUND_MB` of its value before the flood.
* A second publisher puts 5x the sim's scan and odom rates on `<ns>/scan` and `<ns>/odom`
  (garbage: random ranges, odometry that jumps) for 10 s while a goal is driven: the
  localization's odometry gate keeps the estimate on the robot, the robot touches nothing,
  the goal ends exactly once (where it was asked to be by ground truth, or with a reason), no
  service crashes or restarts, and a goal after the rogue stops succeeds. What the goal did
  under the rogue is printed (``pytest -s``).
"""

from __future__ import annotations

import bisect
import math
import os
import random
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
import zenoh

from common import messages as m
from tests.support import Stack, pids_with, wait_alive, wait_until

pytestmark = pytest.mark.integration

RTF = float(os.environ.get("NAVSTACK_TEST_RTF", "4"))
FLOOD_RATE_HZ = 1000.0
FLOOD_S = float(os.environ.get("NAVSTACK_FLOOD_S", "10"))
WARM_BURST_S = FLOOD_S
"""A first burst like the measured flood, before it (the warm-up of "memory flat"): the
buffers a flood fills (Zenoh's queues on the way, the allocator's arenas) grow with the backlog
the navigator has not taken yet, which on a loaded machine grows with the flood's length; a
burst as long sets that high-water mark, and a leak (something kept per goal) still shows as
growth in the second flood of 10 000 goals."""
RSS_BOUND_MB = 25.0
"""Growth of VmRSS allowed over the flood (10 000 goals): flat is a few MB of allocator slack."""
SERVICES = ["sim", "localization", "planner", "controller", "navigator"]
ROGUE_S = 10.0
"""Wall seconds the rogue publishes (40 s of sim time at rtf 4) while the goal is driven."""
ROGUE_POSE_ERROR_M = 0.25
"""Largest |estimate - truth| allowed under the rogue: the EKF's own error is centimetres; a
fused rogue odometry message moves it by up to a metre."""
ARRIVED_M = 0.2
"""A goal that succeeded must have the robot this near it by ground truth (the goal tolerance
plus the estimate's error)."""
ARRIVED_UNDER_ROGUE_M = 0.10 + ROGUE_POSE_ERROR_M
"""The goal driven under the rogue ends where the estimate is within the goal tolerance
(0.10 m), and the estimate may be off by up to ROGUE_POSE_ERROR_M then (it succeeded 0.20 m
from the goal by truth at load 5-12, the estimate within its bound)."""
A, B = (-1.1, -0.5), (0.55, -1.6)


@pytest.fixture(scope="module")
def stack():
    s = Stack(world="turtlebot3_world", rtf=RTF)
    try:
        yield s
    finally:
        s.close()


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise AssertionError(f"no VmRSS for pid {pid}")


def pid_of(stack: Stack, name: str) -> int:
    pids = pids_with(f"services.{name}", stack.endpoint)
    assert len(pids) == 1, (name, pids)
    return pids[0]


def terminal_counts(stack: Stack) -> Counter[str]:
    with stack.run.lock:
        return Counter(s.goal_id for s in stack.run.statuses if s.state in m.TERMINAL_STATES)


def flood(pub: zenoh.Publisher, seconds: float, prefix: str) -> tuple[list[str], float]:
    """Goals at FLOOD_RATE_HZ for `seconds` (wall), alternating A and B; the ids and the start."""
    ids: list[str] = []
    t0 = time.monotonic()
    while (now := time.monotonic()) - t0 < seconds:
        due = int((now - t0) * FLOOD_RATE_HZ) + 1
        while len(ids) < due:
            i = len(ids)
            x, y = (A, B)[i % 2]
            goal = m.Goal(x=x, y=y, id=f"{prefix}-{i:05d}")
            pub.put(m.encode(goal))
            ids.append(goal.id)
        time.sleep(0.001)
    return ids, t0


@pytest.mark.timeout(300)
def test_a_goal_flood_newest_wins_each_goal_ends_once_memory_flat(stack):
    warm = stack.goal(*A, goal_id="flood-warm-up", timeout_s=120)
    assert warm.state == "succeeded", warm
    pids = {n: pid_of(stack, n) for n in ("navigator", "planner")}
    assert stack.session is not None
    pub = stack.session.declare_publisher(stack.keys.goal,
                                          congestion_control=zenoh.CongestionControl.BLOCK)
    try:
        # Memory flat means after warm-up (as bench/soak.py judges it): a first burst as long
        # sets the allocator's and Zenoh's buffers' high-water mark, then the flood is measured.
        burst, _ = flood(pub, WARM_BURST_S, "burst")
        back = m.Goal(x=A[0], y=A[1], id="burst-end")
        pub.put(m.encode(back))
        end = stack.wait_end(back.id, 120)
        assert end is not None and end.state == "succeeded", end
        assert wait_until(lambda: set(burst) <= set(terminal_counts(stack)), 60)
        before = {n: rss_mb(p) for n, p in pids.items()}
        ids, t0 = flood(pub, FLOOD_S, "flood")
        # the newest goal: to B, so the robot has to drive there
        last = m.Goal(x=B[0], y=B[1], id=f"flood-{len(ids):05d}")
        pub.put(m.encode(last))
        ids.append(last.id)
    finally:
        pub.undeclare()
    sent_s = time.monotonic() - t0
    rate = len(ids) / sent_s
    print(f"flood | {len(ids)} goals in {sent_s:.2f} s wall: {rate:.0f} goals/s "
          f"(target {FLOOD_RATE_HZ:.0f})")
    end = stack.wait_end(last.id, 200)
    assert end is not None and end.state == "succeeded", (end, stack.launcher.text()[-3000:])
    assert wait_until(lambda: set(ids) <= set(terminal_counts(stack)), 60), \
        f"{len(set(ids) - set(terminal_counts(stack)))} goals without an end"
    time.sleep(1.0)
    counts = terminal_counts(stack)
    sent = set(ids)  # once: built per item of 20000 counts it took minutes at load 25-30
    twice = {g: c for g, c in counts.items() if g in sent and c != 1}
    assert not twice, dict(list(twice.items())[:10])
    with stack.run.lock:
        ends = {s.goal_id: s for s in stack.run.statuses if s.state in m.TERMINAL_STATES}
    kinds = Counter((ends[g].state, ends[g].reason) for g in ids[:-1])
    print(f"flood | terminal states of the {len(ids) - 1} older goals: {dict(kinds)}")
    # An older goal may only have succeeded where the robot stood when the flood began (A: the
    # warm-up's goal; within tolerance at once): none to B, where only the newest took it.
    won = [g for g in ids[:-1] if ends[g].state == "succeeded"]
    assert all(int(g.split("-")[1]) % 2 == 0 for g in won), f"an old goal to B won: {won[:5]}"
    truth = stack.truth()
    assert truth is not None and math.hypot(truth.x - B[0], truth.y - B[1]) <= 0.15, truth
    after = {n: rss_mb(p) for n, p in pids.items()}
    print("flood | VmRSS before -> after: " + ", ".join(
        f"{n} {before[n]:.1f} -> {after[n]:.1f} MB" for n in pids))
    for n in pids:
        assert pid_of(stack, n) == pids[n], f"{n} restarted during the flood"
        assert after[n] - before[n] <= RSS_BOUND_MB, (n, before[n], after[n])


class Rogue:
    """Puts garbage LaserScan and Odometry on the stack's keys at 5x the sim's rates (sim time,
    so 5x the wall rates at this rtf), stamped with the current clock."""

    def __init__(self, stack: Stack, factor: float = 5.0) -> None:
        self.stack = stack
        self.session = zenoh.open(self._config(stack.endpoint))
        self.scan_hz = 5.0 * factor * RTF  # wall
        self.odom_hz = 50.0 * factor * RTF
        self.sent = Counter[str]()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def _config(endpoint: str) -> zenoh.Config:
        from common.session import make_config

        return make_config("client", [endpoint])

    def _run(self) -> None:
        rng = random.Random(15)
        k = self.stack.keys
        t0 = time.monotonic()
        n_scan = n_odom = 0
        while not self.stop.is_set():
            el = time.monotonic() - t0
            stamp = self.stack.run.clock
            while n_odom < el * self.odom_hz:
                self.session.put(k.odom, m.encode(m.Odometry(
                    stamp=stamp, x=rng.uniform(-3, 3), y=rng.uniform(-3, 3),
                    theta=rng.uniform(-math.pi, math.pi), v=rng.uniform(-1, 1),
                    w=rng.uniform(-3, 3))))
                n_odom += 1
            while n_scan < el * self.scan_hz:
                self.session.put(k.scan, m.encode(m.LaserScan(
                    stamp=stamp, angle_min=0.0, angle_increment=2 * math.pi / 360,
                    range_min=0.12, range_max=3.5,
                    ranges=[rng.uniform(0.0, 4.0) for _ in range(360)])))
                n_scan += 1
            time.sleep(0.002)
        self.sent.update(odom=n_odom, scan=n_scan)

    def __enter__(self) -> "Rogue":
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.session.close()


def localization_errors(stack: Stack, t0: float, t1: float) -> list[float]:
    """|estimate - truth| (m) for each pose stamped in [t0, t1], matched with the truth pose of
    the same stamp (both come from the sim's clock; 20 ms apart at most)."""
    with stack.run.lock:
        poses = [p for p in stack.run.poses if t0 <= p.stamp <= t1]
        truth = sorted(stack.run.truth, key=lambda t: t.stamp)
    stamps = [t.stamp for t in truth]
    out = []
    for p in poses:
        i = bisect.bisect_left(stamps, p.stamp)
        near = [truth[j] for j in (i - 1, i) if 0 <= j < len(truth)]
        best = min(near, key=lambda t: abs(t.stamp - p.stamp), default=None)
        if best is not None and abs(best.stamp - p.stamp) <= 0.02 + 1e-6:
            out.append(math.hypot(p.x - best.x, p.y - best.y))
    return out


@pytest.mark.timeout(300)
def test_a_rogue_scan_and_odom_publisher_at_5x_is_survived_safely(stack):
    """What a robotics engineer expects from a second publisher at 5x the scan and odom rates
    (docs/reliability.md, "Floods and soak"):

    * odometry: the rogue's poses jump metres between messages, which no TurtleBot3 does; the
      localization's plausibility gate drops them, so the estimate stays on the real robot
      (it was 0.85-1.43 m off before the gate);
    * scans: a garbage scan with a return 0.2 m ahead cannot be told from a real one, so the
      controller may stop for it and the navigator may run its recoveries: the robot must stay
      safe (no collision), the goal must end exactly once, and if it ends without arriving
      it says why; once the rogue stops the robot carries on (it succeeds where it is asked
      to be, by ground truth) or has ended with a reason;
    * nothing crashes or restarts, and a next goal succeeds without re-initialising the EKF
      (after clearing the costmap of the garbage scans' marks, as an operator would).
    """
    assert wait_alive(stack.session, "tb3", SERVICES, 30)
    pids = {n: pid_of(stack, n) for n in SERVICES}
    here = stack.truth()
    assert here is not None
    far = max((A, B), key=lambda p: math.hypot(p[0] - here.x, p[1] - here.y))
    near = A if far == B else B
    goal = m.Goal(x=far[0], y=far[1], id="rogue-goal")
    with stack.run.lock:
        collisions_before = len(stack.run.collisions)
    with Rogue(stack) as rogue:
        start = stack.put_goal(goal)
        time.sleep(ROGUE_S)
        rogue_end = stack.run.clock
    print(f"rogue | {rogue.sent['odom']} odom and {rogue.sent['scan']} scans in {ROGUE_S:.0f} s "
          f"wall ({rogue.sent['odom'] / ROGUE_S:.0f} and {rogue.sent['scan'] / ROGUE_S:.0f} /s), "
          f"{rogue_end - start:.1f} s of sim time")
    end = stack.wait_end(goal.id, 150)
    errors = localization_errors(stack, start, rogue_end)
    truth = stack.truth()
    assert truth is not None
    off_m = math.hypot(truth.x - far[0], truth.y - far[1])
    print(f"rogue | localization error under the rogue: max {max(errors, default=math.nan):.3f}"
          f" m over {len(errors)} poses; goal: {end and (end.state, end.reason)} after "
          f"{end and end.stamp - start:.1f} s sim; robot {off_m:.2f} m from it (truth)")
    assert len(errors) >= 10, "too few estimates under the rogue to judge the localization"
    assert max(errors) <= ROGUE_POSE_ERROR_M, \
        f"the estimate left the robot under the rogue: {max(errors):.2f} m"
    assert "odometry gate" in stack.launcher.text(), "no drop of the rogue's odometry logged"
    assert end is not None, "the goal never ended"
    if end.state == "succeeded":
        assert off_m <= ARRIVED_UNDER_ROGUE_M, \
            f"succeeded {off_m:.2f} m from the goal (by truth)"
    else:
        assert end.reason, end
    with stack.run.lock:
        hits = stack.run.collisions[collisions_before:]
    assert not hits, f"the robot touched something under the rogue: {hits[:3]}"
    time.sleep(1.0)
    assert terminal_counts(stack)[goal.id] == 1
    assert {n: pid_of(stack, n) for n in SERVICES} == pids, "a service restarted"
    assert "exited with code" not in stack.launcher.text()
    # The stack still works once the rogue is gone, with the estimate it kept. Its garbage
    # scans leave marks in the planner's obstacle layer where no real beam passes since, and a
    # robot standing in one's inflation is refused as a start (the planner's rule): as an
    # operator would after a sensor incident, clear the costmap first.
    replies = list(stack.session.get(stack.keys.planner_clear, timeout=10.0))
    assert any(r.ok is not None for r in replies), "planner/clear was not answered"
    nxt = stack.goal(*near, goal_id="after-rogue", timeout_s=150)
    assert nxt.state == "succeeded", (nxt, stack.launcher.text()[-3000:])
    truth = stack.truth()
    assert truth is not None and math.hypot(truth.x - near[0], truth.y - near[1]) <= ARRIVED_M
