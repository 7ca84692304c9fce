"""The ROS 2 view's cost: added latency from a navstack key to its ROS key, and CPU at the
default rates, next to a raw Zenoh round trip measured in the same run.

    .venv/bin/python bench/bench_ros2.py [--round-trips 300] [--cpu-s 15]

Latency: this process plays the navstack side on a fresh router with only the ros2 service
running; it puts one message on ``tb3/<key>`` and waits for the ROS sample on the matching
rmw_zenoh key (router -> ros2 service: decode, convert, CDR, attachment -> router -> here),
wall clock, after 50 warm-up messages. The peer is a raw Zenoh echo process on the same router
(put -> subscriber -> put back, no decoding): the same two hops with nothing done between them,
so "added" = view round trip - raw round trip (medians). Round trips alternate between the view
and the raw echo, key by key, to share the machine's noise.

CPU: sim (rtf 1, every key at its ARCHITECTURE.md rate), localization and the ros2 service as
real processes; the ros2 service's user+system CPU time over ``--cpu-s`` wall seconds
(``/proc/<pid>/stat``), as % of one core, with and without ``--record-mcap``; localization's in
the same window for scale (it decodes odometry at 50 Hz and publishes the pose at 50 Hz).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.bench_codec import RAW_ECHO, round_trips  # noqa: E402
from common import messages as m  # noqa: E402
from services.ros2 import convert as c  # noqa: E402
from services.ros2 import topics as T  # noqa: E402
from services.ros2.layout import topic_key  # noqa: E402
from tests.support import Router, ServiceProcess, client, wait_alive  # noqa: E402

WARM_UP = 50


def _ranges() -> np.ndarray:
    return np.random.default_rng(0).uniform(0.12, 3.5, 360).astype(np.float32)


def _grid() -> np.ndarray:
    return np.zeros((128, 140), dtype=np.int8)  # turtlebot3_world's map size


CASES: list[tuple[str, T.Topic, Callable[[int], Any]]] = [
    ("odom", T.ODOM, lambda i: m.Odometry(stamp=i * 0.02, x=1.0, y=2.0, theta=0.5, v=0.1,
                                          w=0.2)),
    ("pose", T.POSE, lambda i: m.PoseWithCovariance(stamp=i * 0.02, x=1.0, y=2.0, theta=0.5,
                                                    cov=np.eye(3) * 0.01)),
    ("scan", T.SCAN, lambda i: m.LaserScan(stamp=i * 0.2, angle_min=0.0,
                                           angle_increment=np.pi / 180, range_min=0.12,
                                           range_max=3.5, ranges=_ranges())),
    ("cmd_vel", T.CMD_VEL, lambda i: m.Twist(stamp=i * 0.05, v=0.2, w=0.1)),
    ("map", T.MAP, lambda i: m.OccupancyGrid(stamp=float(i), resolution=0.05, origin_x=-3.5,
                                             origin_y=-3.2, width=140, height=128,
                                             data=_grid())),
]


def view_round_trips(session: Any, key_in: str, key_out: str, make: Callable[[int], Any],
                     count: int) -> list[float]:
    got = threading.Event()
    sub = session.declare_subscriber(key_out, lambda _s: got.set())
    pub = session.declare_publisher(key_in)
    times = []
    for i in range(count + WARM_UP):
        payload = m.encode(make(i))
        got.clear()
        t0 = time.perf_counter()
        pub.put(payload)
        if not got.wait(2.0):
            continue
        if i >= WARM_UP:
            times.append((time.perf_counter() - t0) * 1e6)
    sub.undeclare()
    pub.undeclare()
    return times


def latency(n: int) -> list[tuple[str, float, float, float, int]]:
    router = Router()
    ros2 = ServiceProcess("services.ros2", router.endpoint, ["--log-level", "warning"])
    raw = subprocess.Popen([sys.executable, "-c", RAW_ECHO, router.endpoint])
    session = client(router.endpoint)
    rows = []
    try:
        assert wait_alive(session, "tb3", ["ros2"], 30), ros2.text()
        assert wait_alive(session, "raw", ["echo"], 20)
        for name, topic, make in CASES:
            key_out = topic_key(0, "/" + topic.name, topic.ros_type, c.type_hash(topic.ros_type))
            view, rawrt = [], []
            for _ in range(2):
                view += view_round_trips(session, f"tb3/{name}", key_out, make, n // 2)
                payload = m.encode(make(0))
                rawrt += round_trips(session, "raw/echo_in", "raw/echo_out",
                                     lambda _i: payload, n // 2)
            v, r = statistics.median(view), statistics.median(rawrt)
            p90 = sorted(view)[int(0.9 * (len(view) - 1))]
            rows.append((f"{name} -> /{topic.name}", v, p90, r, len(view)))
    finally:
        session.close()
        raw.terminate()
        raw.wait(5)
        ros2.stop()
        router.close()
    return rows


def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def cpu(window_s: float, record: bool) -> tuple[float, float, dict[str, int]]:
    router = Router()
    procs = [ServiceProcess("services.sim", router.endpoint, ["--rtf", "1"]),
             ServiceProcess("services.localization", router.endpoint,
                            ["--initial-pose=-2.0,-0.5,0.0"])]
    mcap = Path(tempfile.mkdtemp()) / "bench.mcap"
    args = ["--record-mcap", str(mcap)] if record else []
    ros2 = ServiceProcess("services.ros2", router.endpoint, args)
    procs.append(ros2)
    session = client(router.endpoint)
    try:
        assert wait_alive(session, "tb3", ["sim", "localization", "ros2"], 60)
        time.sleep(2.0)
        r0, l0 = cpu_seconds(ros2.pid), cpu_seconds(procs[1].pid)
        t0 = time.monotonic()
        time.sleep(window_s)
        dt = time.monotonic() - t0
        r1, l1 = cpu_seconds(ros2.pid), cpu_seconds(procs[1].pid)
    finally:
        session.close()
        for p in reversed(procs):
            p.stop()
        router.close()
    counts: dict[str, int] = {}
    for line in ros2.text().splitlines():
        if "MCAP " in line and ": /clock" in line:
            for part in line.split(": ", 2)[-1].split(", "):
                topic, n = part.rsplit(" ", 1)
                counts[topic] = int(n)
    return 100 * (r1 - r0) / dt, 100 * (l1 - l0) / dt, counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--round-trips", type=int, default=300)
    ap.add_argument("--cpu-s", type=float, default=15.0)
    a = ap.parse_args()

    rows = latency(a.round_trips)
    print("Latency: navstack key -> ROS key through the ros2 service, vs a raw Zenoh echo "
          "(round trips, wall clock, us)")
    print(f"{'message':<22}{'view median':>12}{'view p90':>10}{'raw median':>12}"
          f"{'added':>9}{'ratio':>7}{'n':>6}")
    for name, v, p90, r, n in rows:
        print(f"{name:<22}{v:>12.0f}{p90:>10.0f}{r:>12.0f}{v - r:>9.0f}{v / r:>7.2f}{n:>6}")

    print(f"\nCPU at the default rates (sim rtf 1), % of one core over {a.cpu_s:.0f} s")
    print(f"{'configuration':<28}{'ros2':>8}{'localization':>14}")
    for record in (False, True):
        ros2_pct, loc_pct, counts = cpu(a.cpu_s, record)
        label = "ros2 + --record-mcap" if record else "ros2"
        print(f"{label:<28}{ros2_pct:>7.1f}%{loc_pct:>13.1f}%")
        if counts:
            print("  recorded: " + ", ".join(f"{t} {n}" for t, n in counts.items() if n))


if __name__ == "__main__":
    main()
