"""The sim as a real process over a real Zenoh router: rates in sim time, the real-time factor,
latched maps for late joiners, driving, collisions, CLI overrides and bad input."""

from __future__ import annotations

import math
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

from common import messages as m
from common.client import Client
from common.grid import make_grid
from common.keys import Keys
from common.map_io import save_map_yaml
from services.sim.worlds import load_map_world, load_world
from tests.support import Recorder, wait_alive

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]
KEYS = Keys("tb3")
RATES_HZ = {KEYS.clock: 100.0, KEYS.truth: 50.0, KEYS.odom: 50.0, KEYS.scan: 5.0,
            KEYS.landmarks: 10.0, KEYS.wheels: 50.0}
TYPES = {KEYS.clock: m.Clock, KEYS.truth: m.Pose2D, KEYS.odom: m.Odometry,
         KEYS.scan: m.LaserScan, KEYS.landmarks: m.LandmarkObservations,
         KEYS.map: m.OccupancyGrid, KEYS.landmark_map: m.LandmarkMap,
         KEYS.collision: m.Collision, KEYS.wheels: m.WheelState}


def _start(start_service, zsession, *args: str):
    proc = start_service("services.sim", list(args))
    assert wait_alive(zsession, "tb3", ["sim"]), proc.text()
    return proc


def _get(zsession, key: str, msg_type: type):
    return Client(zsession, "tb3").get(key, msg_type, timeout_s=5.0)


def achieved_rtf(arrivals: list[tuple[float, float]], rtf: float) -> float:
    """Sim seconds per wall second between the clock messages that arrived with the least
    delay in the first and in the last third of `arrivals` ((wall arrival, stamp) pairs).
    A message arrives some delay after the sim sent it, never before; with the sim at `rtf`
    the least-delayed message has the smallest ``arrival - stamp / rtf``. The first and the
    last messages alone measure this process's own lag under load too: on a loaded 2-core
    machine (load 14) a late last arrival read 3.42x of a sim that logged no shortfall."""
    third = max(1, len(arrivals) // 3)
    a = min(arrivals[:third], key=lambda p: p[0] - p[1] / rtf)
    b = min(arrivals[-third:], key=lambda p: p[0] - p[1] / rtf)
    return (b[1] - a[1]) / (b[0] - a[0])


def test_every_key_at_its_rate_in_sim_time_and_rtf_4(zsession, start_service) -> None:
    recs = {key: Recorder(zsession, key, t) for key, t in TYPES.items()}
    proc = _start(start_service, zsession, "--world", "house", "--rtf", "4")
    clock = recs[KEYS.clock]
    assert clock.wait_for(timeout_s=15) is not None, proc.text()
    time.sleep(4.0)
    # latched maps: published once at start to the subscribers already there
    assert len(recs[KEYS.map].messages) == 1
    assert len(recs[KEYS.landmark_map].messages) == 1
    assert not any(r.errors for r in recs.values())

    items = list(clock.items)
    t0, t1 = items[5][1].stamp, items[-1][1].stamp
    assert t1 - t0 > 8.0
    for key, rate in RATES_HZ.items():
        stamps = np.array([msg.stamp for msg in recs[key].messages])
        assert np.all(np.diff(stamps) > 0), f"{key}: stamps not increasing"
        window = stamps[(stamps > t0) & (stamps <= t1)]
        measured = len(window) / (t1 - t0)
        assert measured == pytest.approx(rate, rel=0.05), f"{key}: {measured:.2f} Hz"
    # sim time advances 4x wall time (clock stamps against their arrival times), never faster;
    # slower only on a machine that cannot keep up, and then the sim says so (a loaded 2-core
    # machine at load 40 gave 2.9x, with or without the bounded catch-up)
    achieved = achieved_rtf([(w, msg.stamp) for w, msg in items[5:]], 4.0)
    assert achieved <= 4.0 * 1.10, achieved
    # the sim logs its shortfall once per lag_log_period_s (5 s of wall time), and the window
    # above is about 4 s: give it a period to say so (3.58x at load 12, the line not yet out)
    assert achieved >= 4.0 * 0.90 or proc.wait_for_output("falling behind", 6.0), (
        achieved, proc.text())

    scan = recs[KEYS.scan].latest()
    assert (scan.angle_min, scan.range_min, scan.range_max) == (0.0, 0.12, 3.5)
    assert scan.ranges.shape == (360,)
    assert scan.angle_increment == pytest.approx(2 * math.pi / 360)
    obs = recs[KEYS.landmarks].latest().observations
    assert len(obs) >= 2  # from the spawn in the living room
    odom = recs[KEYS.odom].latest()
    assert (odom.x, odom.y, odom.theta) == (0.0, 0.0, 0.0)  # the robot has not moved
    truth = recs[KEYS.truth].latest()
    assert (truth.x, truth.y, truth.theta) == pytest.approx((-4.0, -3.0, 0.0))
    wheels = recs[KEYS.wheels].latest()
    assert (wheels.left.setpoint, wheels.left.measured, wheels.right.effort) == (0.0, 0.0, 0.0)


def test_a_late_subscriber_gets_the_maps_with_get(zsession, start_service) -> None:
    _start(start_service, zsession, "--world", "paper", "--rtf", "4")
    assert Recorder(zsession, KEYS.clock, m.Clock).wait_for(timeout_s=15) is not None
    grid = _get(zsession, KEYS.map, m.OccupancyGrid)
    assert grid is not None
    expect = load_world("paper").occupancy_grid()
    assert (grid.width, grid.height, grid.resolution) == (100, 100, 0.1)
    assert np.array_equal(grid.data, expect.data)
    lmap = _get(zsession, KEYS.landmark_map, m.LandmarkMap)
    assert [(lm.id, lm.x, lm.y) for lm in lmap.landmarks] == [
        (lm.id, lm.x, lm.y) for lm in load_world("paper").landmarks]


def test_cmd_vel_drives_the_robot_and_bad_input_is_dropped(zsession, start_service) -> None:
    truth = Recorder(zsession, KEYS.truth, m.Pose2D)
    odom = Recorder(zsession, KEYS.odom, m.Odometry)
    wheels = Recorder(zsession, KEYS.wheels, m.WheelState)
    proc = _start(start_service, zsession, "--world", "turtlebot3_world", "--rtf", "2")
    assert truth.wait_for(timeout_s=15) is not None
    pub = zsession.declare_publisher(KEYS.cmd_vel)
    pub.put(b"\xc1 not msgpack")
    pub.put(msgpack.packb({"stamp": 0.0, "v": float("nan"), "w": 0.0}))
    assert proc.wait_for_output("tb3/cmd_vel: dropped message", timeout_s=10), proc.text()
    start = truth.latest()
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:  # 50 Hz of wall time, 25 Hz of commands in sim time:
        pub.put(m.encode(m.Twist(stamp=0.0, v=0.2, w=0.0)))  # a 0.1 s stall of this loop is
        time.sleep(0.02)  # still within the sim's 0.3 s cmd_timeout_s
    moving = truth.latest()
    assert moving.x - start.x > 0.4  # about 4 s of sim time at 0.2 m/s, minus ramps
    assert abs(moving.y - start.y) < 0.01
    o = odom.latest()
    assert o.x == pytest.approx(moving.x - start.x, abs=0.05)
    assert o.v == pytest.approx(0.2, abs=0.03)
    w = wheels.latest()  # the motor drive's PIDs hold both wheels on 0.2 m/s / 0.033 m
    for side in (w.left, w.right):
        assert side.setpoint == pytest.approx(0.2 / 0.033)
        assert side.measured == pytest.approx(side.setpoint, rel=0.03)
        assert 0.0 < side.effort < 1.0
    # no more commands: the watchdog stops the robot within 0.5 s of sim time (+ braking)
    time.sleep(1.0)
    a = truth.latest()
    time.sleep(0.5)
    b = truth.latest()
    assert b.stamp > a.stamp and abs(b.x - a.x) < 1e-6
    assert proc.alive()


def test_collision_on_contact_with_spawn_override(zsession, start_service) -> None:
    collisions = Recorder(zsession, KEYS.collision, m.Collision)
    truth = Recorder(zsession, KEYS.truth, m.Pose2D)
    # facing the house's west wall (inner face x = -4.925) from 0.4 m away
    _start(start_service, zsession, "--world", "house", "--rtf", "4",
           "--spawn", f"-4.5,-3.0,{math.pi}")
    first = truth.wait_for(timeout_s=15)
    assert (first.x, first.y) == pytest.approx((-4.5, -3.0))
    pub = zsession.declare_publisher(KEYS.cmd_vel)
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        pub.put(m.encode(m.Twist(stamp=0.0, v=0.22, w=0.0)))
        time.sleep(0.05)
    assert len(collisions.messages) == 1
    hit = collisions.messages[0]
    assert hit.x == pytest.approx(-4.925 + 0.105, abs=0.01)
    assert truth.latest().x >= -4.925 + 0.105 - 0.005


def test_a_map_alone_from_the_command_line(zsession, start_service, tmp_path: Path) -> None:
    data = np.zeros((40, 60), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    yaml = tmp_path / "box.yaml"
    save_map_yaml(make_grid(data, 0.05, -1.5, -1.0), yaml)
    truth = Recorder(zsession, KEYS.truth, m.Pose2D)
    # the profile-style world is overridden by --map
    _start(start_service, zsession, "--world", "house", "--map", str(yaml), "--rtf", "4")
    first = truth.wait_for(timeout_s=15)
    spawn = load_map_world(yaml).spawn
    assert (first.x, first.y, first.theta) == pytest.approx(spawn)
    grid = _get(zsession, KEYS.map, m.OccupancyGrid)
    assert np.array_equal(grid.data, data)


def test_a_bad_world_fails_at_start_with_a_message(start_service) -> None:
    proc = start_service("services.sim", ["--world", "atlantis"])
    proc.proc.wait(timeout=30)
    assert proc.proc.returncode != 0
    assert "no such world" in proc.text()
    bad = start_service("services.sim", ["--rtf", "-1"])
    bad.proc.wait(timeout=30)
    assert bad.proc.returncode == 2
    assert "sim.rtf" in bad.text()
    walled = start_service("services.sim", ["--world", "house", "--spawn", "-4.95,0,0"])
    walled.proc.wait(timeout=30)
    assert walled.proc.returncode != 0
    assert "inside an obstacle" in walled.text()


def test_publish_map_false_leaves_the_map_key_to_a_mapping_service(zsession, start_service,
                                                                   tmp_path: Path) -> None:
    profile = tmp_path / "p.toml"
    profile.write_text('[sim]\nworld = "paper"\nrtf = 4.0\npublish_map = false\n')
    maps = Recorder(zsession, KEYS.map, m.OccupancyGrid)
    _start(start_service, zsession, "--config", str(profile))
    assert Recorder(zsession, KEYS.clock, m.Clock).wait_for(timeout_s=15) is not None
    assert _get(zsession, KEYS.landmark_map, m.LandmarkMap) is not None
    assert _get(zsession, KEYS.map, m.OccupancyGrid) is None
    assert maps.messages == []


def test_it_logs_the_achieved_factor_when_it_falls_behind(zsession, start_service,
                                                          tmp_path: Path) -> None:
    profile = tmp_path / "p.toml"
    profile.write_text('[sim]\nworld = "house"\nlag_log_period_s = 1.0\n')
    proc = _start(start_service, zsession, "--config", str(profile), "--rtf", "1000")
    assert proc.wait_for_output("falling behind: achieved real-time factor", 15), proc.text()
    line = next(x for x in proc.output if "falling behind" in x)
    achieved = float(line.split("real-time factor ")[1].split()[0])
    assert 1.0 < achieved < 1000.0


def _late_driver_lags(zsession, start_service, tmp_path: Path, lockstep_s: float
                      ) -> tuple[list[float], str]:
    """The sim at rtf 20 driven by a late driver: 10 commands a wall second, each stamped with
    the newest clock seen (a controller whose clock lags by up to 0.1 s of wall time, 2 s of
    sim time). Returns, for each clock message, how much sim time it had run past the newest
    command sent before it arrived (at most the sim's own view of the lag: a command in flight
    is not there yet), and the sim's log."""
    cfg = tmp_path / f"lockstep_{lockstep_s}.toml"
    cfg.write_text(f"[sim]\nmax_command_lag_s = {lockstep_s}\n")
    clock = Recorder(zsession, KEYS.clock, m.Clock)
    proc = _start(start_service, zsession, "--world", "house", "--rtf", "20",
                  "--drive", "kinematic", "--config", str(cfg))
    assert clock.wait_for(timeout_s=15) is not None, proc.text()
    pub = zsession.declare_publisher(KEYS.cmd_vel)
    sent: list[tuple[float, float]] = []   # (wall time sent, stamp)
    deadline = time.monotonic() + 7.0
    while time.monotonic() < deadline:
        stamp = clock.latest().stamp
        pub.put(m.encode(m.Twist(stamp=stamp, v=0.0, w=0.5)))
        sent.append((time.monotonic(), stamp))
        time.sleep(0.1)
    pub.put(m.encode(m.Twist(stamp=clock.latest().stamp, v=0.0, w=0.0)))
    lags = []
    for wall, msg in clock.items:
        before = [s for w, s in sent if w < wall]
        if before and wall > sent[5][0]:
            lags.append(msg.stamp - before[-1])
    return lags, proc.text()


def test_the_sim_waits_for_a_late_driver_lockstep(zsession, start_service, tmp_path) -> None:
    """max_command_lag_s (0.25 s): a robot commanded to move is not stepped more than that
    past the newest command's stamp (waiting up to 0.25 s of wall time for the next one), and
    the sim says it waited. Without it the sim keeps its rtf (20) and runs up to 2 s of sim
    time past this driver (median 0.37-0.66 s at load 10-17, 0.9 s at rtf 20)."""
    lags, text = _late_driver_lags(zsession, start_service, tmp_path, 0.25)
    p90 = float(np.percentile(lags, 90))
    assert p90 <= 0.25 + 0.1, (p90, text)
    assert "for a late tb3/cmd_vel" in text, text
    print(f"lockstep 0.25 s: sim time past the driver's newest stamp, median "
          f"{np.median(lags):.3f} s, p90 {p90:.3f} s")
