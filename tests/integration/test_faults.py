"""The fault matrix (issue 15): kill -9 each process of the stack while a goal is being driven,
and hang (SIGSTOP for 3 s) the controller and localization, on one stack for the module.

The stack is the default profile through the launcher (sim, localization, planner, controller,
navigator, viz; no ros2) with the router as a process of its own (`navstack up --no-router
--connect`), so the router can be killed too. Each row states and checks:

* **stop**: when nobody can drive the robot safely (the controller gone or hung: the sim's
  cmd_vel watchdog; the pose gone: the controller's stale-pose stop; the router gone: both),
  the robot is at rest within `STOP_LIMIT_S` of sim time after the last input it had (the last
  `<ns>/cmd_vel`, or the last `<ns>/pose`), measured on `<ns>/sim/truth` stamps;
* **back**: the launcher restarted the victim (a new pid, its liveliness token up); after a
  router kill every service reconnects within `RECONNECT_LIMIT_S` of wall time;
* **once**: the goal ended with exactly one terminal NavStatus (or carried on to `succeeded`);
* **next**: a next goal succeeds.

The figures measured by each row are printed (``pytest -s``); docs/reliability.md, "Fault
matrix", has them as a table.
"""

from __future__ import annotations

import math
import os
import signal
import time
from dataclasses import dataclass

import pytest

from common import messages as m
from common.geometry import wrap_angle
from tests.support import (Recorder, RouterProcess, Stack, pids_with, robot_moving,
                           terminal_statuses, wait_alive, wait_until)

pytestmark = pytest.mark.integration

RTF = float(os.environ.get("NAVSTACK_TEST_RTF", "2"))
"""Not 4: a stop is measured in sim time from the victim's last stamp, and the chain it passes
(the sim's clock to the controller, its Twist back to the sim, or the pose to the controller and
its zero Twist to the sim) takes wall time that the rtf multiplies into sim time. On a loaded
2-core machine (load 10-13) those hops took 15-20 ms, 0.05-0.07 s of sim time at rtf 4 on top of
the 0.42 s the watchdog and the brakes take (0.49 s measured against the 0.5 s bound); at rtf 2
they count half as much. On a robot (rtf 1) they are a few ms."""
SERVICES = ["sim", "localization", "planner", "controller", "navigator", "viz"]
STOP_LIMIT_S = 0.5
"""Sim time from the last usable input to the robot at rest."""
RECONNECT_LIMIT_S = 5.0
"""Wall time from the router's restart to every liveliness token up again."""
HANG_S = 3.0
"""Wall time a hung (SIGSTOPped) process stays stopped."""
SETTLE_S = 1.0
"""Wall time after the fault before the victim's last input is read (sooner if a restarted
victim appears: nothing it sends may count): every cmd_vel or pose the victim sent before the
fault has reached this process by then. On a loaded machine this process's own subscribers lag:
reading at once missed the last ones, whose stamps are later (0.06 s of pose and 1.2 s of
cmd_vel stamps at load 12), and counted that much too much stop. A SIGSTOPped victim sends
nothing; a killed one is restarted after the launcher's 0.5 s backoff plus its start-up."""
REST_SPEED_MPS = 0.005
REST_TURN_RADPS = 0.02
REST_HOLD_S = 0.3
PLACES = [(-1.1, -0.5), (-0.5, -1.6), (0.55, -1.6)]
"""Open points of turtlebot3_world, about 1.2 m apart: each row drives between two of them."""


@dataclass
class Row:
    fault: str
    stop_s: float | None = None
    back_s: float | None = None
    end: str = ""
    next_goal: str = ""

    def line(self) -> str:
        stop = "-" if self.stop_s is None else f"{self.stop_s:.2f} s sim"
        back = "-" if self.back_s is None else f"{self.back_s:.1f} s wall"
        return (f"fault-matrix | {self.fault:<22} | stop {stop:<11} | back {back:<11} | "
                f"end {self.end:<40} | next {self.next_goal}")


ROWS: list[Row] = []


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    router = RouterProcess()
    stack = None
    try:
        rrd = tmp_path_factory.mktemp("faults") / "faults.rrd"
        stack = Stack(world="turtlebot3_world", rtf=RTF, profile="default",
                      extra=["--no-ros2", "--record", str(rrd)], router=router.endpoint)
        assert stack.session is not None
        cmd = Recorder(stack.session, stack.keys.cmd_vel, m.Twist)
        yield stack, router, cmd
        cmd.close()
    finally:
        for row in ROWS:
            print(row.line())
        if stack is not None:
            stack.close()
        router.close()


# -- observations ------------------------------------------------------------------------------


def truth_since(stack: Stack, since: float) -> list[m.Pose2D]:
    """The truth samples stamped >= since, of the current sim run only (a restarted sim's clock
    starts again from 0, so older runs' stamps would compare as later)."""
    with stack.run.lock:
        truth = list(stack.run.truth)
    first = len(truth) - 1
    while first > 0 and truth[first - 1].stamp < truth[first].stamp:
        first -= 1
    return [t for t in truth[max(first, 0):] if t.stamp >= since]


def at_rest_from(stack: Stack, since: float) -> float | None:
    """The first truth stamp >= since from which the robot stays at rest for REST_HOLD_S
    (speed under REST_SPEED_MPS and turn rate under REST_TURN_RADPS between truth samples)."""
    truth = truth_since(stack, since - 0.1)
    start: float | None = None
    for a, b in zip(truth, truth[1:]):
        dt = b.stamp - a.stamp
        if dt <= 0.0:
            start = None  # the sim restarted
            continue
        still = (math.hypot(b.x - a.x, b.y - a.y) / dt < REST_SPEED_MPS
                 and abs(wrap_angle(b.theta - a.theta)) / dt < REST_TURN_RADPS)
        if not still:
            start = None
        elif start is None:
            start = a.stamp
        if start is not None and b.stamp - start >= REST_HOLD_S:
            return max(start, since)
    return None


def moving(stack: Stack) -> bool:
    return robot_moving(stack, min_speed_mps=0.08, samples=6)


terminals = terminal_statuses


def last_before(rec: Recorder, wall: float):
    with rec._lock:
        items = [msg for t, msg in rec.items if t <= wall]
    return items[-1] if items else None


def pose_recorder_last(stack: Stack) -> m.PoseWithCovariance | None:
    with stack.run.lock:
        return stack.run.poses[-1] if stack.run.poses else None


def last_input(stack: Stack, cmd: Recorder, stopper: str, fault_wall: float,
               victim: str, pid: int):
    """The last cmd_vel (stopper "cmd") or pose ("pose") the victim sent before the fault at
    wall time `fault_wall`, read SETTLE_S after it or as soon as a restarted victim exists (the
    stop is measured from its stamp, the sim time at which its publisher wrote it)."""
    early = (last_before(cmd, fault_wall + 0.02) if stopper == "cmd"
             else pose_recorder_last(stack))
    wait_until(lambda: pids_with(f"services.{victim}", stack.endpoint) not in ([], [pid]),
               max(0.0, fault_wall + SETTLE_S - time.monotonic()))
    ref = last_before(cmd, time.monotonic()) if stopper == "cmd" else \
        pose_recorder_last(stack)
    if early is not None and ref is not None:
        print(f"fault-matrix | last {stopper} stamped {ref.stamp:.3f} s; read at once, "
              f"{early.stamp:.3f} s ({ref.stamp - early.stamp:.3f} s earlier)")
    return ref


def start_goal(stack: Stack, name: str) -> tuple[m.Goal, tuple[float, float]]:
    """A goal to the open point farthest from the robot; (the goal, a point to come back to)."""
    here = stack.truth()
    assert here is not None
    far = sorted(PLACES, key=lambda p: -math.hypot(p[0] - here.x, p[1] - here.y))
    goal = m.Goal(x=far[0][0], y=far[0][1], id=f"{name}-{time.monotonic_ns() % 10**9}")
    stack.put_goal(goal)
    assert wait_until(lambda: moving(stack), 60), \
        (f"{name}: the robot never moved; statuses {stack.run.status_of(goal.id)}\n"
         + stack.launcher.text()[-4000:])
    return goal, far[1]


def finish_row(stack: Stack, row: Row, goal: m.Goal, back: tuple[float, float]) -> None:
    end = stack.wait_end(goal.id, 150)
    assert end is not None, f"{row.fault}: goal {goal.id} never ended\n" + \
        stack.launcher.text()[-4000:]
    assert end.state in ("succeeded", "failed"), end
    if end.state == "failed":
        assert end.reason, end
    row.end = end.state + (f" ({end.reason})" if end.reason else "")
    time.sleep(1.0)
    ends = terminals(stack, goal.id)
    assert len(ends) == 1, ends
    nxt = stack.goal(*back, goal_id=f"after-{goal.id}", timeout_s=150)
    row.next_goal = nxt.state
    assert nxt.state == "succeeded", (row.fault, nxt, stack.launcher.text()[-3000:])


def service_pid(stack: Stack, name: str) -> int:
    pids = pids_with(f"services.{name}", stack.endpoint)
    assert len(pids) == 1, (name, pids)
    return pids[0]


def wait_restarted(stack: Stack, name: str, old_pid: int, timeout_s: float = 60) -> float:
    """Wall seconds until the victim has a new pid and every service is alive again."""
    t0 = time.monotonic()
    assert wait_until(lambda: pids_with(f"services.{name}", stack.endpoint) not in ([], [old_pid]),
                      timeout_s), f"{name} was not restarted"
    assert stack.session is not None
    assert wait_alive(stack.session, "tb3", SERVICES, timeout_s), f"{name} did not come back"
    return time.monotonic() - t0


# -- the matrix ------------------------------------------------------------------------------

# What stops the robot when each one dies: "cmd" (no more cmd_vel: the sim's watchdog), "pose"
# (no more pose: the controller's stale-pose stop), None (the robot may carry on safely).
KILL_ROWS = [("controller", "cmd"), ("localization", "pose"), ("planner", None),
             ("navigator", None), ("viz", None), ("sim", None)]


@pytest.mark.timeout(240)
@pytest.mark.parametrize("victim,stopper", KILL_ROWS, ids=[v for v, _ in KILL_ROWS])
def test_kill_9_mid_goal(rig, victim, stopper):
    stack, _router, cmd = rig
    row = Row(f"kill -9 {victim}")
    ROWS.append(row)
    goal, back = start_goal(stack, f"kill-{victim}")
    pid = service_pid(stack, victim)
    os.kill(pid, signal.SIGKILL)
    killed_wall = time.monotonic()
    killed_sim = stack.run.clock
    if stopper is not None:
        ref = last_input(stack, cmd, stopper, killed_wall, victim, pid)
        assert ref is not None
        assert wait_until(lambda: at_rest_from(stack, ref.stamp) is not None, 30), \
            f"{victim}: the robot never stopped"
        rest = at_rest_from(stack, ref.stamp)
        assert rest is not None
        row.stop_s = rest - ref.stamp
        assert row.stop_s <= STOP_LIMIT_S, (victim, row.stop_s)
    row.back_s = wait_restarted(stack, victim, pid)
    if victim == "sim":
        # The sim restarts at its spawn, at rest (the stop is immediate); re-initialise the EKF
        # there, as an operator would (RViz2's "2D Pose Estimate").
        assert wait_until(lambda: (t := stack.truth()) is not None and t.stamp < killed_sim, 20)
        t = stack.truth()
        assert t is not None
        row.stop_s = 0.0
        assert stack.session is not None
        stack.session.put(stack.keys.initialpose,
                          m.encode(m.Pose2D(stamp=0.0, x=t.x, y=t.y, theta=t.theta)))
    if victim == "navigator":
        end = stack.wait_end(goal.id, 60)
        assert end is not None and (end.state, end.reason) == ("failed", "navigator restarted")
    assert f"{victim} exited with code -9; restarting" in stack.launcher.text()
    finish_row(stack, row, goal, back)


@pytest.mark.timeout(240)
@pytest.mark.parametrize("victim,stopper", [("controller", "cmd"), ("localization", "pose")],
                         ids=["controller", "localization"])
def test_sigstop_3s_mid_goal(rig, victim, stopper):
    stack, _router, cmd = rig
    row = Row(f"SIGSTOP 3 s {victim}")
    ROWS.append(row)
    goal, back = start_goal(stack, f"hang-{victim}")
    pid = service_pid(stack, victim)
    os.kill(pid, signal.SIGSTOP)
    stopped_wall = time.monotonic()
    try:
        ref = last_input(stack, cmd, stopper, stopped_wall, victim, pid)
        assert ref is not None
        assert wait_until(lambda: at_rest_from(stack, ref.stamp) is not None, HANG_S)
        rest = at_rest_from(stack, ref.stamp)
        assert rest is not None
        row.stop_s = rest - ref.stamp
        time.sleep(max(0.0, stopped_wall + HANG_S - time.monotonic()))
    finally:
        os.kill(pid, signal.SIGCONT)
    t0 = time.monotonic()
    assert stack.session is not None
    assert wait_alive(stack.session, "tb3", SERVICES, 30)
    row.back_s = time.monotonic() - t0
    assert row.stop_s <= STOP_LIMIT_S, (victim, row.stop_s)
    assert service_pid(stack, victim) == pid  # resumed, not restarted
    finish_row(stack, row, goal, back)


@pytest.mark.timeout(240)
def test_kill_9_the_router_mid_goal(rig):
    stack, router, cmd = rig
    row = Row("kill -9 router")
    ROWS.append(row)
    goal, back = start_goal(stack, "kill-router")
    before = stack.truth()
    assert before is not None
    pids = {name: service_pid(stack, name) for name in SERVICES}
    killed = time.monotonic()
    router.kill()
    time.sleep(0.5)
    router.start()
    t0 = time.monotonic()
    assert stack.session is not None
    assert wait_alive(stack.session, "tb3", SERVICES, 30), "the services did not reconnect"
    row.back_s = time.monotonic() - t0
    print(f"fault-matrix | router: listening again {t0 - killed:.2f} s after the kill, every "
          f"service alive {row.back_s:.2f} s later")
    assert {name: service_pid(stack, name) for name in SERVICES} == pids  # none restarted
    assert row.back_s <= RECONNECT_LIMIT_S, row.back_s
    # Nothing the test sees crosses the outage; the robot's travel across it bounds its stop:
    # without cmd_vel the sim brakes within cmd_timeout_s, so it moved at most about
    # v_max x (cmd_timeout_s + one controller period + the braking) while it was unobservable.
    assert wait_until(lambda: (t := stack.truth()) is not None and t.stamp > before.stamp + 0.1,
                      10)
    after = truth_since(stack, before.stamp + 0.01)[0]
    travel = math.hypot(after.x - before.x, after.y - before.y)
    row.stop_s = travel / 0.22  # driving time at full speed that the travel would take
    assert row.stop_s <= STOP_LIMIT_S + 0.2, (travel, before, after)
    finish_row(stack, row, goal, back)
