"""Codec and runtime overhead, next to raw msgpack and raw Zenoh in the same run.

    .venv/bin/python bench/bench_codec.py [--n 20000] [--round-trips 2000]

1. Encode+decode of a 360-beam LaserScan: navstack's validated codec vs raw msgpack packing the
   same map (bytes for the array) and unpacking it into a numpy view. Target: ratio < 2.
2. A Pose2D round trip service-to-service through a router: the test-only `ticker` service echoes
   `<ns>/test/echo_in` to `<ns>/test/echo_out` through the navstack runtime (decode, validate,
   lock, encode), next to a raw Zenoh echo process doing only `put` of what it got.
   Target: ratio < 1.5 on the median.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import messages as m  # noqa: E402
from tests.support import Router, ServiceProcess, client, wait_alive  # noqa: E402

RAW_ECHO = r"""
import sys, time, zenoh, json
zenoh.init_log_from_env_or("error")
c = zenoh.Config()
c.insert_json5("mode", '"client"')
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
s = zenoh.open(c)
pub = s.declare_publisher("raw/echo_out")
sub = s.declare_subscriber("raw/echo_in", lambda smp: pub.put(smp.payload.to_bytes()))
tok = s.liveliness().declare_token("raw/alive/echo")
while True:
    time.sleep(1)
"""


def bench_codec(n: int) -> tuple[float, float]:
    ranges = np.random.default_rng(0).uniform(0.12, 3.5, 360).astype(np.float32)
    scan = m.LaserScan(stamp=1.0, angle_min=0.0, angle_increment=np.pi / 180, range_min=0.12,
                       range_max=3.5, ranges=ranges)

    def ours() -> None:
        m.decode(m.LaserScan, m.encode(scan))

    def raw() -> None:
        d = {"stamp": 1.0, "angle_min": 0.0, "angle_increment": np.pi / 180, "range_min": 0.12,
             "range_max": 3.5,
             "ranges": {"dtype": "<f4", "shape": [360], "data": ranges.tobytes()}}
        out = msgpack.unpackb(msgpack.packb(d, use_bin_type=True))
        np.frombuffer(out["ranges"]["data"], dtype="<f4")

    def per_call(fn) -> float:
        best = float("inf")
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(n // 5):
                fn()
            best = min(best, (time.perf_counter() - t0) / (n // 5))
        return best * 1e6

    return per_call(ours), per_call(raw)


def round_trips(session, key_in: str, key_out: str, payload_fn, count: int) -> list[float]:
    got = threading.Event()
    sub = session.declare_subscriber(key_out, lambda _s: got.set())
    pub = session.declare_publisher(key_in)
    times = []
    for i in range(count + 50):
        got.clear()
        t0 = time.perf_counter()
        pub.put(payload_fn(i))
        if not got.wait(2.0):
            continue
        if i >= 50:  # warm-up
            times.append((time.perf_counter() - t0) * 1e6)
    sub.undeclare()
    pub.undeclare()
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--round-trips", type=int, default=2000)
    a = ap.parse_args()

    ours_us, raw_us = bench_codec(a.n)
    print("LaserScan (360 beams) encode+decode, best of 5, per message")
    print(f"{'codec':<22}{'us':>10}")
    print(f"{'navstack (validated)':<22}{ours_us:>10.2f}")
    print(f"{'raw msgpack':<22}{raw_us:>10.2f}")
    print(f"ratio navstack/raw: {ours_us / raw_us:.2f}  (target < 2)\n")

    router = Router()
    session = client(router.endpoint)
    ticker = ServiceProcess("services.testing.ticker", router.endpoint, ns="bench",
                            args=["--log-level", "warning"])
    raw = subprocess.Popen([sys.executable, "-c", RAW_ECHO, router.endpoint])
    try:
        assert wait_alive(session, "bench", ["ticker"], 20), ticker.text()
        assert wait_alive(session, "raw", ["echo"], 20)
        pose = lambda i: m.encode(m.Pose2D(stamp=float(i), x=1.0, y=2.0, theta=0.5))  # noqa: E731
        rows = []
        for _ in range(2):  # interleave to share the machine's noise fairly
            rows.append(("raw zenoh", round_trips(session, "raw/echo_in", "raw/echo_out", pose,
                                                  a.round_trips // 2)))
            rows.append(("navstack runtime", round_trips(session, "bench/test/echo_in",
                                                         "bench/test/echo_out", pose,
                                                         a.round_trips // 2)))
        merged: dict[str, list[float]] = {}
        for name, t in rows:
            merged.setdefault(name, []).extend(t)
        print("Pose2D round trip client -> router -> echo service -> router -> client")
        print(f"{'echo':<20}{'n':>6}{'median us':>12}{'p99 us':>10}")
        med = {}
        for name, t in merged.items():
            t.sort()
            med[name] = statistics.median(t)
            print(f"{name:<20}{len(t):>6}{med[name]:>12.1f}{t[int(0.99 * (len(t) - 1))]:>10.1f}")
        print(f"ratio navstack/raw (median): {med['navstack runtime'] / med['raw zenoh']:.2f}"
              "  (target < 1.5)")
    finally:
        ticker.stop()
        raw.terminate()
        raw.wait(5)
        session.close()
        router.close()


if __name__ == "__main__":
    main()
