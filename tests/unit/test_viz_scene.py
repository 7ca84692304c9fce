"""Scene -> a real .rrd file, read back with rerun's own reader; and VizConfig / CLI mapping.

No Zenoh here: the scene is fed decoded messages directly, as the node's logging thread does.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from common import messages as m
from common.config import ConfigError, load_service_config
from common.runtime import build_parser
from services.viz.node import SPEC
from services.viz.config import LOGGABLE_KEYS, VizConfig
from services.viz.scene import Scene, open_recording
from tests.integration.test_viz import (ROOM_HALF_M, column, read_entities, room_grid,
                                        room_ranges, sim_times_s, timed)

# viz writes its .rrd without a footer (services/viz/scene.py): rerun warns when reading one
pytestmark = pytest.mark.filterwarnings("ignore:RRD file has no footer")


def make_scene(tmp_path, **cfg):
    config = VizConfig(save_path=str(tmp_path / "s.rrd"), **cfg)
    rec, sinks = open_recording(config)
    assert sinks == [f"saving to {tmp_path / 's.rrd'}"]
    return Scene(rec, config)


def close(scene: Scene):
    scene.flush_waiting()
    scene.flush()
    scene.rec.flush(timeout_sec=5.0)
    scene.rec.disconnect()
    return read_entities(scene.config.save_path)


def scan_at(stamp, x, y, th):
    return m.LaserScan(stamp=stamp, angle_min=0.0, angle_increment=2 * math.pi / 360,
                       range_min=0.12, range_max=3.5, ranges=room_ranges(x, y, th))


def scan_points(ent):
    return np.array([p for b in column(ent["/world/scan"], "Points3D:positions") for p in b])


def wall_gap(pts):
    return np.minimum(np.abs(np.abs(pts[:, 0]) - ROOM_HALF_M),
                      np.abs(np.abs(pts[:, 1]) - ROOM_HALF_M))


def test_scan_placed_with_the_truth_lies_on_the_walls(tmp_path):
    sc = make_scene(tmp_path, scan_pose="truth")
    sc.on_truth(m.Pose2D(stamp=1.0, x=0.4, y=-0.7, theta=0.8), 1.0)
    sc.on_scan(scan_at(1.0, 0.4, -0.7, 0.8), 1.0)
    ent = close(sc)
    pts = scan_points(ent)
    assert len(pts) > 300
    assert wall_gap(pts).max() < 1e-4
    assert sim_times_s(ent["/world/scan"]) == [pytest.approx(1.0)]


def test_scan_placed_with_the_estimate_shows_the_estimate_error(tmp_path):
    sc = make_scene(tmp_path)  # default: estimate, as RViz would through the EKF's transform
    cov = np.diag([1e-4, 1e-4, 1e-5])
    sc.on_truth(m.Pose2D(stamp=1.0, x=0.0, y=0.0, theta=0.0), 1.0)
    sc.on_pose(m.PoseWithCovariance(stamp=1.0, x=0.1, y=0.0, theta=0.0, cov=cov), 1.0)
    sc.on_scan(scan_at(1.0, 0.0, 0.0, 0.0), 1.0)
    pts = scan_points(close(sc))
    # Every return shifted 0.1 m along +x: the walls appear at x = 2.1 and x = -1.9.
    assert wall_gap(pts - [0.1, 0.0, 0.0]).max() < 1e-4
    assert wall_gap(pts).max() > 0.09


def test_a_scan_waits_for_the_pose_of_its_own_stamp(tmp_path):
    sc = make_scene(tmp_path, scan_pose="truth")
    sc.on_truth(m.Pose2D(stamp=0.98, x=-1.0, y=0.0, theta=0.0), 0.98)
    sc.on_scan(scan_at(1.0, 0.0, 0.0, 0.0), 1.0)  # its pose is still on the way
    sc.on_truth(m.Pose2D(stamp=1.0, x=0.0, y=0.0, theta=0.0), 1.0)
    pts = scan_points(close(sc))
    assert wall_gap(pts).max() < 1e-4  # placed at (0, 0), not at the older (-1, 0)


def test_map_is_a_grid_map_at_its_origin_with_rows_flipped_to_a_raster(tmp_path):
    sc = make_scene(tmp_path)
    grid = room_grid()
    sc.on_map(grid, 0.0)
    gm = close(sc)["/world/map"]
    (fmt,) = column(gm, "GridMap:format")[0]
    assert (fmt["width"], fmt["height"]) == (grid.width, grid.height)
    data = np.array(column(gm, "GridMap:data")[0][0], dtype=np.uint8).reshape(grid.height,
                                                                              grid.width)
    assert (data == np.flipud(grid.data).view(np.uint8)).all()
    assert column(gm, "GridMap:translation")[0][0] == pytest.approx([-ROOM_HALF_M,
                                                                    -ROOM_HALF_M, 0.0])


def test_wheels_are_set_point_measured_and_effort_series_per_wheel(tmp_path):
    sc = make_scene(tmp_path, pose_period_s=0.0)
    for i in range(20):
        t = i * 0.02
        sc.on_wheels(m.WheelState(stamp=t, left=m.WheelSample(4.0, 3.9 + i * 0.005, 0.4),
                                  right=m.WheelSample(-4.0, -3.9, -0.45)), t)
    ent = close(sc)
    assert [v[0] for _, v in timed(ent["/plots/wheels/left/setpoint"], "Scalars:scalars")] == [
        4.0] * 20
    measured = [v[0] for _, v in timed(ent["/plots/wheels/left/measured"], "Scalars:scalars")]
    assert measured == pytest.approx([3.9 + i * 0.005 for i in range(20)])
    assert [v[0] for _, v in timed(ent["/plots/wheels/right/effort"], "Scalars:scalars")] == [
        pytest.approx(-0.45)] * 20
    assert sim_times_s(ent["/plots/wheels/right/measured"]) == pytest.approx(
        [i * 0.02 for i in range(20)], abs=1e-6)


@pytest.mark.parametrize("flush_every", [10, 1000], ids=["row-by-row", "as-columns"])
def test_localization_error_and_speeds_are_time_series_on_sim_time(tmp_path, flush_every):
    sc = make_scene(tmp_path, pose_period_s=0.0)
    cov = np.eye(3) * 1e-4
    for i in range(50):
        t = i * 0.02
        sc.on_pose(m.PoseWithCovariance(stamp=t, x=t + 0.03, y=0.04, theta=0.0, cov=cov), t)
        sc.on_truth(m.Pose2D(stamp=t, x=t, y=0.0, theta=2.0 * t), t)
        if i % 5 == 0:
            sc.on_cmd_vel(m.Twist(stamp=t, v=0.2, w=-0.1), t)
        if i % flush_every == flush_every - 1:
            sc.flush()  # as the node does after each batch (50 rows at once: send_columns)
    ent = close(sc)
    err = column(ent["/plots/loc_error/position_m"], "Scalars:scalars")
    assert [e[0] for e in err] == pytest.approx([0.05] * 50)
    assert sim_times_s(ent["/plots/loc_error/position_m"]) == pytest.approx(
        [i * 0.02 for i in range(50)], abs=1e-6)
    assert [v[0] for _, v in timed(ent["/plots/w/cmd"], "Scalars:scalars")] == [-0.1] * 10
    tr = sim_times_s(ent["/world/truth"])
    assert len(tr) == 50 and tr[-1] == pytest.approx(0.98)
    (t_last, (quat,)) = timed(ent["/world/truth"], "Transform3D:quaternion")[-1]
    (_, (trans,)) = timed(ent["/world/truth"], "Transform3D:translation")[-1]
    assert quat == pytest.approx([0.0, 0.0, math.sin(0.98), math.cos(0.98)], abs=1e-6)
    assert trans[:2] == pytest.approx([0.98, 0.0], abs=1e-6)
    ellipses = column(ent["/world/estimate_cov"], "LineStrips3D:strips")
    assert len([e for e in ellipses if e]) == 50


def test_status_log_keeps_changes_only_and_goal_uses_the_given_time(tmp_path):
    sc = make_scene(tmp_path)
    sc.on_goal(m.Goal(x=1.0, y=2.0, id="g7"), 3.4)
    for i in range(5):
        sc.on_nav_status(m.NavStatus(stamp=3.5 + i * 0.5, goal_id="g7", state=m.NavState.FOLLOWING,
                                     distance_remaining=2.0 - i * 0.1), 0.0)
    sc.on_nav_status(m.NavStatus(stamp=6.0, goal_id="g7",
                                 state=m.NavState.FAILED, reason="stuck"), 0.0)
    ent = close(sc)
    texts = [t for _, row in timed(ent["/log/nav"], "TextLog:text") for t in row]
    assert texts == ["goal g7 at (1.00, 2.00), any heading", "g7 following", "g7 failed: stuck"]
    assert sim_times_s(ent["/world/goal"]) == [pytest.approx(3.4)]
    assert len(column(ent["/plots/nav/distance_m"], "Scalars:scalars")) == 6


def test_default_config_is_valid_and_logs_every_contract_key():
    cfg = VizConfig()
    assert set(cfg.keys) == set(LOGGABLE_KEYS) and not cfg.has_sink


@pytest.mark.parametrize("field, value, key", [
    ("max_queue_len", 3, "viz.max_queue_len"),
    ("pose_period_s", -0.1, "viz.pose_period_s"),
    ("scan_pose", "odom", "viz.scan_pose"),
    ("keys", ("scan", "lidar"), "viz.keys"),
    ("grpc_port", 0, "viz.grpc_port"),
    ("batch_period_s", 5.0, "viz.batch_period_s"),
    ("serve_address", "localhost", "viz.serve_address"),
])
def test_bad_config_names_the_key(field, value, key):
    with pytest.raises(ConfigError, match=key):
        VizConfig(**{field: value})


def test_profile_table_and_cli_flags_map_onto_the_config(tmp_path):
    profile = tmp_path / "p.toml"
    profile.write_text('[viz]\nkeys = ["map", "scan"]\ntrail_max_points = 100\n')
    args = build_parser(SPEC).parse_args(["--config", str(profile), "--save", "x.rrd",
                                          "--viewer"])
    cfg = load_service_config(VizConfig, "viz", args.config, SPEC.overrides(args))
    assert cfg.keys == ("map", "scan") and cfg.trail_max_points == 100
    assert cfg.save_path == "x.rrd"
    assert cfg.viewer_url == "rerun+http://127.0.0.1:9876/proxy"
    assert cfg.serve is False and cfg.serve_address == "127.0.0.1"  # loopback by default
    args = build_parser(SPEC).parse_args(["--serve", "--serve-address", "0.0.0.0"])
    cfg = load_service_config(VizConfig, "viz", None, SPEC.overrides(args))
    assert cfg.serve and cfg.serve_address == "0.0.0.0"
    profile.write_text("[viz]\nqueue = 5\n")
    with pytest.raises(ConfigError, match="unknown key"):
        load_service_config(VizConfig, "viz", str(profile))
