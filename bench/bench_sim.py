"""Sim benchmark: the wheel PIDs' step response, and how fast the simulation runs, with lidar
and landmarks, on the house world, with the motor drive (the default) and the kinematic one.

    .venv/bin/python bench/bench_sim.py [--world house] [--seconds 6] [--skip-process]

0. Step response of the wheel PIDs on the whole motor model (services/sim/tuning.py): a twist
   step from rest (v = 0.2 m/s, w = 2.0 rad/s, and the limits), the firmware's acceleration
   ramp lifted so each wheel's set-point is a true step; rise time (10-90 %), overshoot, 2 %
   settling time and steady-state error (last 0.2 s of 1 s) of each wheel's true speed.
   Targets: rise < 0.1 s, overshoot < 10 %, steady-state error < 1 %.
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
from services.sim.tuning import step_response  # noqa: E402
from services.sim.worlds import load_map_world, load_world  # noqa: E402
from tests.support import SHARED_DATA, Recorder, Router, ServiceProcess, client, wait_alive  # noqa: E402,E501

TB3_MAP = SHARED_DATA / "maps" / "turtlebot3_world" / "map.yaml"


def core_rtf(world, caster: str, sim_seconds: float, drive: str = "motor"
             ) -> tuple[float, float]:
    """(achieved rtf, ms per scan) for the core stepping flat out with all sensors."""
    cfg = SimConfig(lidar=LidarConfig(caster=caster), drive=drive)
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
        if core.is_due(cfg.base_controller.state_rate_hz):
            core.wheel_readings()
        if core.is_due(cfg.robot.lidar.rate_hz):
            core.scan()
        if core.is_due(cfg.landmarks.rate_hz):
            core.observe_landmarks()
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(50):
        core.scan()
    return sim_seconds / wall, (time.perf_counter() - t0) / 50 * 1e3


MESSAGES_PER_SIM_S = 100 + 50 + 50 + 50 + 5 + 10
"""clock, truth, odom, wheels, scan, landmarks (collisions aside)."""


def process_rtf(world: str, rtf: float, wall_seconds: float, every_key: bool,
                drive: str = "motor") -> tuple[float, float, float | None]:
    """(achieved rtf, sim CPU fraction, fraction of the messages received) of the real process,
    observed by a subscriber on the clock only or on every key (as the viz would be)."""
    router = Router()
    session = client(router.endpoint)
    # raw recorders: they keep every sample and decode nothing
    everything = Recorder(session, "tb3/**") if every_key else None
    clock = Recorder(session, "tb3/clock")
    proc = ServiceProcess("services.sim", router.endpoint,
                          ["--world", world, "--rtf", str(rtf), "--drive", drive,
                           "--log-level", "warning"])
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

    print("0. wheel PID step response (true wheel speed; ramp lifted; per wheel left / right)")
    print(f"{'step':<22}{'set-point rad/s':>17}{'rise s':>14}{'overshoot':>14}{'settling s':>14}"
          f"{'ss error':>16}")
    met = True
    for v, w in ((0.2, 0.0), (0.0, 2.0), (0.22, 0.0), (0.0, 2.84)):
        r = step_response(v, w)
        ml, mr = r.metrics
        met &= all(x.rise_s < 0.1 and x.overshoot < 0.1 and x.steady_state_error < 0.01
                   for x in r.metrics)
        print(f"{f'v {v} m/s, w {w} rad/s':<22}{r.setpoints[0]:>8.2f} /{r.setpoints[1]:>6.2f}"
              f"{ml.rise_s:>8.3f} /{mr.rise_s:>5.3f}{ml.overshoot:>8.1%} /{mr.overshoot:>5.1%}"
              f"{ml.settling_s:>8.3f} /{mr.settling_s:>5.3f}"
              f"{ml.steady_state_error:>9.2%} /{mr.steady_state_error:>5.2%}")
    print(f"targets rise < 0.1 s, overshoot < 10 %, ss error < 1 %: {'MET' if met else 'NOT MET'}")

    print("\n1. core only (no Zenoh), 30 s of sim time, lidar + landmarks + odometry + wheels")
    print(f"{'world':<22}{'caster':<9}{'drive':<11}{'rtf':>9}{'ms/scan':>10}"
          f"{'rtf vs pymunk':>15}{'motor/kinematic':>17}")
    worlds = [(args.world, load_world(args.world))]
    if TB3_MAP.exists():
        worlds.append(("turtlebot3 SLAM map", load_map_world(TB3_MAP)))
    for label, world in worlds:
        results = {(c, d): core_rtf(world, c, 30.0, d) for c in ("pymunk", "numpy")
                   for d in ("kinematic", "motor")}
        for (caster, drive), (rtf, ms) in results.items():
            ratio = rtf / results[("pymunk", drive)][0]
            vs = rtf / results[(caster, "kinematic")][0]
            print(f"{label:<22}{caster:<9}{drive:<11}{rtf:>9.1f}{ms:>10.3f}{ratio:>15.2f}"
                  f"{vs:>17.2f}")

    if not args.skip_process:
        print(f"\n2. the real process over a router, world {args.world}")
        print(f"{'drive':<11}{'subscriber':<12}{'requested rtf':>14}{'achieved':>10}"
              f"{'achieved/requested':>20}{'sim CPU':>9}{'received':>10}")
        for drive in ("kinematic", "motor"):
            for every_key in (False, True):
                for rtf in (20.0, 1000.0):
                    achieved, cpu, got = process_rtf(args.world, rtf, args.seconds, every_key,
                                                     drive)
                    label = "every key" if every_key else "clock only"
                    got_s = f"{got:>10.1%}" if got is not None else f"{'-':>10}"
                    print(f"{drive:<11}{label:<12}{rtf:>14.0f}{achieved:>10.2f}"
                          f"{achieved / rtf:>20.3f}{cpu:>9.0%}{got_s}", flush=True)
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
