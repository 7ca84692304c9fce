"""Sim benchmark: how fast the simulation runs, with lidar and landmarks, on the house world.

    .venv/bin/python bench/bench_sim.py [--world house] [--seconds 6] [--skip-process]

1. The pure core (no Zenoh): physics at 200 Hz plus every sensor at its rate (lidar 5 Hz,
   landmarks 10 Hz, odometry 50 Hz) as fast as it can go, with each lidar caster side by side
   (numpy all-beams-at-once vs one pymunk query per beam), and the cost of one scan. Also on the
   turtlebot3_world SLAM map (213 boxes) when ../shared/data is there: the case the "auto"
   caster choice is for.
2. The real process, ``python -m services.sim --world house --rtf R``, over a router, watched
   by a subscriber on the clock only, then on every key (as the viz would be): requested 20
   (the target: sustain at least 20) and 1000 (flat out: the most it can do). The achieved
   factor is sim time (clock stamps) over wall time (their arrival); "received" is the share of
   the messages sent that the every-key subscriber got (Zenoh drops under congestion, and a
   slow subscriber slows the flat-out sim: its puts wait before they drop).

The figures depend on what else runs on the machine's 2 cores; the load average is printed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import msgpack

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.sim.config import LidarConfig, SimConfig  # noqa: E402
from services.sim.core import SimCore  # noqa: E402
from services.sim.worlds import load_map_world, load_world  # noqa: E402
from tests.support import SHARED_DATA, Recorder, Router, ServiceProcess, client, wait_alive  # noqa: E402,E501

TB3_MAP = SHARED_DATA / "maps" / "turtlebot3_world" / "map.yaml"


def core_rtf(world, caster: str, sim_seconds: float) -> tuple[float, float]:
    """(achieved rtf, ms per scan) for the core stepping flat out with all sensors."""
    cfg = SimConfig(lidar=LidarConfig(caster=caster))
    core = SimCore(world, cfg)
    steps = int(sim_seconds * cfg.physics_rate_hz)
    t0 = time.perf_counter()
    for k in range(steps):
        if k % 10 == 0:
            core.command(0.15, 0.4 if (k // 400) % 2 else -0.4)
        core.step()
        if core.is_due(cfg.truth_rate_hz):
            core.truth()
        if core.is_due(cfg.odom.rate_hz):
            core.odometry()
        if core.is_due(cfg.robot.lidar.rate_hz):
            core.scan()
        if core.is_due(cfg.landmarks.rate_hz):
            core.observe_landmarks()
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(50):
        core.scan()
    return sim_seconds / wall, (time.perf_counter() - t0) / 50 * 1e3


MESSAGES_PER_SIM_S = 100 + 50 + 50 + 5 + 10
"""clock, truth, odom, scan, landmarks (collisions aside)."""


def process_rtf(world: str, rtf: float, wall_seconds: float, every_key: bool
                ) -> tuple[float, float, float | None]:
    """(achieved rtf, sim CPU fraction, fraction of the messages received) of the real process,
    observed by a subscriber on the clock only or on every key (as the viz would be)."""
    router = Router()
    session = client(router.endpoint)
    # raw recorders: they keep every sample and decode nothing
    everything = Recorder(session, "tb3/**") if every_key else None
    clock = Recorder(session, "tb3/clock")
    proc = ServiceProcess("services.sim", router.endpoint,
                          ["--world", world, "--rtf", str(rtf), "--log-level", "warning"])
    try:
        if not wait_alive(session, "tb3", ["sim"], 30):
            raise RuntimeError(proc.text())
        clock.wait_for(timeout_s=10)
        time.sleep(1.0)
        first = clock.items[-1]
        n0 = len(everything.items) if everything else 0
        cpu0 = _cpu_s(proc.pid)
        time.sleep(wall_seconds)
        last = clock.items[-1]
        n1 = len(everything.items) if everything else 0
        cpu = (_cpu_s(proc.pid) - cpu0) / (last[0] - first[0])
        stamp = lambda item: msgpack.unpackb(item[1][1])["stamp"]  # noqa: E731
        sim_s = stamp(last) - stamp(first)
        received = (n1 - n0) / (sim_s * MESSAGES_PER_SIM_S) if everything else None
        return sim_s / (last[0] - first[0]), cpu, received
    finally:
        proc.stop()
        if everything:
            everything.close()
        clock.close()
        session.close()
        router.close()


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--world", default="house")
    ap.add_argument("--seconds", type=float, default=6.0, help="wall seconds per process run")
    ap.add_argument("--skip-process", action="store_true")
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores\n")

    print("1. core only (no Zenoh), 30 s of sim time, lidar + landmarks + odometry")
    print(f"{'world':<22}{'caster':<9}{'rtf':>9}{'ms/scan':>10}{'rtf vs pymunk':>15}")
    worlds = [(args.world, load_world(args.world))]
    if TB3_MAP.exists():
        worlds.append(("turtlebot3 SLAM map", load_map_world(TB3_MAP)))
    for label, world in worlds:
        results = {c: core_rtf(world, c, 30.0) for c in ("pymunk", "numpy")}
        for caster, (rtf, ms) in results.items():
            ratio = rtf / results["pymunk"][0]
            print(f"{label:<22}{caster:<9}{rtf:>9.1f}{ms:>10.3f}{ratio:>15.2f}")

    if not args.skip_process:
        print(f"\n2. the real process over a router, world {args.world}")
        print(f"{'subscriber':<12}{'requested rtf':>14}{'achieved':>10}{'achieved/requested':>20}"
              f"{'sim CPU':>9}{'received':>10}")
        for every_key in (False, True):
            for rtf in (20.0, 1000.0):
                achieved, cpu, got = process_rtf(args.world, rtf, args.seconds, every_key)
                label = "every key" if every_key else "clock only"
                got_s = f"{got:>10.1%}" if got is not None else f"{'-':>10}"
                print(f"{label:<12}{rtf:>14.0f}{achieved:>10.2f}{achieved / rtf:>20.3f}"
                      f"{cpu:>9.0%}{got_s}")
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
