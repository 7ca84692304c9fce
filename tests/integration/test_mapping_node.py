"""The mapping node over a real router: the real sim (house) provides clock and scans, the test
relays the sim's ground truth as `<ns>/pose` (so the map can be checked cell by cell), and the
mapping node must publish and serve a map that matches the world, grow it as the robot drives,
and survive bad input."""

from __future__ import annotations

import math
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from common import messages as m
from common.client import Client
from common.keys import Keys
from common.map_io import load_map_yaml
from launch.mapping_cli import get_map
from services.sim.worlds import load_world
from tests.support import Recorder, Router, ServiceProcess, wait_alive, wait_until
from services.mapping.quality import agreement

pytestmark = pytest.mark.integration

NS = "maptest"


def known_free_m2(grid: m.OccupancyGrid) -> float:
    return float(((grid.data >= 0) & (grid.data < 50)).sum()) * grid.resolution ** 2


@pytest.mark.timeout(90)
def test_mapping_node_builds_serves_and_grows_the_map(zsession: zenoh.Session, router: Router,
                                                      start_service, tmp_path: Path) -> None:
    keys = Keys(NS)
    truth_grid = load_world("house").occupancy_grid()
    relay_pub = zsession.declare_publisher(keys.pose)

    def relay(sample: zenoh.Sample) -> None:  # ground truth as the "EKF" pose
        t = m.decode(m.Pose2D, sample.payload.to_bytes())
        relay_pub.put(m.encode(m.PoseWithCovariance(stamp=t.stamp, x=t.x, y=t.y,
                                                    theta=t.theta, cov=np.eye(3) * 1e-4)))

    relay_sub = zsession.declare_subscriber(keys.truth, relay)
    maps = Recorder(zsession, keys.map, m.OccupancyGrid)
    corrections = Recorder(zsession, f"{NS}/mapping/correction", m.Pose2D)
    sim = start_service("services.sim", ["--world", "house", "--rtf", "3"], ns=NS)
    mapping = start_service("services.mapping", [], ns=NS)
    try:
        assert wait_alive(zsession, NS, ["sim", "mapping"]), sim.text() + mapping.text()
        # mapping's maps carry the stamp of their latest scan (> 0); the sim's static map 0
        first = maps.wait_for(lambda g: g.stamp > 0, 30)
        assert first is not None, mapping.text()[-3000:]
        wait_until(lambda: len([g for g in maps.messages if g.stamp > 0]) >= 3, 20)
        grid = [g for g in maps.messages if g.stamp > 0][-1]
        agree, observed = agreement(truth_grid, grid)
        assert observed * grid.resolution ** 2 > 5.0, f"only {observed} cells known"
        assert agree >= 0.95, f"{agree:.3f} of {observed} known cells agree with the world"
        # cells are world-aligned and unknown is -1
        assert grid.origin_x / grid.resolution == pytest.approx(
            round(grid.origin_x / grid.resolution))
        assert (grid.data == -1).any() and set(np.unique(grid.data)) <= {-1, 0, 100}

        # the queryable answers with the mapping service's map (the newest reply)
        served = get_map(Client(zsession, keys.ns), 3.0)
        assert served is not None and served.stamp > 0

        # `navstack map save` writes what the queryable serves, in map_server format
        saved = tmp_path / "node_map.yaml"
        cli = ServiceProcess("launch", None, ["map", "save", str(saved), "--ns", NS,
                                              "--connect", router.endpoint])
        try:
            assert cli.proc.wait(timeout=20) == 0, cli.text()
        finally:
            cli.stop()
        assert "saved" in cli.text()
        back = load_map_yaml(saved)
        assert back.resolution == served.resolution and back.origin_x == served.origin_x
        assert known_free_m2(back) > 5.0

        # corrections come for each scan and are small with a perfect pose
        assert corrections.wait_for(timeout_s=5) is not None
        worst = max(math.hypot(c.x, c.y) for c in corrections.messages)
        assert worst < 0.05, f"a correction of {worst:.3f} m with ground-truth poses"

        # bad input: garbage, a scan with unusable range limits; the node must carry on
        zsession.put(keys.scan, b"\x00garbage")
        zsession.put(keys.scan, msgpack.packb({
            "stamp": 1.0, "angle_min": 0.0, "angle_increment": 0.1, "range_min": 2.0,
            "range_max": 1.0, "ranges": {"dtype": "<f4", "shape": [10],
                                         "data": np.ones(10, np.float32).tobytes()}}))
        assert mapping.wait_for_output(f"{keys.scan}: dropped", 10), mapping.text()[-2000:]

        # drive forward: the map grows and its known area increases
        before = known_free_m2(grid)
        deadline = time.monotonic() + 8.0
        while time.monotonic() < deadline:
            zsession.put(keys.cmd_vel, m.encode(m.Twist(stamp=0.0, v=0.2, w=0.15)))
            time.sleep(0.05)
        zsession.put(keys.cmd_vel, m.encode(m.Twist(stamp=0.0, v=0.0, w=0.0)))
        maps.clear()
        later = maps.wait_for(lambda g: g.stamp > grid.stamp + 5.0, 20)
        assert later is not None
        assert known_free_m2(later) > before + 1.0, (before, known_free_m2(later))
        agree, observed = agreement(truth_grid, later)
        assert agree >= 0.95, f"after driving: {agree:.3f} of {observed} cells agree"
        assert mapping.alive(), mapping.text()[-2000:]
        assert "mapping.resolution_m" not in mapping.text()
    finally:
        relay_sub.undeclare()
        maps.close()
        corrections.close()


@pytest.mark.timeout(30)
def test_bad_mapping_config_is_an_error_at_start(tmp_path, start_service) -> None:
    profile = tmp_path / "bad.toml"
    profile.write_text("[mapping]\nresolution_m = -1.0\n")
    proc = start_service("services.mapping", ["--config", str(profile)], ns=NS)
    proc.proc.wait(timeout=20)
    assert proc.proc.returncode == 2
    assert "mapping.resolution_m" in proc.text()


@pytest.mark.timeout(60)
def test_cli_without_a_map_exits_1(router: Router, tmp_path: Path) -> None:
    """Nothing serves <ns>/map: `map save` and `explore` say so and exit 1, writing nothing."""
    saved = tmp_path / "none.yaml"
    procs = [ServiceProcess("launch", None, ["map", "save", str(saved), "--ns", NS,
                                             "--connect", router.endpoint, "--timeout", "1"]),
             ServiceProcess("launch", None, ["explore", "--ns", NS, "--connect",
                                             router.endpoint, "--ready-timeout", "2"])]
    try:
        codes = [p.proc.wait(timeout=40) for p in procs]
    finally:
        for p in procs:
            p.stop()
    assert codes == [1, 1], [p.text() for p in procs]
    assert "nothing answered on maptest/map" in procs[0].text()
    assert "nothing on maptest/pose and maptest/map" in procs[1].text()
    assert not saved.exists()
