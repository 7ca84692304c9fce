"""The navstack CLI against a real router: status, echo, goal --wait, cancel.

The test process plays the navigation stack where one is needed (it answers goals with
NavStatus messages), so the CLI's own behaviour is what is tested."""

from __future__ import annotations

import json
import subprocess
import sys
import threading

import pytest

from common import messages as m
from tests.support import REPO, Recorder, wait_alive

pytestmark = pytest.mark.integration


def navstack(endpoint: str, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "launch", *args, "--connect", endpoint],
                          cwd=REPO, capture_output=True, text=True, timeout=timeout)


@pytest.mark.timeout(60)
def test_status_lists_alive_services(router, zsession, start_service):
    r = navstack(router.endpoint, "status")
    assert r.returncode == 1 and "no navstack service alive" in r.stdout
    start_service("services.testing.ticker")
    assert wait_alive(zsession, "tb3", ["ticker"])
    r = navstack(router.endpoint, "status")
    assert r.returncode == 0, r.stderr
    assert "ticker: alive" in r.stdout


@pytest.mark.timeout(60)
def test_echo_prints_decoded_json_lines(router, zsession):
    stop = threading.Event()

    def publish() -> None:
        i = 0
        while not stop.wait(0.05):
            i += 1
            zsession.put("tb3/pose", m.encode(m.PoseWithCovariance(
                stamp=float(i), x=1.0, y=2.0, theta=0.5, cov=[[1, 0, 0], [0, 1, 0], [0, 0, 1]])))

    t = threading.Thread(target=publish, daemon=True)
    t.start()
    try:
        r = navstack(router.endpoint, "echo", "pose", "--count", "3")
    finally:
        stop.set()
        t.join()
    assert r.returncode == 0, r.stderr
    lines = [json.loads(line) for line in r.stdout.splitlines()]
    assert len(lines) == 3
    assert lines[0]["key"] == "tb3/pose" and lines[0]["type"] == "PoseWithCovariance"
    assert lines[0]["msg"]["x"] == 1.0 and lines[0]["msg"]["cov"][2][2] == 1.0


class FakeNavigator:
    """Answers each goal on tb3/goal with the given sequence of NavStatus states."""

    def __init__(self, session, states: list[str]) -> None:
        self.session = session
        self.states = states
        self.goals: list[m.Goal] = []
        self.sub = session.declare_subscriber("tb3/goal", self.on_goal)

    def on_goal(self, sample) -> None:
        goal = m.decode(m.Goal, sample.payload.to_bytes())
        self.goals.append(goal)
        for i, state in enumerate(self.states):
            self.session.put("tb3/nav/status", m.encode(m.NavStatus(
                stamp=float(i), goal_id=goal.id, state=state,
                reason="blocked by an obstacle" if state == m.NavState.FAILED else "",
                distance_remaining=1.0)))


@pytest.mark.timeout(60)
def test_goal_wait_exits_0_on_succeeded(router, zsession):
    nav = FakeNavigator(zsession, [m.NavState.ACCEPTED, m.NavState.PLANNED,
                                   m.NavState.FOLLOWING, m.NavState.SUCCEEDED])
    r = navstack(router.endpoint, "goal", "1.5", "-0.5", "--theta", "0.25", "--wait",
                 "--timeout", "20")
    assert r.returncode == 0, r.stdout + r.stderr
    assert len(nav.goals) == 1
    g = nav.goals[0]
    assert (g.x, g.y, g.theta) == (1.5, -0.5, 0.25) and g.id.startswith("cli-")
    for state in (m.NavState.ACCEPTED, m.NavState.PLANNED, m.NavState.FOLLOWING,
                  m.NavState.SUCCEEDED):
        assert state in r.stdout


@pytest.mark.timeout(60)
def test_goal_wait_exits_non_zero_on_failure_and_on_timeout(router, zsession):
    FakeNavigator(zsession, [m.NavState.ACCEPTED, m.NavState.FAILED])
    r = navstack(router.endpoint, "goal", "1", "0", "--wait", "--timeout", "20")
    assert r.returncode == 1 and "failed: blocked by an obstacle" in r.stdout


@pytest.mark.timeout(60)
def test_goal_wait_times_out_without_an_answer(router):
    r = navstack(router.endpoint, "goal", "1", "0", "--wait", "--timeout", "1")
    assert r.returncode == 3 and "no end state within 1 s" in r.stdout


@pytest.mark.timeout(60)
def test_goal_with_waypoints_planner_and_heuristic(router, zsession):
    nav = FakeNavigator(zsession, ["accepted", "succeeded"])
    r = navstack(router.endpoint, "goal", "2", "0", "--via", "-1,0.5", "--via", "0.5,-1,1.57",
                 "--planner", "dijkstra", "--heuristic", "euclidean", "--wait", "--timeout",
                 "20")
    assert r.returncode == 0, r.stdout + r.stderr
    (g,) = nav.goals
    assert g.via == [(-1.0, 0.5), (0.5, -1.0, 1.57)]
    assert (g.planner, g.heuristic) == ("dijkstra", "euclidean")
    r = navstack(router.endpoint, "goal", "2", "0", "--via", "1")
    assert r.returncode == 2 and "expected X,Y or X,Y,THETA" in r.stderr


@pytest.mark.timeout(60)
def test_cancel_puts_a_cancel(router, zsession):
    rec = Recorder(zsession, "tb3/goal/cancel", m.Cancel)
    r = navstack(router.endpoint, "cancel", "--id", "g7")
    assert r.returncode == 0
    assert rec.wait_for(timeout_s=5) == m.Cancel(id="g7")
    rec.clear()
    r = navstack(router.endpoint, "cancel", "g8")
    assert r.returncode == 0 and "for g8" in r.stdout
    assert rec.wait_for(timeout_s=5) == m.Cancel(id="g8")
    rec.clear()
    r = navstack(router.endpoint, "cancel")
    assert r.returncode == 0 and "for the active goal" in r.stdout
    assert rec.wait_for(timeout_s=5) == m.Cancel(id=None)


@pytest.mark.timeout(60)
def test_status_shows_the_navigators_goal(router, zsession, start_service, tmp_path):
    cfg = tmp_path / "p.toml"
    cfg.write_text(f'[navigator]\nstate_file = "{tmp_path / "state.json"}"\n')
    start_service("services.navigator", args=["--config", str(cfg)])
    assert wait_alive(zsession, "tb3", ["navigator"])
    r = navstack(router.endpoint, "status", "--tree")
    assert r.returncode == 0, r.stderr
    assert "navigator: alive" in r.stdout and "navigator: no active goal" in r.stdout


@pytest.mark.timeout(60)
def test_every_subcommand_has_help():
    for sub in ("up", "status", "echo", "goal", "cancel", "demo"):
        r = subprocess.run([sys.executable, "-m", "launch", sub, "--help"], cwd=REPO,
                           capture_output=True, text=True, timeout=30)
        assert r.returncode == 0 and "usage: navstack " + sub in r.stdout, sub


@pytest.mark.timeout(60)
def test_a_client_command_without_a_router_says_so():
    from tests.support import endpoint_for, free_port

    r = navstack(endpoint_for(free_port()), "goal", "1", "0")
    assert r.returncode == 1
    assert "cannot reach a Zenoh router" in r.stderr and "Traceback" not in r.stderr


def test_negative_triples_are_read_as_values_not_options():
    from common.cli_args import join_pose_values
    from launch.cli import build_parser

    argv = join_pose_values(["up", "--spawn", "-2,-0.5,0", "--rtf", "2"])
    assert argv == ["up", "--spawn=-2,-0.5,0", "--rtf", "2"]
    args = build_parser().parse_args(argv)
    assert args.spawn == (-2.0, -0.5, 0.0) and args.rtf == 2.0
    assert join_pose_values(["up", "--spawn", "--rtf"]) == ["up", "--spawn", "--rtf"]
    assert join_pose_values(["--initial-pose", "-1.5,0.25,3.0"]) == ["--initial-pose=-1.5,0.25,3.0"]
