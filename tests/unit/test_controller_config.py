"""The controller's configuration: defaults, validation with the key's name, TOML loading."""

from __future__ import annotations

import math

import pytest

from common.config import ConfigError, load_config, load_service_config
from common.robot import RobotModel, load_with_robot
from services.controller.config import ControllerConfig
from services.controller.rpp import RppConfig


def test_defaults_are_the_turtlebot3_burger():
    c = ControllerConfig()
    r = c.robot
    assert (r.max_linear_mps, r.max_angular_radps) == (0.22, 2.84)
    assert (r.max_linear_accel_mps2, r.max_angular_accel_radps2) == (2.5, 3.2)
    assert r.footprint_radius_m == 0.105 and c.stop_margin_m == 0.05
    assert c.params == RppConfig() and c.tables == {"rpp": RppConfig()}
    assert c.params.rotate_to_heading_threshold_rad == pytest.approx(math.radians(45))
    assert (c.goal_tolerance_m, c.yaw_tolerance_rad) == (0.10, 0.10)
    assert c.pose_timeout_s == 0.25 and c.rate_hz == 20.0 and c.period_s == 0.05
    assert c.algorithm == "rpp" and c.state_rate_hz == 10.0
    assert (c.progress_distance_m, c.progress_timeout_s) == (0.2, 10.0)
    assert c.params.lookahead_m == 0.3


@pytest.mark.parametrize("table,key", [
    ({"rpp": {"min_turning_radius_m": -0.1}}, "controller.rpp.min_turning_radius_m"),
    ({"rate_hz": 0.0}, "controller.rate_hz"),
    ({"rpp": {"min_lookahead_m": 0.5}}, "controller.rpp.min_lookahead_m"),
    ({"rpp": {"lookahead_m": 1.0}}, "controller.rpp.lookahead_m"),
    ({"rpp": {"rotate_to_heading_threshold_rad": 4.0}},
     "controller.rpp.rotate_to_heading_threshold_rad"),
    ({"rpp": {"rotate_to_heading_exit_rad": 1.0}}, "controller.rpp.rotate_to_heading_exit_rad"),
    ({"rpp": {"lookahead_m": "far"}}, "controller.rpp.lookahead_m: expected a number"),
    ({"rpp": {"goal_tolerance_m": 0.1}}, "controller.rpp: unknown key(s) goal_tolerance_m"),
    ({"rpp": 0.3}, "controller.rpp: expected a table"),
    # RPP's keys moved from [controller] to [controller.rpp] (issue 12): refused, saying where.
    ({"lookahead_m": 0.3}, "controller.lookahead_m: a parameter of the controller algorithm "
                           "'rpp': set it under [controller.rpp]"),
    ({"tables": {}}, "controller.tables: not a key"),
    ({"projection_window_m": 0.0}, "controller.projection_window_m"),
    ({"goal_stop_distance_m": 0.2}, "controller.goal_stop_distance_m"),
    ({"yaw_stop_tolerance_rad": 0.2}, "controller.yaw_stop_tolerance_rad"),
    ({"pose_timeout_s": 40.0}, "controller.pose_timeout_s"),
    ({"rpp": {"min_approach_speed_mps": 0.3}}, "controller.rpp.min_approach_speed_mps: must be "
                                               "<= robot.max_linear_mps"),
    ({"obstacle_min_returns": 0}, "controller.obstacle_min_returns"),
    ({"scan_median_window": 2}, "controller.scan_median_window"),
    ({"rpp": {"approach_profile": "cubic"}}, "controller.rpp.approach_profile"),
    ({"stop_margin_m": float("nan")}, "controller.stop_margin_m"),
    ({"max_speed": 0.2}, "controller"),  # unknown key
    ({"goal_tolerance_m": "near"}, "controller.goal_tolerance_m"),
    ({"robot": {"footprint_radius_m": 0.2}}, "controller.robot"),  # lives in [robot]
    ({"algorithm": "dwa"}, "controller.algorithm"),
    ({"state_rate_hz": 0.0}, "controller.state_rate_hz"),
    ({"spin_speed_rps": 3.0}, "controller.spin_speed_rps"),
    ({"backup_speed_mps": 0.5}, "controller.backup_speed_mps"),
    ({"behavior_time_margin_s": -1.0}, "controller.behavior_time_margin_s"),
    ({"blocked_timeout_s": 5.0}, "controller"),  # gone: the navigator decides when to give up
])
def test_bad_values_are_errors_naming_the_key(table, key):
    with pytest.raises(ConfigError) as err:
        load_config(ControllerConfig, table, "controller", {"robot": RobotModel()})
    assert str(err.value).startswith(key)


def test_loads_the_controller_table_of_a_profile(tmp_path):
    profile = tmp_path / "p.toml"
    profile.write_text("[controller]\ngoal_tolerance_m = 0.15\nobstacle_min_returns = 3\n"
                       "[planner]\nsomething = 1\n[robot]\nmax_linear_mps = 0.15\n")
    c, robot = load_with_robot(ControllerConfig, "controller", profile)
    assert c.goal_tolerance_m == 0.15 and c.obstacle_min_returns == 3
    assert c.params == RppConfig()
    assert c.robot is robot and robot.max_linear_mps == 0.15
    assert c.robot.max_angular_radps == 2.84
    # The stack profiles shipped with the project load.
    from tests.support import REPO
    for name in ("default", "headless"):
        load_service_config(ControllerConfig, "controller",
                            REPO / "launch" / "profiles" / f"{name}.toml")


def test_the_algorithm_table_beneath_controller(tmp_path):
    """`[controller] algorithm = "rpp"` with RPP's own `[controller.rpp]` table beneath."""
    profile = tmp_path / "p.toml"
    profile.write_text('[controller]\nalgorithm = "rpp"\ngoal_tolerance_m = 0.12\n'
                       '[controller.rpp]\nlookahead_time_s = 0.0\napproach_profile = "linear"\n')
    c, _ = load_with_robot(ControllerConfig, "controller", profile)
    assert c.goal_tolerance_m == 0.12
    assert c.params == RppConfig(lookahead_time_s=0.0, approach_profile="linear")
    assert c.tables["rpp"] is c.params
    # Built in code: the table is checked against the registered class.
    assert ControllerConfig(tables={"rpp": RppConfig(lookahead_m=0.2)}).params.lookahead_m == 0.2
    with pytest.raises(ConfigError, match="controller.rpp: expected the parameters"):
        ControllerConfig(tables={"rpp": {"lookahead_m": 0.2}})
    with pytest.raises(ConfigError, match="controller.dwa: expected the parameters"):
        ControllerConfig(tables={"dwa": RppConfig()})
    # The speed floors are checked against the profile's robot.
    slow = tmp_path / "slow.toml"
    slow.write_text("[robot]\nmax_linear_mps = 0.07\n")
    with pytest.raises(ConfigError, match="controller.rpp.min_corner_speed_mps"):
        load_with_robot(ControllerConfig, "controller", slow)
