"""docker-compose.yml against the launcher's default profile and the installed Zenoh.

There is no Docker engine to run it here, so this checks the file's structure: the services are
the profile's plus the router and the cli; each runs exactly the command the launcher would;
every one reaches the router; the router image is the zenohd of the installed eclipse-zenoh.
"""

from __future__ import annotations

import importlib.metadata
import io
import json
import sys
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


def launcher_commands(endpoint: str = ROUTER_ENDPOINT, secure_mount: str | None = None
                      ) -> dict[str, list[str]]:
    """What `navstack up` would run for each service of the default profile, connected to the
    compose router, as a container runs it (python, the profile at its path in the image)."""
    from launch.launcher import LaunchOptions, Launcher
    from launch.profile import load_profile
    from services.sim.worlds import resolve_spawn

    prof = load_profile(str(PROFILE))
    sim = tomllib.loads(PROFILE.read_text()).get("sim", {})
    spawn = resolve_spawn(sim.get("world"), sim.get("map"),
                          tuple(sim["spawn"]) if "spawn" in sim else None)
    configs = ({e.name: f"{secure_mount}/{e.name}.json5" for e in prof.services}
               if secure_mount else {})
    launcher = Launcher(prof, LaunchOptions(endpoint=endpoint, initial_pose=spawn,
                                            service_configs=configs), out=io.StringIO())
    out = {}
    for child in launcher.children:
        cmd = launcher.command(child)
        assert cmd[:3] == [sys.executable, "-u", "-m"]
        cmd = ["python", "-m", *cmd[3:]]
        cmd[cmd.index("--config") + 1] = PROFILE_IN_IMAGE
        i = cmd.index("--log-level")  # info, the default, in compose
        assert cmd[i + 1] == "info"
        del cmd[i:i + 2]
        out[child.entry.name] = cmd
    return out


def test_each_service_runs_the_launchers_command(compose, profile):
    commands = launcher_commands()
    assert set(commands) == set(_stack_services(profile))
    for name, want in commands.items():
        assert compose["services"][name]["command"] == want, name
    assert any(a.startswith("--initial-pose") for a in commands["localization"])  # the spawn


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


# -- the locked bus: docker-compose.secure.yml over docker-compose.yml -------------------------


@pytest.fixture(scope="module")
def secure_override() -> dict:
    with open(REPO / "docker-compose.secure.yml") as fh:
        return yaml.safe_load(fh)


def test_secure_override_runs_the_launchers_secure_command(secure_override, profile):
    commands = launcher_commands("tls/router:7447", "/secure")
    over = secure_override["services"]
    assert set(over) == set(_stack_services(profile)) | {"router", "cli"}
    for name, want in commands.items():
        assert over[name]["command"] == want, name
        assert "./secure:/secure:ro" in over[name]["volumes"], name
    assert over["router"]["command"] == ["-c", "/secure/router.json5"]
    assert over["cli"]["environment"]["ZENOH_CONFIG"] == "/secure/user.json5"
    compose_viz = yaml.safe_load((REPO / "docker-compose.yml").read_text())["services"]["viz"]
    assert set(compose_viz["volumes"]) <= set(over["viz"]["volumes"])  # the recording stays


def test_navstack_secure_writes_the_configs_the_override_names(secure_override, tmp_path):
    from launch import secure

    setup = secure.prepare(tmp_path, "tb3", "tls/[::]:7447", "tls/router:7447", mount="/secure")
    router = json.loads(setup.router.read_text())
    assert router["listen"]["endpoints"] == ["tls/[::]:7447"]
    assert router["transport"]["link"]["tls"]["listen_certificate"] == "/secure/router.pem"
    assert router["transport"]["link"]["protocols"] == ["tls"]
    assert router["access_control"]["enabled"] and router["access_control"][
        "default_permission"] == "deny"
    for name in [*launcher_commands(), "user"]:
        conf = json.loads(setup.roles[name].read_text())
        assert conf["connect"]["endpoints"] == ["tls/router:7447"], name
        assert conf["transport"]["link"]["tls"]["connect_certificate"] == f"/secure/{name}.pem"
    pem = (tmp_path / "router.pem").read_bytes()
    from cryptography import x509
    san = x509.load_pem_x509_certificate(pem).extensions.get_extension_for_class(
        x509.SubjectAlternativeName).value
    assert "router" in san.get_values_for_type(x509.DNSName)  # the name the services dial
    for ignore in (".gitignore", ".dockerignore"):  # private keys stay out of git and images
        lines = (REPO / ignore).read_text().splitlines()
        assert any(line.strip().strip("/") == "secure" for line in lines), ignore
