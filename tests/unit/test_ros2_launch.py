"""The ros2 service in the launcher and its configuration: `--record-mcap` needs it,
`--no-ros2` leaves it out, bad `[ros2]` values are refused with the key's name."""

from __future__ import annotations

import io

import pytest

from common.config import ConfigError
from launch.cli import main
from launch.launcher import LaunchOptions, Launcher
from launch.profile import load_profile
from services.ros2.config import Ros2Config, valid_ros_namespace


def test_record_mcap_without_the_ros2_service_is_refused(capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["up", "--profile", "headless", "--record-mcap", str(tmp_path / "x.mcap")])
    assert exc.value.code == 2
    assert "--record-mcap needs the ros2 service" in capsys.readouterr().err
    assert not (tmp_path / "x.mcap").exists()


def test_default_profile_runs_ros2_unless_skipped():
    prof = load_profile("default")
    names = [c.entry.name for c in Launcher(prof, LaunchOptions(endpoint="tcp/127.0.0.1:1"),
                                            out=io.StringIO()).children]
    assert "ros2" in names
    skipped = Launcher(prof, LaunchOptions(endpoint="tcp/127.0.0.1:1", skip=("ros2",)),
                       out=io.StringIO())
    assert "ros2" not in [c.entry.name for c in skipped.children]
    launcher = Launcher(prof, LaunchOptions(endpoint="tcp/127.0.0.1:1",
                                            service_args={"ros2": ["--record-mcap", "/a.mcap"]}),
                        out=io.StringIO())
    cmd = launcher.command(next(c for c in launcher.children if c.entry.name == "ros2"))
    assert cmd[cmd.index("-m") + 1] == "services.ros2"
    assert cmd[-2:] == ["--record-mcap", "/a.mcap"]


@pytest.mark.parametrize("kwargs, key", [
    ({"domain_id": -1}, "ros2.domain_id"),
    ({"domain_id": 233}, "ros2.domain_id"),
    ({"node_name": "nav stack"}, "ros2.node_name"),
    ({"node_name": "9lives"}, "ros2.node_name"),
    ({"scan_height_m": float("nan")}, "ros2.scan_height_m"),
    ({"mcap_chunk_bytes": 10}, "ros2.mcap_chunk_bytes"),
])
def test_bad_config_names_the_key(kwargs, key):
    with pytest.raises(ConfigError, match=key):
        Ros2Config(**kwargs)


def test_ros_namespaces():
    assert valid_ros_namespace("tb3") and valid_ros_namespace("fleet/robot_2")
    assert not valid_ros_namespace("2fast") and not valid_ros_namespace("a-b")
