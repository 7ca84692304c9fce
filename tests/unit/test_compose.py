"""docker-compose.yml against the launcher's default profile and the installed Zenoh.

There is no Docker engine to run it here, so this checks the file's structure: the services are
the profile's plus the router and the cli; each runs exactly the command the launcher would;
every one reaches the router; the router image is the zenohd of the installed eclipse-zenoh.
"""

from __future__ import annotations

import importlib.metadata
import json
import tomllib

import pytest

from tests.support import REPO

yaml = pytest.importorskip("yaml", reason="PyYAML (the test extra) parses docker-compose.yml")

COMPOSE = REPO / "docker-compose.yml"
PROFILE = REPO / "launch" / "profiles" / "default.toml"
ROUTER_ENDPOINT = "tcp/router:7447"
PROFILE_IN_IMAGE = "/app/launch/profiles/default.toml"


@pytest.fixture(scope="module")
def compose() -> dict:
    with open(COMPOSE) as fh:
        return yaml.safe_load(fh)


@pytest.fixture(scope="module")
def profile() -> dict:
    with open(PROFILE, "rb") as fh:
        return tomllib.load(fh)


def _stack_services(profile: dict) -> list[str]:
    return list(profile["stack"]["services"])


def test_services_are_the_default_profile_plus_router_and_cli(compose, profile):
    assert set(compose["services"]) == set(_stack_services(profile)) | {"router", "cli"}


def test_each_service_runs_the_launchers_command(compose, profile):
    ns = profile["stack"].get("ns", "tb3")
    for name in _stack_services(profile):
        entry = profile["service"][name]
        want = ["python", "-m", entry["module"], "--connect", ROUTER_ENDPOINT, "--ns", ns,
                "--config", PROFILE_IN_IMAGE, *entry.get("args", [])]
        assert compose["services"][name]["command"] == want, name


def test_every_service_is_built_from_the_one_dockerfile_and_waits_for_the_router(compose,
                                                                                 profile):
    images = set()
    for name in [*_stack_services(profile), "cli"]:
        svc = compose["services"][name]
        assert svc["build"] in (".", {"context": "."}), name
        assert "router" in svc["depends_on"], name
        images.add(svc["image"])
    assert len(images) == 1
    dockerfile = (REPO / "Dockerfile").read_text()
    assert [l for l in dockerfile.splitlines() if l.startswith("FROM")] == [
        "FROM python:3.11-slim"]
    assert "WORKDIR /app" in dockerfile and "COPY launch/ launch/" in dockerfile
    assert "pip install" in dockerfile
    assert PROFILE.relative_to(REPO).as_posix() == PROFILE_IN_IMAGE.removeprefix("/app/")


def test_router_is_the_zenohd_of_the_installed_eclipse_zenoh(compose):
    router = compose["services"]["router"]
    version = importlib.metadata.version("eclipse-zenoh")
    assert router["image"] == f"eclipse/zenoh:{version}"
    cmd = router["command"]
    assert cmd[cmd.index("--listen") + 1] == "tcp/[::]:7447"
    assert "--no-multicast-scouting" in cmd
    assert "7447:7447" in router["ports"]


def test_cli_runs_navstack_connected_to_the_router(compose):
    cli = compose["services"]["cli"]
    assert cli["command"][0] == "navstack"
    with open(REPO / "pyproject.toml", "rb") as fh:
        scripts = tomllib.load(fh)["project"]["scripts"]
    assert scripts["navstack"] == "launch.cli:main"
    # No --connect on `docker compose run --rm cli navstack goal 1 0`: the Zenoh config file
    # that ZENOH_CONFIG names points the session at the router.
    (mount,) = cli["configs"]
    assert cli["environment"]["ZENOH_CONFIG"] == mount["target"]
    zconf = json.loads(compose["configs"][mount["source"]]["content"])
    assert zconf["mode"] == "client"
    assert zconf["connect"]["endpoints"] == [ROUTER_ENDPOINT]
    assert zconf["scouting"]["multicast"]["enabled"] is False


def test_cli_zenoh_config_is_one_the_session_helper_accepts(compose, tmp_path):
    from common.session import make_config

    conf_file = tmp_path / "zenoh-client.json5"
    conf_file.write_text(compose["configs"]["zenoh-client"]["content"])
    conf = make_config(config_file=str(conf_file))
    assert json.loads(conf.get_json("connect/endpoints")) == [ROUTER_ENDPOINT]
    assert json.loads(conf.get_json("mode")) == "client"


def test_viz_recording_lands_on_the_host(compose):
    viz = compose["services"]["viz"]
    save = viz["command"][viz["command"].index("--save") + 1]
    assert not save.startswith("/")  # relative to the working directory...
    host, target = viz["volumes"][0].split(":")[:2]
    assert viz["working_dir"] == target  # ...which is a host directory
