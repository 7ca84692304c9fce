"""The `[robot]` table is the one home of the robot's figures: a profile that changes the
footprint (or the wheels, or the lidar) changes what every service's config and core uses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common import messages as m
from common.config import ConfigError
from common.robot import LidarModel, RobotModel, load_robot, load_with_robot
from services.controller.node import SPEC as CONTROLLER
from services.controller.obstacles import forward_clearance
from services.localization.core import Localizer
from services.localization.node import SPEC as LOCALIZATION
from services.planner.core import Planner
from services.planner.node import SPEC as PLANNER
from services.sim.core import SimCore
from services.sim.node import SPEC as SIM
from services.viz.node import SPEC as VIZ
from services.viz.scene import Scene, open_recording
from tests.support import REPO
from tests.unit.test_sim_core import room

PROFILE = """
[robot]
footprint_radius_m = 0.2
wheel_separation_m = 0.3
max_linear_mps = 0.5

[robot.lidar]
beams = 90
range_max_m = 6.0

[sim]
world = "turtlebot3_world"

[viz]
save_path = "{rrd}"
"""


@pytest.fixture
def profile(tmp_path):
    p = tmp_path / "big.toml"
    p.write_text(PROFILE.format(rrd=tmp_path / "x.rrd"))
    return p


def test_defaults_are_the_turtlebot3_burger():
    r = RobotModel()
    assert (r.footprint_radius_m, r.wheel_separation_m, r.wheel_radius_m) == (0.105, 0.160, 0.033)
    assert (r.max_linear_mps, r.max_angular_radps) == (0.22, 2.84)
    assert (r.max_linear_accel_mps2, r.max_angular_accel_radps2) == (2.5, 3.2)
    assert r.lidar == LidarModel(360, 0.0, 0.12, 3.5, 5.0, 0.01)
    assert load_robot(None) == r
    for name in ("default", "headless", "mapping"):  # the shipped profiles say the same
        assert load_robot(REPO / "launch" / "profiles" / f"{name}.toml") == r


@pytest.mark.parametrize("table, key", [
    ("footprint_radius_m = 0.0", "robot.footprint_radius_m"),
    ("max_angular_radps = -1.0", "robot.max_angular_radps"),
    ("wheel_radius = 0.03", "robot: unknown key"),
    ("[robot.lidar]\nrange_max_m = 0.1", "robot.lidar.range_max_m"),
    ("[robot.lidar]\nbeams = 0", "robot.lidar.beams"),
])
def test_bad_values_name_their_key(tmp_path, table, key):
    p = tmp_path / "bad.toml"
    p.write_text(f"[robot]\n{table}\n")
    with pytest.raises(ConfigError) as err:
        load_robot(p)
    assert str(err.value).startswith(key)


def test_a_service_table_cannot_set_the_robot(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text("[planner.robot]\nfootprint_radius_m = 0.3\n")
    with pytest.raises(ConfigError, match=r"planner.robot: .*\[robot\] table"):
        load_with_robot(PLANNER.config_cls, "planner", p)


def test_another_footprint_changes_every_service(profile):
    configs = {spec.name: load_with_robot(spec.config_cls, spec.name, profile)
               for spec in (SIM, LOCALIZATION, PLANNER, CONTROLLER, VIZ)}
    robot = configs["sim"][1]
    assert robot.footprint_radius_m == 0.2 and robot.lidar.beams == 90
    for name, (cfg, r) in configs.items():
        assert r == robot and cfg.robot == robot, name

    # planner: inflation = footprint + margin, and the C-space grows with it
    planner_cfg = configs["planner"][0]
    assert planner_cfg.inflation_m == pytest.approx(0.2 + planner_cfg.safety_margin_m)
    data = np.zeros((41, 41), np.int8)
    data[20, 20] = 100
    grid = m.OccupancyGrid(stamp=0.0, resolution=0.05, origin_x=0.0, origin_y=0.0, width=41,
                           height=41, data=data)
    big = Planner(grid, planner_cfg).blocked.sum()
    small = Planner(grid, PLANNER.config_cls()).blocked.sum()
    assert big > small

    # controller: the disc that sweeps the corridor ahead is the profile's
    ctrl = configs["controller"][0]
    beside = np.array([[1.0, 0.15], [1.0, 0.16]])  # outside a 0.105 m disc, inside 0.2 m
    assert math.isinf(forward_clearance(beside, 1.0, CONTROLLER.config_cls()))
    assert forward_clearance(beside, 1.0, ctrl) < 1.0

    # sim: body radius, lidar beams and range
    sim_cfg = configs["sim"][0]
    core = SimCore(room(), sim_cfg)
    assert core.robot_shape.radius == pytest.approx(0.2)
    assert len(core.lidar.angles) == 90 and core.lidar.cfg.range_max_m == 6.0
    assert core.drive.robot.max_linear_mps == 0.5

    # localization: the motion model's wheel separation
    loc = Localizer(configs["localization"][0])
    assert loc.config.robot.wheel_separation_m == 0.3

    # viz: the footprint drawn
    viz_cfg = configs["viz"][0]
    rec, _ = open_recording(viz_cfg)
    try:
        outline = Scene(rec, viz_cfg).footprint_outline()
        assert np.hypot(outline[:, 0], outline[:, 1]).max() == pytest.approx(0.2, rel=1e-5)
    finally:
        rec.disconnect()
