"""The mapping subcommands of `navstack`: ``explore`` and ``map save``.

    navstack explore [--save FILE.yaml] [--max-goals N] [--timeout S] [--config PROFILE.toml]
    navstack map save FILE.yaml

``explore`` is a client of a running stack whose map comes from the mapping service (profile
``mapping``): it reads ``<ns>/map`` and ``<ns>/pose``, picks the nearest reachable frontier
(`services.mapping.explore`, on the planner's own configuration space), sends it as a Goal
on ``<ns>/goal``, follows ``<ns>/nav/status`` to its end, and repeats until no reachable
frontier is left; then it prints the explored area (m^2 of known free cells) and exits 0. A goal
whose frontier disappears while the robot is on its way (seen from afar) is canceled and the next
one chosen. It always stops: after ``--max-goals`` goals or ``--timeout`` wall seconds it prints
the same report and exits 3. Exit 1 when the stack gives it no map or no pose within
``--ready-timeout`` seconds.

``map save`` `get`s the current map from the ``<ns>/map`` queryable and writes it in the ROS
map_server format (YAML + PGM, thresholds 0.65 / 0.196) with `common.map_io.save_map_yaml`, so
``navstack up --map FILE.yaml`` (the sim) and ROS tools load it. If several services answer
(a sim still serving its static map next to the mapping service), the newest (largest stamp)
wins and the command says so.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from common import messages as m
from common.client import Client, terminal_status
from common.config import ConfigError
from common.keys import Keys
from common.map_io import save_map_yaml
from common.waiting import wait_until
from common.robot import load_with_robot

MAP_WAIT_S = 30.0
"""Wall seconds to wait for the first map and pose (default of --ready-timeout)."""
FRESH_MAP_WAIT_S = 10.0
"""After a goal ends, wall seconds to wait for a map stamped after its end."""
CANCEL_WAIT_S = 5.0


def register(add: Callable[[str, str], argparse.ArgumentParser]) -> None:
    """Add ``explore`` and ``map`` to the `navstack` parser (launch/cli.py calls this)."""
    ex = add("explore", "frontier exploration: drive to the nearest reachable frontier until "
                        "none is left, then report the explored area")
    ex.add_argument("--save", metavar="FILE.yaml", default=None,
                    help="write the final map there (map_server YAML + PGM)")
    ex.add_argument("--max-goals", type=int, default=40,
                    help="stop after this many goals (default: %(default)s)")
    ex.add_argument("--timeout", type=float, default=900.0,
                    help="stop after this many wall seconds (default: %(default)s)")
    ex.add_argument("--goal-timeout", type=float, default=180.0,
                    help="give up on one goal after this many wall seconds (default: "
                         "%(default)s)")
    ex.add_argument("--ready-timeout", type=float, default=MAP_WAIT_S,
                    help="wall seconds to wait for the first map and pose (default: "
                         "%(default)s)")
    ex.add_argument("--config", metavar="PROFILE.toml", default=None,
                    help="stack profile whose [planner] table the planner runs with, so "
                         "reachability is judged on the same configuration space")
    ex.set_defaults(func=cmd_explore)

    mp = add("map", "map commands: `map save FILE.yaml` writes the current <ns>/map")
    mp.add_argument("action", choices=("save",), help="save: write the map to FILE.yaml")
    mp.add_argument("file", metavar="FILE.yaml", help="the map_server YAML to write (the PGM "
                                                      "goes beside it)")
    mp.add_argument("--timeout", type=float, default=5.0,
                    help="seconds to wait for the map (default: %(default)s)")
    mp.set_defaults(func=cmd_map)


def _client(args: argparse.Namespace) -> Client:
    return Client.open(args.ns, args.mode, args.connect, args.zenoh_config)


# -- map save ----------------------------------------------------------------------------------


def get_map(client: Client, timeout_s: float, out: Any = sys.stdout) -> m.OccupancyGrid | None:
    """Every reply of the `<ns>/map` queryable; the newest (largest stamp), or None."""
    keys = client.keys
    grids = client.get_all(keys.map, m.OccupancyGrid, timeout_s, on_bad=lambda problem: print(
        f"{keys.map}: ignored a reply that is not a map: {problem}", file=out))
    if not grids:
        return None
    if len(grids) > 1:
        print(f"{keys.map}: {len(grids)} services answered (stamps "
              f"{', '.join(f'{g.stamp:.1f}' for g in grids)}); taking the newest", file=out)
    return max(grids, key=lambda g: g.stamp)


def describe(grid: m.OccupancyGrid) -> str:
    res2 = grid.resolution ** 2
    free = float(((grid.data >= 0) & (grid.data < 50)).sum()) * res2
    occ = float((grid.data >= 50).sum()) * res2
    return (f"{grid.width} x {grid.height} cells at {grid.resolution:g} m, origin "
            f"({grid.origin_x:.2f}, {grid.origin_y:.2f}); {free:.1f} m^2 free, {occ:.1f} m^2 "
            "occupied")


def write_map(grid: m.OccupancyGrid, path: str | Path) -> Path:
    """Write `grid` as FILE.yaml + FILE.pgm; returns the image path."""
    path = Path(path)
    if path.suffix not in (".yaml", ".yml"):
        raise ValueError(f"{path}: the map file must end in .yaml")
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_map_yaml(grid, path)


def cmd_map(args: argparse.Namespace) -> int:
    keys = Keys(args.ns)
    with _client(args) as c:
        grid = get_map(c, args.timeout)
    if grid is None:
        print(f"navstack map save: nothing answered on {keys.map} within {args.timeout:g} s "
              "(is the mapping service, or a sim, running?)", file=sys.stderr)
        return 1
    try:
        image = write_map(grid, args.file)
    except (OSError, ValueError) as exc:
        print(f"navstack map save: {exc}", file=sys.stderr)
        return 1
    print(f"saved {args.file} and {image.name}: {describe(grid)}")
    return 0


# -- explore -----------------------------------------------------------------------------------


class _Watch:
    """The latest map, pose and clock, the NavStatus of our goals, the collisions."""

    def __init__(self, client: Client) -> None:
        self.lock = threading.Lock()
        self.map: m.OccupancyGrid | None = None
        self.map_stamp = -1.0
        self._pose = client.latest(client.keys.pose, m.PoseWithCovariance)
        self.clock = 0.0
        self.statuses: dict[str, list[m.NavStatus]] = {}
        self.collisions: list[m.Collision] = []
        keys = client.keys
        client.subscribe(keys.map, m.OccupancyGrid, self.offer_map)
        client.subscribe(keys.nav_status, m.NavStatus, self._on_status)
        client.collect(keys.collision, m.Collision, self.collisions, self.lock)
        client.subscribe(keys.clock, m.Clock, self._on_clock)

    def offer_map(self, grid: m.OccupancyGrid) -> None:
        with self.lock:
            if grid.stamp >= self.map_stamp:
                self.map, self.map_stamp = grid, grid.stamp

    @property
    def pose(self) -> m.PoseWithCovariance | None:
        return self._pose.get()

    def _on_status(self, st: m.NavStatus) -> None:
        with self.lock:
            self.statuses.setdefault(st.goal_id, []).append(st)

    def _on_clock(self, msg: m.Clock) -> None:
        self.clock = msg.stamp

    def grid(self) -> m.OccupancyGrid | None:
        with self.lock:
            return self.map

    def end_of(self, goal_id: str) -> m.NavStatus | None:
        with self.lock:
            return terminal_status(self.statuses.get(goal_id, []), goal_id)


def _planner_config(path: str | None) -> Any:
    from services.planner.config import PlannerConfig

    return load_with_robot(PlannerConfig, "planner", path)[0]


def cmd_explore(args: argparse.Namespace) -> int:
    from services.mapping.explore import ExploreParams, Explorer, known_free_area_m2

    keys = Keys(args.ns)
    try:
        planner_cfg = _planner_config(args.config)
    except (ConfigError, OSError) as exc:
        print(f"navstack explore: {exc}", file=sys.stderr)
        return 2
    params = ExploreParams()
    started = time.monotonic()
    say = lambda text: print(text, flush=True)  # noqa: E731

    with _client(args) as client:
        watch = _Watch(client)
        first = get_map(client, 2.0, out=sys.stderr)
        if first is not None:
            watch.offer_map(first)
        if not wait_until(lambda: watch.pose is not None and watch.map is not None,
                          args.ready_timeout):
            missing = [k for k, v in ((keys.pose, watch.pose),
                                      (keys.map, watch.map)) if v is None]
            say(f"navstack explore: nothing on {' and '.join(missing)} within "
                f"{args.ready_timeout:g} s (start the stack with --profile mapping)")
            return 1
        t0 = watch.clock
        tried: list[tuple[float, float]] = []
        outcome: dict[str, int] = {}
        finished = False
        stop_reason = ""
        last_end = watch.map_stamp
        while True:
            if len(tried) >= args.max_goals:
                stop_reason = f"stopped after --max-goals {args.max_goals} goals"
                break
            if time.monotonic() - started > args.timeout:
                stop_reason = f"stopped after --timeout {args.timeout:g} s"
                break
            # decide on a map that includes what the robot saw up to the last goal's end
            wait_until(lambda: watch.map_stamp >= last_end, FRESH_MAP_WAIT_S)
            grid = watch.grid()
            pose = watch.pose
            assert grid is not None and pose is not None
            try:
                explorer = Explorer(grid, planner_cfg, params)
            except ValueError as exc:
                say(f"navstack explore: {exc}")
                return 2
            if explorer.reachable(pose.x, pose.y) is None:
                # the robot stands in the inflated zone (or off the map) on this map: look
                # again on the next one rather than conclude anything
                say(f"[{watch.clock:7.1f}] the robot at ({pose.x:.2f}, {pose.y:.2f}) is not "
                    "in free space on this map; waiting for the next map")
                stamp = watch.map_stamp
                if not wait_until(lambda: watch.map_stamp > stamp, FRESH_MAP_WAIT_S):
                    stop_reason = "the robot stays outside the free space of the map"
                    break
                continue
            goal = explorer.next_goal(pose.x, pose.y, tried)
            if goal is None:
                finished = True
                break
            tried.append((goal.x, goal.y))
            goal_id = f"explore-{len(tried)}"
            say(f"[{watch.clock:7.1f}] goal {len(tried)}: ({goal.x:.2f}, {goal.y:.2f}), "
                f"{goal.distance_m:.1f} m away, frontier of {goal.cluster_cells} cells, "
                f"{explorer.clusters} frontier(s) in all")
            client.put(keys.goal, m.Goal(x=goal.x, y=goal.y, id=goal_id))
            state = _follow(client, watch, goal_id, goal.x, goal.y, params, planner_cfg,
                            args.goal_timeout)
            outcome[state] = outcome.get(state, 0) + 1
            end = watch.end_of(goal_id)
            last_end = end.stamp if end is not None else watch.clock
            reason = f" ({end.reason})" if end is not None and end.reason and \
                state != m.NavState.SUCCEEDED else ""
            say(f"[{watch.clock:7.1f}] goal {len(tried)}: {state}{reason}")
        grid = watch.grid()
        assert grid is not None
        area = known_free_area_m2(grid)
        with watch.lock:
            collisions = len(watch.collisions)
        summary = ", ".join(f"{n} {s}" for s, n in sorted(outcome.items())) or "none"
        say("")
        say("navstack explore: " + ("no reachable frontier left" if finished
                                    else stop_reason))
        say(f"  explored area        {area:8.2f} m^2 known free")
        say(f"  map                  {describe(grid)}")
        say(f"  goals                {len(tried):8d} ({summary})")
        say(f"  sim time             {watch.clock - t0:8.1f} s")
        say(f"  wall time            {time.monotonic() - started:8.1f} s")
        say(f"  collisions           {collisions:8d}")
        if args.save:
            saved = get_map(client, 2.0, out=sys.stderr) or grid
            try:
                image = write_map(saved, args.save)
            except (OSError, ValueError) as exc:
                say(f"navstack explore: cannot save the map: {exc}")
                return 1
            say(f"  saved                {args.save} (+ {image.name})")
        return 0 if finished else 3


def _follow(client: Client, watch: _Watch, goal_id: str, gx: float, gy: float, params: Any,
            planner_cfg: Any, timeout_s: float) -> str:
    """Wait for the goal's end; cancel it once its frontier is gone. Returns the end state
    ("cleared" when canceled because the frontier was seen from afar, "timeout")."""
    from services.mapping.explore import Explorer

    deadline = time.monotonic() + timeout_s
    checked = watch.map_stamp
    while time.monotonic() < deadline:
        end = watch.end_of(goal_id)
        if end is not None:
            return end.state
        if watch.map_stamp > checked:
            checked = watch.map_stamp
            grid = watch.grid()
            if grid is not None:
                try:
                    near = Explorer(grid, planner_cfg, params).frontier_near(
                        gx, gy, params.approach_m + 0.15)
                except ValueError:
                    near = True
                if not near:
                    client.put(client.keys.goal_cancel, m.Cancel(id=goal_id))
                    wait_until(lambda: watch.end_of(goal_id) is not None, CANCEL_WAIT_S)
                    return "cleared"
        time.sleep(0.1)
    client.put(client.keys.goal_cancel, m.Cancel(id=goal_id))
    wait_until(lambda: watch.end_of(goal_id) is not None, CANCEL_WAIT_S)
    return "timeout"
