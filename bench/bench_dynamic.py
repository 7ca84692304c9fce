"""Live obstacles (issue 13): the sim's speed with actors, and navigation among them.

    .venv/bin/python bench/bench_dynamic.py sim [--actors 10] [--seconds 6]
    .venv/bin/python bench/bench_dynamic.py nav [--runs 20] [--rtf 6] [--scenarios ...]
        [--layer on off] [--off-runs N] [--contacts]

``sim``: the real-time factor of the sim with N actors walking in the house, against the same
world with none, measured in the same run: the pure core (physics, lidar, landmarks, odometry,
flat out, no Zenoh) and the real process (``python -m services.sim --rtf 1000`` over a router,
a clock-only subscriber; achieved = clock stamps over their arrival time). Target: at least 20x
real time headless with 10 actors.

``nav``: per scenario (`SCENARIOS`: a world with [[unmapped]] / [[actors]] and a round of
goals), `--runs` seeded runs through the whole stack (the launcher's headless profile; run i
uses sim seed i and the goals rotated by i), each run's goals sent one after the other over
``<ns>/goal`` and followed to their end on ``<ns>/nav/status``. An arena-rosnav style table per
scenario: success rate, collisions (and at fault: the robot drove itself toward the contact:
it was moving, its speed at the contact (the sim's Collision) above 0.02 m/s, and the
controller's last cmd_vel before it, within 0.25 s of sim time, drives the robot, |v| >
0.02 m/s, along a heading (truth) with a positive component toward the actor's centre, or for
the map (walls, pillars, unmapped boxes) toward the mean of their cells within the footprint +
0.1 m; a walker bumping a standing, turning or retreating robot, or pushing a robot
the collision monitor has stopped into a pillar, is not at fault, whatever speed the push
gives it; an unstopped robot driving into a pillar or a box is), time and
driven path length per goal (medians over succeeded goals), the minimum clearance to any actor
(disc to disc, from ``<ns>/sim/truth`` and ``<ns>/sim/actors``), and the RMS jerk of the
robot's speed (m/s^3, from truth at 50 Hz smoothed over 0.1 s). Next to it, the same runs with
the obstacle layer and the collision monitor off (today's behaviour: the planner sees only the
map; `--off-runs` runs fewer of those, seeds 0..N-1, and the footnote says so). The layer-on
runs use the shipped headless profile as it is (its obstacle layer forgets marks: a mark seen
in passing after 1 s, a confirmed one 30 s after it was last seen). Every goal that does not
succeed is explained: where the robot ended and how far the pose estimate was off, the two
nearest actors, the costmap round it (ASCII), the NavStatus reasons it went through, and the
launcher's log saved to a file; the footnote counts the failed goals that ended with
localization lost (estimate > 0.25 m or 0.2 rad off). A run in which a service's executor
fell behind its inputs (the runtime's "callbacks fall behind" lines) prints the most each one
dropped, of its streams (past their depth) and past the queue's cap (whatever the key), and the
footnote counts those runs. `--contacts` lists every contact.
Targets: unmapped static 100 % success and 0 collisions; pedestrians >= 95 % success
and 0 at-fault collisions.

The nav part needs the navigator (branch ``navigator``) and the planner / controller servers
with the obstacle layer wired (branch ``servers``); until they land it reports what is missing.
The switches it sets are `LAYER_OFF` (profile keys the planner and controller nodes are to read).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import signal
import statistics
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import messages as m  # noqa: E402
from services.planner.core import distance_to_polyline  # noqa: E402
from services.sim.actors import ActorSpec  # noqa: E402
from services.sim.worlds import WORLDS_DIR, load_world  # noqa: E402

ROBOT_RADIUS_M = 0.105
PUSHED_MPS = 0.22 * 1.1
"""A contact at more than the robot's top speed (+10 %) is the robot being shoved (into a wall
by a walker that does not yield), not the robot driving into something."""
COMMAND_RECENT_S = 0.25
"""A cmd_vel this recent (sim time; the controller sends 20 Hz) is what the robot was doing."""
DRIVING_MPS = 0.02
"""A commanded |v| above this is the robot driving itself."""
PROFILES_DIR = Path(__file__).resolve().parents[1] / "launch" / "profiles"
LAYER_OFF = {"planner": "obstacle_layer = false", "controller": "collision_monitor = false"}
"""Profile lines that turn the live-obstacle handling off (the nodes' keys, once wired)."""
LAYER_ON: dict[str, str] = {}
"""Profile lines of the layer-on runs: none, the shipped headless profile as it is (its
``[planner] obstacle_persist_s`` forgets marks: docs/planner.md)."""


@dataclass(frozen=True)
class Scenario:
    name: str
    world: str
    goals: tuple[tuple[float, float], ...]
    kind: str
    """"static" or "pedestrians": which targets apply."""


SCENARIOS = {
    "house_boxes": Scenario("house_boxes", "house_boxes",
                            ((3.6, -1.6), (3.5, 1.8), (-1.2, 2.0), (-4.0, -3.0)), "static"),
    "corridor": Scenario("corridor", "corridor_crowd", ((4.3, 0.0), (-4.3, 0.0)), "pedestrians"),
    "doorway": Scenario("doorway", "doorway_crossing", ((3.0, 0.0), (-3.0, 0.0)), "pedestrians"),
    "pillars": Scenario("pillars", "pillars_wanderers",
                        ((2.0, 0.5), (0.55, 2.0), (-2.0, -0.5)), "pedestrians"),
}


# --------------------------------------------------------------------------------------------
# sim: real-time factor with actors
# --------------------------------------------------------------------------------------------

def house_with_actors(n: int) -> tuple[object, Path]:
    """The house with `n` actors looping through its rooms: the World, and the same as a TOML
    file (for the real process)."""
    base = load_world("house")
    loops = [((-3.5, -1.5), (-1.0, -1.5), (-1.0, -3.3), (-3.5, -3.3)),
             ((1.0, -1.2), (4.3, -1.2), (4.3, -2.8), (1.0, -2.8)),
             ((1.0, 1.0), (4.0, 1.0), (4.0, 2.0), (1.0, 2.0)),
             ((-4.5, 1.0), (-3.0, 1.0), (-3.0, 1.5), (-4.5, 1.5)),
             ((-2.0, 1.0), (-0.5, 1.0), (-0.5, 2.3), (-2.0, 2.3))]
    specs = []
    for i in range(n):
        pts = loops[i % len(loops)]
        k = (i // len(loops)) % len(pts)
        pts = pts[k:] + pts[:k]  # a second actor on a loop starts at another corner
        specs.append(ActorSpec(f"a{i}", 0.22, 0.4 + 0.08 * i, pts, "loop", i % 2 == 0, 0.5))
    text = (WORLDS_DIR / "house.toml").read_text().replace('name = "house"',
                                                          'name = "house_actors"')
    for s in specs:
        text += (f'\n[[actors]]\nid = "{s.id}"\nradius_m = {s.radius_m}\nspeed_mps = '
                 f'{s.speed_mps}\nwaypoints = {[list(p) for p in s.waypoints]}\n'
                 f'yields = {"true" if s.yields else "false"}\n')
    path = Path(tempfile.mkdtemp(prefix="bench_dynamic_")) / "house_actors.toml"
    path.write_text(text)
    return replace(base, actors=tuple(specs)), path  # type: ignore[arg-type]


def cmd_sim(args: argparse.Namespace) -> int:
    from bench.bench_sim import core_rtf, process_rtf

    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores\n")
    world0 = load_world("house")
    world_n, path = house_with_actors(args.actors)
    print(f"1. core only (no Zenoh), 30 s of sim time, all sensors, house world")
    print(f"{'actors':>7}{'caster':>9}{'rtf':>9}{'ms/scan':>10}{'vs no actors':>14}")
    for caster in ("numpy", "pymunk"):
        r0, ms0 = core_rtf(world0, caster, 30.0)
        rn, msn = core_rtf(world_n, caster, 30.0)
        print(f"{0:>7}{caster:>9}{r0:>9.1f}{ms0:>10.3f}{1.0:>14.2f}")
        print(f"{args.actors:>7}{caster:>9}{rn:>9.1f}{msn:>10.3f}{rn / r0:>14.2f}")
    print(f"\n2. the real process over a router (requested rtf 1000: flat out), clock subscriber")
    print(f"{'actors':>7}{'achieved rtf':>14}{'sim CPU':>9}{'vs no actors':>14}")
    a0, c0, _ = process_rtf("house", 1000.0, args.seconds, False)
    an, cn, _ = process_rtf(str(path), 1000.0, args.seconds, False)
    print(f"{0:>7}{a0:>14.1f}{c0:>9.0%}{1.0:>14.2f}")
    print(f"{args.actors:>7}{an:>14.1f}{cn:>9.0%}{an / a0:>14.2f}")
    print(f"\ntarget: >= 20x real time with {args.actors} actors: "
          f"{'met' if min(an, rn) >= 20 else 'NOT met'}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


# --------------------------------------------------------------------------------------------
# nav: scenarios through the whole stack
# --------------------------------------------------------------------------------------------

@dataclass
class Trace:
    """What one run saw: truth, actors, collisions (sim time)."""

    truth: list[tuple[float, float, float]] = field(default_factory=list)
    actors: list[m.Actors] = field(default_factory=list)
    collisions: list[m.Collision] = field(default_factory=list)
    drive: list[tuple[float, float, float]] = field(default_factory=list)
    """(stamp, v, w) the controller commanded on cmd_vel."""
    headings: list[tuple[float, float]] = field(default_factory=list)
    """(stamp, theta) from truth."""
    occupied: np.ndarray | None = None
    """[k, 2] centres of the world's occupied cells: its map and its unmapped shapes."""
    paths: list[tuple[float, np.ndarray]] = field(default_factory=list)
    """(stamp, [n, 2] poses) of each path the navigator gave the controller."""

    def occupied_near(self, x: float, y: float, reach_m: float) -> tuple[float, float] | None:
        """The mean of the occupied cell centres within `reach_m` of (x, y), or None."""
        if self.occupied is None:
            return None
        d = np.hypot(self.occupied[:, 0] - x, self.occupied[:, 1] - y)
        near = self.occupied[d <= reach_m]
        return None if len(near) == 0 else (float(near[:, 0].mean()), float(near[:, 1].mean()))
    lock: threading.Lock = field(default_factory=threading.Lock)


def at_fault(c: m.Collision, trace: Trace, own_speed: bool = True) -> bool:
    """The robot drove itself toward the contact (module docstring): it was moving (the
    Collision's robot speed above `DRIVING_MPS`), the controller's last command before it
    (within `COMMAND_RECENT_S`) moved the robot (|v| > `DRIVING_MPS`), and, for an actor,
    along a heading with a positive component toward the actor's centre. A robot the monitor
    had stopped, or one turning in place, that a walker pushes into a pillar or runs into is
    not at fault, whatever speed the push gives it; nor is a standing robot whose newest
    command by stamp, stamped before the contact, reached the sim after it (lockstep lets the
    sim run up to `[sim] max_command_lag_s` past a command's stamp). Without a recent command
    (none recorded) the robot's velocity from truth decides, as before commands were kept.
    `own_speed` False drops the robot-speed condition (the rule before session 8, for the
    count the run line prints beside the at-fault one)."""
    with trace.lock:
        cmds = [d for d in trace.drive if c.stamp - COMMAND_RECENT_S <= d[0] <= c.stamp]
        headings = [h for h in trace.headings if abs(h[0] - c.stamp) < 0.1]
        truth = [t for t in trace.truth if abs(t[0] - c.stamp) < 0.1]
        actors = min(trace.actors, key=lambda a: abs(a.stamp - c.stamp), default=None)
    if cmds and headings:
        v = max(cmds, key=lambda d: d[0])[1]
        if abs(v) <= DRIVING_MPS or (own_speed and c.robot_speed <= DRIVING_MPS):
            return False
        theta = min(headings, key=lambda h: abs(h[0] - c.stamp))[1]
        forward = 1.0 if v > 0.0 else -1.0
        vx, vy = forward * math.cos(theta), forward * math.sin(theta)
        if c.with_ == "map":
            # toward the map's occupied cells within reach of the footprint (their mean)
            near = trace.occupied_near(c.x, c.y, ROBOT_RADIUS_M + 0.1)
            if near is None:
                return True
            return vx * (near[0] - c.x) + vy * (near[1] - c.y) > 0.0
    else:
        if c.robot_speed <= DRIVING_MPS or c.robot_speed > PUSHED_MPS:
            return False
        if c.with_ == "map":
            return True
        if len(truth) < 2:
            return True
        (t0, x0, y0), (t1, x1, y1) = truth[0], truth[-1]
        if t1 <= t0:
            return True
        vx, vy = (x1 - x0) / (t1 - t0), (y1 - y0) / (t1 - t0)
    if actors is None:
        return True
    for a in actors.actors:
        if a.id == c.with_:
            return vx * (a.x - c.x) + vy * (a.y - c.y) > 0.0
    return True


def contact_context(c: m.Collision, trace: Trace) -> str:
    """For `--contacts`: how the robot came to touch (truth and commands around the contact,
    and its distance from the path it followed), to tell tracking from lag from a bad plan."""
    with trace.lock:
        truth = [t for t in trace.truth if c.stamp - 1.0 <= t[0] <= c.stamp]
        heading = min(trace.headings, key=lambda h: abs(h[0] - c.stamp), default=None)
        cmds = [d for d in trace.drive if c.stamp - 1.0 <= d[0] <= c.stamp]
        paths = [p for p in trace.paths if p[0] <= c.stamp]
    parts = []
    if heading is not None:
        parts.append(f"heading {math.degrees(heading[1]):.0f} deg")
    if cmds:
        t, v, w = cmds[-1]
        parts.append(f"last command ({v:.2f} m/s, {w:.2f} rad/s) stamped {c.stamp - t:.2f} s "
                     "before")
    if paths and truth:
        poses = paths[-1][1]

        def off(x: float, y: float) -> float:
            return distance_to_polyline(poses, x, y)

        samples = [min(truth, key=lambda q: abs(q[0] - (c.stamp - dt))) for dt in (1.0, 0.5, 0.2)]
        parts.append("off its path by " + ", ".join(
            f"{off(q[1], q[2]):.3f}" for q in samples) + f", {off(c.x, c.y):.3f} m "
            "(1, 0.5, 0.2 s before; at contact)")
    return "; ".join(parts)


def near_actor(c: m.Collision, trace: Trace) -> str:
    """The actor nearest a contact, as text (for the at-fault lines)."""
    with trace.lock:
        actors = min(trace.actors, key=lambda a: abs(a.stamp - c.stamp), default=None)
    if actors is None or not actors.actors:
        return ""
    a = min(actors.actors, key=lambda a: math.hypot(a.x - c.x, a.y - c.y))
    gap = math.hypot(a.x - c.x, a.y - c.y) - a.radius - ROBOT_RADIUS_M
    with trace.lock:
        cmds = [d for d in trace.drive if c.stamp - 0.5 <= d[0] <= c.stamp]
    cmd = ", commanded " + " ".join(f"{v:.2f}" for _, v, _ in cmds[-6:]) if cmds else ""
    return f"; nearest actor {a.id} gap {gap:.2f} m, v ({a.vx:.2f}, {a.vy:.2f}){cmd}"


def min_clearance(trace: Trace) -> float:
    with trace.lock:
        truth = np.array([t for t in trace.truth]).reshape(-1, 3)
        actors = list(trace.actors)
    best = math.inf
    if len(truth) == 0:
        return best
    for a in actors:
        i = int(np.clip(np.searchsorted(truth[:, 0], a.stamp), 0, len(truth) - 1))
        x, y = truth[i, 1], truth[i, 2]
        for act in a.actors:
            best = min(best, math.hypot(act.x - x, act.y - y) - act.radius - ROBOT_RADIUS_M)
    return best


def rms_jerk(truth: np.ndarray) -> float:
    """RMS of d^2 v / dt^2 of the speed along the path, smoothed over 0.1 s (5 samples)."""
    if len(truth) < 20:
        return math.nan
    t, x, y = truth[:, 0], truth[:, 1], truth[:, 2]
    dt = np.diff(t)
    ok = dt > 0
    v = np.hypot(np.diff(x), np.diff(y))[ok] / dt[ok]
    tv = t[1:][ok]
    kernel = np.ones(5) / 5
    v = np.convolve(v, kernel, mode="valid")
    tv = np.convolve(tv, kernel, mode="valid")
    a = np.diff(v) / np.diff(tv)
    ta = (tv[1:] + tv[:-1]) / 2
    a = np.convolve(a, kernel, mode="valid")
    ta = np.convolve(ta, kernel, mode="valid")
    j = np.diff(a) / np.diff(ta)
    return float(np.sqrt(np.mean(j * j))) if len(j) else math.nan


def explain_failure(stack, trace: Trace, goal_id: str) -> list[str]:
    """Where and how a goal that did not succeed ended: the robot's truth pose, the actors
    nearest it, and the distinct NavStatus (state, reason) it went through, in order."""
    out = []
    with stack.run.lock:
        statuses = [s for s in stack.run.statuses if s.goal_id == goal_id]
        truth = stack.run.truth[-1] if stack.run.truth else None
    with trace.lock:
        actors = trace.actors[-1] if trace.actors else None
    if truth is not None:
        with stack.run.lock:
            pose = stack.run.poses[-1] if stack.run.poses else None
        est = "" if pose is None else (
            f"; estimate off by {math.hypot(pose.x - truth.x, pose.y - truth.y):.2f} m, "
            f"{abs(math.remainder(pose.theta - truth.theta, math.tau)):.2f} rad")
        out.append(f"robot at ({truth.x:.2f}, {truth.y:.2f}, {truth.theta:.2f}) t "
                   f"{truth.stamp:.1f} s{est}")
        if actors is not None:
            near = sorted(((math.hypot(a.x - truth.x, a.y - truth.y) - a.radius - ROBOT_RADIUS_M,
                            a) for a in actors.actors), key=lambda t: t[0])[:2]
            out += [f"actor {a.id} at ({a.x:.2f}, {a.y:.2f}) gap {g:.2f} m v ({a.vx:.2f}, "
                    f"{a.vy:.2f})" for g, a in near]
    out += costmap_picture(stack, truth, actors)
    seen, history = None, []
    for st in statuses:
        key = (st.state, st.reason[:40])
        if key != seen:
            history.append(f"t {st.stamp:7.1f} {st.state}: {st.reason}")
            seen = key
    out += history[-25:]
    log = Path(tempfile.mkdtemp(prefix="bench_dynamic_fail_")) / f"{goal_id}.log"
    log.write_text(stack.launcher.text())
    out.append(f"launcher log: {log}")
    return out


FALL_BEHIND = re.compile(r"(\w+): callbacks fall behind: (?:dropped (\d+) of the oldest|"
                         r"\S+ keeps its newest \d+ waiting; (\d+) older)")


def executor_drops(log_text: str) -> dict[tuple[str, str], int]:
    """From a launcher's log: the most callbacks each service's executor dropped, by kind
    ("streams": a stream's oldest past its depth; "commands": past the queue's cap, whatever
    the key, as the runtime did for every key before session 11), from its 'callbacks fall
    behind' lines (each gives the count so far)."""
    most: dict[tuple[str, str], int] = {}
    for line in log_text.splitlines():
        hit = FALL_BEHIND.search(line)
        if hit is None:
            continue
        svc, cap, streams = hit.groups()
        key = (svc, "past the cap" if cap is not None else "of streams")
        most[key] = max(most.get(key, 0), int(cap if cap is not None else streams))
    return most


LOST_M, LOST_RAD = 0.25, 0.2
"""A failed goal whose pose estimate ended farther than this from the truth: localization lost."""


def estimate_error(stack) -> tuple[float, float] | None:
    """(m, rad) between the latest pose estimate and the latest truth."""
    with stack.run.lock:
        pose = stack.run.poses[-1] if stack.run.poses else None
        truth = stack.run.truth[-1] if stack.run.truth else None
    if pose is None or truth is None:
        return None
    return (math.hypot(pose.x - truth.x, pose.y - truth.y),
            abs(math.remainder(pose.theta - truth.theta, math.tau)))


def costmap_picture(stack, truth, actors, half_m: float = 1.2) -> list[str]:
    """The planner's costmap round the robot, every 0.1 m: '#' lethal, '+' inscribed (the
    robot's centre may not stand there), '.' free, 'R' the robot, 'a' an actor's centre."""
    if truth is None:
        return []
    grid = stack.client.get(stack.keys.costmap, m.OccupancyGrid, 2.0)
    if grid is None:
        return ["(no costmap)"]
    data = np.asarray(grid.data)
    marks = {(round(truth.x, 1), round(truth.y, 1)): "R"}
    for a in (actors.actors if actors is not None else []):
        marks.setdefault((round(a.x, 1), round(a.y, 1)), "a")
    rows = []
    for y in np.arange(truth.y + half_m, truth.y - half_m - 1e-9, -0.1):
        line = ""
        for x in np.arange(truth.x - half_m, truth.x + half_m + 1e-9, 0.1):
            mark = marks.get((round(x, 1), round(y, 1)))
            c = int((x - grid.origin_x) / grid.resolution)
            r = int((y - grid.origin_y) / grid.resolution)
            if mark is None:
                v = data[r, c] if 0 <= r < grid.height and 0 <= c < grid.width else -1
                mark = "#" if v >= 100 else "+" if v >= 99 else "?" if v < 0 else "."
            line += mark
        rows.append(f"  {line}")
    return [f"costmap round the robot (x {truth.x - half_m:.1f}..{truth.x + half_m:.1f}, "
            f"north up):"] + rows


def profile_with(layer_on: bool) -> str:
    text = (PROFILES_DIR / "headless.toml").read_text()
    for table, line in (LAYER_ON if layer_on else LAYER_OFF).items():
        text = text.replace(f"[{table}]\n", f"[{table}]\n{line}\n", 1)
    path = Path(tempfile.mkdtemp(prefix="bench_dynamic_")) / "profile.toml"
    path.write_text(text)
    return str(path)


@dataclass
class Tally:
    """What the runs of one scenario and setting measured so far."""

    runs: int = 0
    not_started: int = 0
    rows: list = field(default_factory=list)
    collisions: int = 0
    fault: int = 0
    standing: int = 0
    """Contacts at fault by the newest command alone, the robot standing (not counted)."""
    lost: int = 0
    clearances: list[float] = field(default_factory=list)
    jerks: list[float] = field(default_factory=list)
    paths: list[float] = field(default_factory=list)
    """Per run: the paths the navigator sent (`<ns>/path`, not empty) per goal."""
    behind_runs: int = 0
    """Runs in which a service's executor dropped callbacks (`executor_drops`)."""

    def result(self) -> dict:
        ok = [r for r in self.rows if r.state == "succeeded"]
        med = lambda v: statistics.median(v) if v else math.nan  # noqa: E731
        return {"runs": self.runs, "goals": len(self.rows), "ok": len(ok),
                "collisions": self.collisions, "fault": self.fault,
                "standing": self.standing, "lost": self.lost, "behind": self.behind_runs,
                "time": med([r.time_to_goal_s for r in ok]),
                "length": med([r.driven_length_m for r in ok]),
                "clearance": min(self.clearances, default=math.nan),
                "jerk": med([j for j in self.jerks if math.isfinite(j)]),
                "paths": med(self.paths), "paths_max": max(self.paths, default=math.nan)}


def run_once(sc: Scenario, i: int, rtf: float, layer_on: bool, tally: Tally,
             verbose: bool = False) -> None:
    """Seeded run `i` of a scenario (sim seed i, the goals rotated by i), added to `tally`."""
    from launch.demo import summarise
    from tests.support import Stack

    try:
        stack = Stack(world=sc.world, rtf=rtf, profile=profile_with(layer_on),
                      extra=["--seed", str(i)])
    except RuntimeError as exc:  # the stack did not come up (a starved machine): no run
        tally.not_started += 1
        print(f"  {sc.name} layer {'on ' if layer_on else 'off'} run {i + 1}: not started "
              f"({str(exc).splitlines()[0]})", flush=True)
        return
    world = load_world(sc.world)  # what the robot can touch: the map and the unmapped shapes
    grid = replace(world, polygons=world.polygons + world.unmapped_polygons,
                   circles=world.circles + world.unmapped_circles).occupancy_grid()
    rows_, cols_ = np.nonzero(np.asarray(grid.data) >= 65)
    trace = Trace(occupied=np.column_stack((grid.origin_x + (cols_ + 0.5) * grid.resolution,
                                            grid.origin_y + (rows_ + 0.5) * grid.resolution)))
    assert stack.session is not None
    k = stack.keys

    def on_truth(s):
        p = m.decode(m.Pose2D, bytes(s.payload))
        with trace.lock:
            trace.truth.append((p.stamp, p.x, p.y))
            trace.headings.append((p.stamp, p.theta))

    def on_actors(s):
        a = m.decode(m.Actors, bytes(s.payload))
        with trace.lock:
            trace.actors.append(a)

    def on_cmd(s):
        t = m.decode(m.Twist, bytes(s.payload))
        with trace.lock:
            trace.drive.append((t.stamp, t.v, t.w))

    def on_path(s):
        p = m.decode(m.Path, bytes(s.payload))
        with trace.lock:
            trace.paths.append((p.stamp, np.asarray(p.poses, dtype=float).reshape(-1, 2)))

    subs = [stack.session.declare_subscriber(k.truth, on_truth),
            stack.session.declare_subscriber(k.actors, on_actors),
            stack.session.declare_subscriber(k.cmd_vel, on_cmd),
            stack.session.declare_subscriber(k.path, on_path)]
    rows = []
    try:
        goals = sc.goals[i % len(sc.goals):] + sc.goals[:i % len(sc.goals)]
        for j, (x, y) in enumerate(goals):
            goal = m.Goal(x=x, y=y, id=f"{sc.name}-{i}-{j}")
            start = stack.put_goal(goal)
            stack.wait_end(goal.id, 300.0)
            time.sleep(0.2)
            rows.append(summarise(stack.run, goal, start))
            if rows[-1].state != "succeeded":
                print(f"    {goal.id} (layer {'on' if layer_on else 'off'}): {rows[-1].state} "
                      f"({rows[-1].reason})", flush=True)
                for line in explain_failure(stack, trace, goal.id):
                    print(f"      {line}", flush=True)
                err = estimate_error(stack)
                tally.lost += err is not None and (err[0] > LOST_M or err[1] > LOST_RAD)
    finally:
        for s in subs:
            s.undeclare()
        trace.collisions = list(stack.run.collisions)
        log_text = stack.launcher.text()
        sim_contacts = [line for line in log_text.splitlines()
                        if "contact with" in line] if verbose else []
        stack.close()
    behind = executor_drops(log_text)
    if behind:
        tally.behind_runs += 1
        print("    executor fell behind: " + ", ".join(
            f"{svc} {n} {kind}" for (svc, kind), n in sorted(behind.items())), flush=True)
    tally.runs += 1
    tally.rows += rows
    tally.collisions += len(trace.collisions)
    if verbose and trace.collisions:
        print("    contacts: " + "; ".join(
            f"t {c.stamp:.1f} {c.with_} {c.robot_speed:.2f} m/s at ({c.x:.2f}, {c.y:.2f})"
            for c in trace.collisions), flush=True)
        for c in trace.collisions:
            if c.with_ == "map":
                print(f"      t {c.stamp:.1f}: {contact_context(c, trace)}", flush=True)
        for line in sim_contacts:
            print(f"      sim: {line.strip()[-160:]}", flush=True)
    faults = [c for c in trace.collisions if at_fault(c, trace)]
    standing = [c for c in trace.collisions
                if at_fault(c, trace, own_speed=False) and c not in faults]
    tally.fault += len(faults)
    tally.standing += len(standing)
    for c in faults:
        print(f"    at fault: t {c.stamp:.1f} s with {c.with_} at {c.robot_speed:.2f} m/s, "
              f"robot at ({c.x:.2f}, {c.y:.2f}){near_actor(c, trace)}", flush=True)
    for c in standing:
        print(f"    standing (at fault by the newest command alone): t {c.stamp:.1f} s with "
              f"{c.with_} at {c.robot_speed:.2f} m/s, robot at ({c.x:.2f}, {c.y:.2f})"
              f"{near_actor(c, trace)}", flush=True)
    if rows:
        tally.paths.append(sum(len(p) > 0 for _, p in trace.paths) / len(rows))
    tally.clearances.append(min_clearance(trace))
    tally.jerks.append(rms_jerk(np.array(trace.truth).reshape(-1, 3)))
    print(f"  {sc.name} layer {'on ' if layer_on else 'off'} run {i + 1}: "
          f"{sum(r.state == 'succeeded' for r in tally.rows)}/{len(tally.rows)} goals so far, "
          f"{tally.collisions} collisions, {tally.fault} at fault ({tally.standing} more, the "
          "robot standing, by the newest command alone)", flush=True)


def run_scenario(sc: Scenario, runs: int, rtf: float, layer_on: bool,
                 verbose: bool = False) -> dict:
    """`runs` seeded runs of one setting (the module docstring); the table's figures."""
    tally = Tally()
    for i in range(runs):
        run_once(sc, i, rtf, layer_on, tally, verbose)
    return tally.result()


def cmd_nav(args: argparse.Namespace) -> int:
    from common.runtime import ServiceSpec  # noqa: F401  (the stack must import)

    if not (Path(__file__).resolve().parents[1] / "services" / "navigator").is_dir():
        print("the navigator (services/navigator) is not on this branch yet: the scenarios "
              "need it (goal ledger, replanning, recoveries). Nothing run.")
        return 2
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    off_runs = args.off_runs or args.runs
    tallies = {name: {"on": Tally() if "on" in args.layer else None,
                      "off": Tally() if "off" in args.layer else None}
               for name in args.scenarios}
    interrupted = False

    def on_term(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    try:
        # seed by seed, scenario by scenario, on and off side by side: an interrupted run
        # still has every scenario and both settings
        for i in range(args.runs):
            for name in args.scenarios:
                sc = SCENARIOS[name]
                for label, layer_on in (("on", True), ("off", False)):
                    t = tallies[name][label]
                    if t is not None and (layer_on or i < off_runs):
                        run_once(sc, i, args.rtf, layer_on, t, args.contacts)
    except KeyboardInterrupt:
        interrupted = True
        print("\ninterrupted: the table holds the runs completed", flush=True)
    def result(t: Tally | None) -> dict | None:
        return t.result() if t is not None and t.runs else None

    def paths_cell(r: dict) -> str:
        return f"{r['paths']:.1f} / {r['paths_max']:.1f}"

    results = [(SCENARIOS[name], result(tallies[name]["on"]), result(tallies[name]["off"]))
               for name in args.scenarios]
    print(f"\n{'scenario':<13}{'layer':>6}{'runs':>5}{'success':>9}{'coll.':>7}{'at fault':>9}"
          f"{'time s':>8}{'path m':>8}{'min clr m':>10}{'jerk':>7}{'paths/goal':>12}  target")
    for sc, on, off in results:
        target = ("100 %, 0 collisions" if sc.kind == "static"
                  else ">= 95 %, 0 at fault")
        for label, r in (("on", on), ("off", off)):
            if r is None:
                continue
            rate = r["ok"] / r["goals"] if r["goals"] else math.nan
            print(f"{sc.name:<13}{label:>6}{r['runs']:>5}{rate:>9.0%}{r['collisions']:>7}"
                  f"{r['fault']:>9}{r['time']:>8.1f}{r['length']:>8.2f}{r['clearance']:>10.2f}"
                  f"{r['jerk']:>7.2f}{paths_cell(r):>12}  "
                  f"{target if label == 'on' else ''}")
    for name in args.scenarios:
        for label, t in tallies[name].items():
            if t is not None and t.not_started:
                print(f"{name} layer {label}: {t.not_started} runs not started (the stack did "
                      "not come up within its ready timeout)")
    for sc, on, off in results:
        for label, r in (("on", on), ("off", off)):
            if r is not None and r["standing"]:
                print(f"{sc.name} layer {label}: at fault leaves out {r['standing']} contacts "
                      f"with the robot standing (<= {DRIVING_MPS} m/s) whose newest command by "
                      "stamp drove it toward the contact (lockstep: it can reach the sim after)")
            if r is not None and r["behind"]:
                print(f"{sc.name} layer {label}: in {r['behind']} of {r['runs']} runs a "
                      "service's executor fell behind and dropped callbacks (per run above)")
            if r is not None and r["goals"] > r["ok"]:
                print(f"{sc.name} layer {label}: {r['lost']} of {r['goals'] - r['ok']} failed "
                      f"goals ended with the pose estimate off by more than {LOST_M} m or "
                      f"{LOST_RAD} rad (localization lost, e.g. after a shove)")
    runs = (f"{args.runs} seeded runs per scenario and setting" if off_runs == args.runs else
            f"{args.runs} seeded runs per scenario with the layer on, {off_runs} (seeds 0.."
            f"{off_runs - 1}) with it off")
    print(f"\n{runs}{' asked (runs: those completed)' if interrupted else ''} at rtf "
          f"{args.rtf}; time and path: medians per succeeded goal; min clr: smallest "
          "disc-to-disc gap to an actor; jerk: median over runs of the RMS jerk (m/s^3); "
          "paths/goal: the paths the navigator sent per goal of a run (<ns>/path, the first "
          "and every replan it sent on), median / max over the runs")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("sim", help="sim real-time factor with actors")
    s.add_argument("--actors", type=int, default=10)
    s.add_argument("--seconds", type=float, default=6.0, help="wall seconds per process run")
    n = sub.add_parser("nav", help="navigation scenarios (needs the navigator)")
    n.add_argument("--runs", type=int, default=20)
    n.add_argument("--rtf", type=float, default=6.0)
    n.add_argument("--off-runs", type=int, default=0,
                   help="runs of the layer-off column (default: --runs)")
    n.add_argument("--contacts", action="store_true", help="print every contact of a run")
    n.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS))
    n.add_argument("--layer", nargs="+", default=["on", "off"], choices=["on", "off"],
                   help="with the obstacle layer and collision monitor on, off, or both (the "
                        "default: both, side by side)")
    args = ap.parse_args()
    return cmd_sim(args) if args.cmd == "sim" else cmd_nav(args)


if __name__ == "__main__":
    sys.exit(main())
