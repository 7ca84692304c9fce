"""viz over a real router: a short navigation run recorded to .rrd, read back by the rerun CLI
and by rerun's own reader; and garbage on every key it listens to.

The test process plays the rest of the stack: it publishes what sim, localization, planner and
controller would (clock, map, landmark_map, truth, odom, pose with covariance, scan, landmarks,
goal, path, cmd_vel, nav/status, a collision) for a robot driving an arc in a 4 x 4 m room, with
an estimate offset from the truth by a known amount.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from common import messages as m
from common.grid import make_grid
from common.keys import Keys
from services.viz.serve import rerun_binary
from tests.support import REPO, free_port, stop_group, wait_alive, wait_until

# viz writes its .rrd without a footer (services/viz/scene.py): rerun warns when reading one
pytestmark = [pytest.mark.integration,
              pytest.mark.filterwarnings("ignore:RRD file has no footer")]

NS = "tb3"
ROOM_HALF_M = 2.0
RES_M = 0.05
EST_OFFSET = (0.03, -0.02, 0.01)  # estimate - truth: x, y (m), theta (rad)
SETTLE_S = 1.0
"""After the last put, before SIGTERM: samples still in flight when viz stops are not logged."""
RERUN = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
RERUN_ENV = dict(os.environ, RERUN_TELEMETRY_ENABLED="false")
VERIFY = [RERUN or "rerun", "rrd", "verify", "--check-footers", "false"]
"""`rerun rrd verify` of a file written without its footer (on purpose, above): every chunk is
read and checked; only the footer's presence is not asked for."""


def room_grid() -> m.OccupancyGrid:
    n = int(round(2 * ROOM_HALF_M / RES_M))
    data = np.zeros((n, n), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[n // 2:n // 2 + 4, 10:14] = -1  # a patch of unknown
    return make_grid(data, RES_M, -ROOM_HALF_M, -ROOM_HALF_M)


def room_ranges(x: float, y: float, theta: float, n: int = 360, range_max: float = 3.5,
                rng: np.random.Generator | None = None) -> np.ndarray:
    """Exact ranges to the walls |x| = |y| = ROOM_HALF_M (the inner wall faces), plus noise."""
    a = theta + 2 * math.pi * np.arange(n) / n
    dx, dy = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore"):
        tx = np.where(dx > 0, (ROOM_HALF_M - x) / dx, np.where(dx < 0, (-ROOM_HALF_M - x) / dx,
                                                                np.inf))
        ty = np.where(dy > 0, (ROOM_HALF_M - y) / dy, np.where(dy < 0, (-ROOM_HALF_M - y) / dy,
                                                                np.inf))
    r = np.minimum(tx, ty)
    if rng is not None:
        r = r + rng.normal(0.0, 0.01, n)
    return np.where(r > range_max, np.inf, r).astype(np.float32)


class Stack:
    """Publishers for every key, as the real stack would declare them."""

    def __init__(self, session, ns: str = NS) -> None:
        self.keys = Keys(ns)
        self._pubs = {}
        self.session = session

    def put(self, key: str, payload: bytes) -> None:
        pub = self._pubs.get(key)
        if pub is None:  # BLOCK: a burst must not be thinned by Zenoh before viz sees it
            pub = self._pubs[key] = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK)
        pub.put(payload)

    def send(self, key: str, msg) -> None:
        self.put(key, m.encode(msg))

    def close(self) -> None:
        for p in self._pubs.values():
            p.undeclare()


def play_run(stack: Stack, t0: float, duration_s: float, rtf: float, goal_id: str,
             seed: int = 1) -> dict:
    """A robot driving an arc from (-1, -0.5): everything the stack publishes, paced at `rtf`.

    Returns what was sent (stamps of scans, truth poses) for the checks.
    """
    k = stack.keys
    rng = np.random.default_rng(seed)
    v, w = 0.2, 0.25
    x, y, th = -1.0, -0.5, 0.0
    sent = {"scan_stamps": [], "truth": [], "paths": []}
    goal_xy = (0.6, 0.4)
    stack.send(k.goal, m.Goal(x=goal_xy[0], y=goal_xy[1], theta=0.5, id=goal_id))
    steps = int(round(duration_s * 100))
    wall0 = time.monotonic()
    for i in range(steps + 1):
        t = t0 + i * 0.01
        stack.send(k.clock, m.Clock(stamp=t))
        if i % 2 == 0:  # 50 Hz
            stack.send(k.truth, m.Pose2D(stamp=t, x=x, y=y, theta=th))
            sent["truth"].append((t, x, y, th))
            stack.send(k.odom, m.Odometry(stamp=t, x=x + 1.0, y=y + 0.5, theta=th, v=v, w=w))
            ex, ey, eth = x + EST_OFFSET[0], y + EST_OFFSET[1], th + EST_OFFSET[2]
            cov = np.diag([0.02 ** 2, 0.01 ** 2, 0.005 ** 2])
            cov[0, 1] = cov[1, 0] = 0.5 * 0.02 * 0.01
            stack.send(k.pose, m.PoseWithCovariance(stamp=t, x=ex, y=ey, theta=eth, cov=cov))
        if i % 5 == 0:  # 20 Hz
            stack.send(k.cmd_vel, m.Twist(stamp=t, v=v, w=w))
        if i % 10 == 0:  # 10 Hz
            stack.send(k.landmarks, m.LandmarkObservations(stamp=t, observations=[
                m.LandmarkObservation(id=1, range=math.hypot(1.0 - x, 1.0 - y),
                                      bearing=math.atan2(1.0 - y, 1.0 - x) - th)]))
        if i % 20 == 0:  # 5 Hz
            stack.send(k.scan, m.LaserScan(stamp=t, angle_min=0.0,
                                           angle_increment=2 * math.pi / 360, range_min=0.12,
                                           range_max=3.5, ranges=room_ranges(x, y, th, rng=rng)))
            sent["scan_stamps"].append(t)
        if i % 50 == 0:  # 2 Hz
            remaining = math.hypot(goal_xy[0] - x, goal_xy[1] - y)
            state = m.NavState.ACCEPTED if i == 0 else m.NavState.FOLLOWING
            stack.send(k.nav_status, m.NavStatus(stamp=t, goal_id=goal_id, state=state,
                                                 distance_remaining=remaining))
        if i == 10:
            poses = np.array([[x, y], [0.0, -0.3], goal_xy], dtype=float)
            path = m.Path(stamp=t, goal_id=goal_id, poses=poses, planner="astar",
                          heuristic="euclidean", expanded=321, plan_ms=4.5, length=2.0,
                          cost=2.1, goal_theta=0.5)
            stack.send(k.path, path)
            sent["paths"].append(path)
        if i == steps // 2:
            stack.send(k.collision, m.Collision(stamp=t, x=x, y=y))
        x += v * math.cos(th) * 0.01
        y += v * math.sin(th) * 0.01
        th += w * 0.01
        lag = (i * 0.01) / rtf - (time.monotonic() - wall0)
        if lag > 0:
            time.sleep(lag)
    stack.send(k.nav_status, m.NavStatus(stamp=t0 + duration_s, goal_id=goal_id,
                                         state=m.NavState.SUCCEEDED))
    return sent


def read_entities(path: Path) -> dict[str, list]:
    """Every chunk of the recording, by entity path: a list of pyarrow record batches."""
    from rerun.chunk import RrdReader

    out: dict[str, list] = {}
    for chunk in RrdReader(path).stream():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def column(batches: list, name: str) -> list:
    values = []
    for rb in batches:
        if name in rb.schema.names:
            values.extend(rb.column(name).to_pylist())
    return values


def _seconds(v) -> float:
    return v.total_seconds() if hasattr(v, "total_seconds") else v / 1e9


def sim_times_s(batches: list) -> list[float]:
    """The sim_time of every row, sorted (chunks are not stored in any particular order)."""
    out = []
    for rb in batches:
        if "sim_time" in rb.schema.names:
            out.extend(_seconds(v) for v in rb.column("sim_time").to_pylist() if v is not None)
    return sorted(out)


def timed(batches: list, name: str) -> list[tuple[float, object]]:
    """(sim_time, value) of every temporal row that has component `name`, in time order."""
    out = []
    for rb in batches:
        if name in rb.schema.names and "sim_time" in rb.schema.names:
            out.extend((_seconds(t), v) for t, v in zip(rb.column("sim_time").to_pylist(),
                                                        rb.column(name).to_pylist())
                       if t is not None and v is not None)
    return sorted(out, key=lambda tv: tv[0])


def start_viz(start_service, zsession, rrd: Path, extra: tuple[str, ...] = ()):
    viz = start_service("services.viz", ["--save", str(rrd), *extra],
                        env={"RERUN_TELEMETRY_ENABLED": "false"})
    assert wait_alive(zsession, NS, ["viz"]), viz.text()
    return viz


def stop_viz(viz) -> None:
    code = viz.stop(grace_s=5.0)
    assert code == 0, f"viz exited {code}:\n{viz.text()}"
    assert "recording closed" in viz.text(), viz.text()


@pytest.mark.timeout(60)
def test_navigation_run_recorded_and_readable(start_service, zsession, tmp_path):
    rrd = tmp_path / "run.rrd"
    viz = start_viz(start_service, zsession, rrd)
    assert viz.wait_for_output("saving to", 5), viz.text()
    stack = Stack(zsession)
    grid = room_grid()
    stack.send(stack.keys.map, grid)
    stack.send(stack.keys.landmark_map, m.LandmarkMap(stamp=0.0, landmarks=[
        m.Landmark(id=1, x=1.0, y=1.0), m.Landmark(id=2, x=-1.5, y=1.5)]))
    sent = play_run(stack, t0=0.0, duration_s=4.0, rtf=8.0, goal_id="g1")
    stack.close()
    time.sleep(SETTLE_S)
    assert viz.alive(), viz.text()
    stop_viz(viz)
    assert rrd.stat().st_size > 0

    # The rerun CLI that ships with rerun-sdk reads it and lists the entity paths.
    assert RERUN, "the rerun CLI is not installed next to the python interpreter"
    verify = subprocess.run([*VERIFY, str(rrd)], capture_output=True, text=True,
                            env=RERUN_ENV, timeout=60)
    assert verify.returncode == 0, verify.stdout + verify.stderr
    printed = subprocess.run([RERUN, "rrd", "print", str(rrd)], capture_output=True, text=True,
                             env=RERUN_ENV, timeout=60)
    assert printed.returncode == 0, printed.stderr
    for entity in ("/world/map", "/world/landmarks", "/world/path", "/world/truth",
                   "/world/estimate", "/world/estimate_cov", "/world/scan", "/world/trail/truth",
                   "/world/goal", "/world/collisions", "/plots/v/cmd", "/plots/w/cmd",
                   "/plots/loc_error/position_m", "/plots/planning/plan_ms", "/log/nav"):
        assert f" - {entity} - " in printed.stdout, f"{entity} missing from:\n{printed.stdout}"
    assert "ViewBlueprint:space_origin" in printed.stdout  # the default layout travels along

    # And the content is what was sent, in world coordinates, on the sim_time timeline.
    ent = read_entities(rrd)
    gm = ent["/world/map"]
    assert column(gm, "GridMap:cell_size")[0] == [pytest.approx(RES_M)]
    assert column(gm, "GridMap:translation")[0][0][:2] == pytest.approx([-ROOM_HALF_M] * 2)

    scan_times = sim_times_s(ent["/world/scan"])
    assert len(scan_times) >= len(sent["scan_stamps"]) // 2  # latest-only may skip some
    assert set(round(t, 3) for t in scan_times) <= set(round(t, 3) for t in sent["scan_stamps"])
    pts = np.array([p for batch in column(ent["/world/scan"], "Points3D:positions")
                    for p in batch])
    # Placed with the estimate (offset a few cm from the truth): every return lies near a wall.
    wall_gap = np.minimum(np.abs(np.abs(pts[:, 0]) - ROOM_HALF_M),
                          np.abs(np.abs(pts[:, 1]) - ROOM_HALF_M))
    assert len(pts) > 300 and np.max(wall_gap) < 0.12, np.max(wall_gap)

    err = column(ent["/plots/loc_error/position_m"], "Scalars:scalars")
    assert len(err) > 20
    assert np.median([e[0] for e in err]) == pytest.approx(math.hypot(*EST_OFFSET[:2]),
                                                           abs=2e-3)
    path_pts = column(ent["/world/path"], "LineStrips3D:strips")[0][0]
    assert np.array(path_pts)[:, :2] == pytest.approx(sent["paths"][0].poses, abs=1e-5)
    truth_times = sim_times_s(ent["/world/truth"])
    sent_truth = {round(t, 6) for t, *_ in sent["truth"]}
    assert {round(t, 6) for t in truth_times} <= sent_truth  # logged at the stamps sent
    assert len(truth_times) >= 0.9 * len(sent_truth) / 2  # every other one (25 Hz of 50)
    plan = column(ent["/plots/planning/plan_ms"], "Scalars:scalars")
    assert plan == [[4.5]]
    texts = [t for row in column(ent["/log/nav"], "TextLog:text") for t in row]
    assert "g1 succeeded" in texts and any(t.startswith("goal g1 at") for t in texts), texts


def garbage_for(key: str) -> list[bytes]:
    """Payloads that must never crash viz: not msgpack, wrong shapes and types, NaN."""
    nan_array = {"dtype": "<f4", "shape": [3], "data": np.full(3, np.nan, "<f4").tobytes()}
    return [
        b"\xc1\xff garbage",
        b"",
        b"{not json",
        msgpack.packb([1, 2, 3]),
        msgpack.packb({"stamp": "yesterday", "x": [], "y": None}),
        msgpack.packb({"stamp": float("nan"), "x": float("nan"), "y": 0.0, "theta": 0.0,
                       "v": 0.0, "w": 0.0}),
        msgpack.packb({"stamp": 1.0, "angle_min": 0.0, "angle_increment": 0.1,
                       "range_min": 5.0, "range_max": 1.0, "ranges": nan_array}),
        msgpack.packb({"stamp": 1.0, "resolution": 0.05, "origin_x": 0.0, "origin_y": 0.0,
                       "width": 5, "height": 5,
                       "data": {"dtype": "|i1", "shape": [2, 2], "data": b"\x00" * 4}}),
        msgpack.packb({"stamp": 1.0, "x": 0.0, "y": 0.0, "theta": 0.0,
                       "cov": {"dtype": "<f8", "shape": [3, 3],
                               "data": np.diag([-1.0, 1.0, 1.0]).tobytes()}}),
        b'{"x": NaN, "y": 1}',
        np.random.default_rng(7).bytes(256),
    ]


@pytest.mark.timeout(60)
def test_survives_garbage_on_every_key_then_keeps_logging(start_service, zsession, tmp_path):
    rrd = tmp_path / "garbage.rrd"
    viz = start_viz(start_service, zsession, rrd)
    stack = Stack(zsession)
    keys = list(stack.keys.message_types()) + [f"{NS}/not/a/contract/key"]
    for key in keys:
        for payload in garbage_for(key):
            stack.put(key, payload)
    for key in (stack.keys.scan, stack.keys.map, stack.keys.pose, stack.keys.goal):
        assert viz.wait_for_output(f"{key}: dropped message", 10), \
            f"no drop line for {key}:\n{viz.text()}"
    assert viz.alive(), viz.text()

    # Still logging: a valid run after the garbage ends up in the recording.
    stack.send(stack.keys.map, room_grid())
    play_run(stack, t0=10.0, duration_s=1.5, rtf=8.0, goal_id="after-garbage")
    stack.close()
    time.sleep(SETTLE_S)
    assert viz.alive(), viz.text()
    stop_viz(viz)
    ent = read_entities(rrd)
    assert "/world/map" in ent and "/world/scan" in ent
    after = [t for t in sim_times_s(ent["/world/truth"]) if t >= 10.0]
    assert len(after) >= 30 and max(after) == pytest.approx(11.5, abs=0.2)
    assert column(ent["/world/path"], "LineStrips3D:labels")[0] == ["after-garbage"]
    bad = _summary_counts(viz)["bad"]
    assert bad >= len(keys) - 3  # clock: the runtime's own subscription; unknown key: ignored


def _summary_counts(viz) -> dict[str, int]:
    line = next(line for line in viz.output if "recording closed" in line)
    counts = {}
    for part in line.split("recording closed: ")[1].split(", "):
        value, name = part.split(" ")[1], part.split(" ")[0]
        counts[name] = int(value)
    return counts


@pytest.mark.timeout(60)
def test_a_burst_beyond_the_queue_is_dropped_and_counted_not_queued(start_service, zsession,
                                                                   tmp_path):
    conf = tmp_path / "viz.toml"
    conf.write_text("[viz]\nmax_queue_len = 64\nbatch_period_s = 0.5\n")
    rrd = tmp_path / "burst.rrd"
    viz = start_viz(start_service, zsession, rrd, ("--config", str(conf)))
    stack = Stack(zsession)
    n = 3000
    for i in range(n):  # far faster than one batch per 0.5 s can take: the queue overflows
        stack.send(stack.keys.cmd_vel, m.Twist(stamp=i * 0.05, v=0.1, w=0.0))
    stack.close()
    time.sleep(1.5)
    assert viz.alive(), viz.text()
    stop_viz(viz)
    c = _summary_counts(viz)
    assert c["received"] == n  # BLOCK publishers: Zenoh delivered every one
    assert c["dropped"] > 0
    assert c["received"] == c["logged"] + c["dropped"] + c["superseded"] + c["failed"]
    logged = timed(read_entities(rrd)["/plots/v/cmd"], "Scalars:scalars")
    assert len(logged) == c["logged"]
    assert logged[-1][0] == pytest.approx((n - 1) * 0.05)  # the oldest go, the newest stay


@pytest.mark.timeout(30)
def test_default_sink_is_navstack_rrd_in_the_working_directory(router, zsession, tmp_path):
    env = dict(os.environ, RERUN_TELEMETRY_ENABLED="false", PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-u", "-m", "services.viz", "--connect",
                             router.endpoint], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        assert wait_alive(zsession, NS, ["viz"])
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=10)
    assert proc.returncode == 0, out
    assert "saving to navstack.rrd (no sink given: the default)" in out, out
    assert (tmp_path / "navstack.rrd").stat().st_size > 0


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.timeout(60)
@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the CLI's --save, on Ctrl-C
def test_streams_to_a_running_viewer(start_service, zsession, tmp_path):
    """--viewer URL: a rerun gRPC server (the rerun CLI, headless, saving what it receives).

    The server runs as the leader of its own process group and is stopped as a terminal's Ctrl-C
    would stop it (SIGINT to the group), then the group is SIGKILLed: nothing of it outlives the
    test, pass or fail (the `rerun` entry point is a Python wrapper around the binary; a signal to
    the wrapper alone once left the binary running after the suite).
    """
    port = free_port()
    received = tmp_path / "received.rrd"
    with open(tmp_path / "rerun.log", "w") as log:
        server = subprocess.Popen([str(rerun_binary()), "--port", str(port), "--save",
                                   str(received)], env=RERUN_ENV, stdin=subprocess.DEVNULL,
                                  stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        assert wait_until(lambda: _listening(port), 20), "the rerun server did not start"
        viz = start_service("services.viz", ["--viewer", f"rerun+http://127.0.0.1:{port}/proxy"],
                            env={"RERUN_TELEMETRY_ENABLED": "false"})
        assert wait_alive(zsession, NS, ["viz"]), viz.text()
        assert viz.wait_for_output("streaming to the viewer at", 5), viz.text()
        assert "saving to" not in viz.text()
        stack = Stack(zsession)
        stack.send(stack.keys.map, room_grid())
        play_run(stack, t0=0.0, duration_s=1.0, rtf=8.0, goal_id="live")
        stack.close()
        time.sleep(SETTLE_S)
        stop_viz(viz)
    finally:
        stop_group(server, signal.SIGINT, grace_s=10)  # the CLI finishes the file on Ctrl-C
    assert wait_until(lambda: not _group_alive(server.pid), 5), \
        "a process of the rerun server outlived it"
    ent = read_entities(received)
    assert {"/world/map", "/world/scan", "/world/truth", "/world/path"} <= set(ent)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("address", [None, "0.0.0.0"])
def test_serve_hosts_grpc_and_the_web_viewer(start_service, zsession, tmp_path, address):
    grpc_port, web_port = free_port(), free_port()
    conf = tmp_path / "viz.toml"
    conf.write_text(f"[viz]\ngrpc_port = {grpc_port}\nweb_port = {web_port}\n")
    extra = ["--serve-address", address] if address else []
    viz = start_service("services.viz", ["--serve", "--config", str(conf), *extra],
                        env={"RERUN_TELEMETRY_ENABLED": "false"})
    assert wait_alive(zsession, NS, ["viz"]), viz.text()
    assert viz.wait_for_output(f"http://127.0.0.1:{web_port}/", 5), viz.text()
    assert _listening(grpc_port)
    with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=10) as resp:
        assert resp.status == 200 and b"Rerun" in resp.read()
    # Bound to loopback unless told otherwise: the kernel's own table of listening sockets.
    want = "0.0.0.0" if address == "0.0.0.0" else "127.0.0.1"
    assert listen_addresses(grpc_port) == {want}, listen_addresses(grpc_port)
    assert listen_addresses(web_port) == {want}, listen_addresses(web_port)
    stop_viz(viz)
    assert wait_until(lambda: not listen_addresses(web_port), 5)  # the server went with viz


def listen_addresses(port: int) -> set[str]:
    """The IPv4 addresses a TCP socket listens on at `port` (from /proc/net/tcp)."""
    found = set()
    with open("/proc/net/tcp") as fh:
        next(fh)
        for line in fh:
            local, state = line.split()[1], line.split()[3]
            ip_hex, port_hex = local.split(":")
            if state == "0A" and int(port_hex, 16) == port:
                found.add(socket.inet_ntoa(bytes.fromhex(ip_hex)[::-1]))
    return found


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.mark.timeout(150)
def test_real_stack_navigation_recorded(tmp_path):
    """The whole stack through the launcher (default profile, viz included), one short goal."""
    from tests.support import Stack

    rrd = tmp_path / "stack.rrd"
    stack = Stack(profile="default", rtf=4.0, extra=["--record", str(rrd)])
    try:
        summary = stack.goal(-1.5, -0.5, goal_id="short", timeout_s=60)
        launcher_out = stack.launcher
    finally:
        stack.close()
    text = launcher_out.text()
    # How the goal ended is the other services' business (tests/integration/test_navigation*);
    # here it only has to have been planned and driven, and recorded.
    assert summary.planned_length_m and summary.driven_length_m > 0.1, (summary, text[-3000:])
    assert "recording closed" in text, (
        ("the launcher did not exit within 15 s of SIGTERM and was killed\n"
         if launcher_out.killed else "") + text[-3000:])
    verify = subprocess.run([*VERIFY, str(rrd)], capture_output=True, text=True,
                            env=RERUN_ENV, timeout=60)
    assert verify.returncode == 0, verify.stdout + verify.stderr
    printed = subprocess.run([RERUN, "rrd", "print", str(rrd)], capture_output=True, text=True,
                             env=RERUN_ENV, timeout=60).stdout
    for entity in ("/world/map", "/world/path", "/world/truth", "/world/estimate",
                   "/world/estimate_cov", "/world/scan", "/plots/loc_error/position_m",
                   "/world/map/costmap", "/world/zones/stop", "/world/zones/slow"):
        assert f" - {entity} - " in printed, f"{entity} missing from:\n{printed}"
    ent = read_entities(rrd)
    err = [v[0] for _, v in timed(ent["/plots/loc_error/position_m"], "Scalars:scalars")]
    assert err and max(err) < 0.5  # the EKF tracks the truth on a 0.5 m drive
    labels = [lab for _, row in timed(ent["/world/path"], "LineStrips3D:labels") for lab in row]
    assert "short" in labels
