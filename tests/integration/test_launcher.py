"""The launcher over a real router: ready, messages flow, restart after kill -9, garbage
survived, nothing left behind after SIGTERM."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from common import messages as m
from tests.support import (REPO, Recorder, ServiceProcess, alive_services, client, endpoint_for,
                           free_port, pids_with, wait_until)

pytestmark = pytest.mark.integration
PROFILE = Path(__file__).parent / "profiles" / "two.toml"
NS = "lt"


def stack_pids(endpoint: str) -> list[int]:
    """Pids of every child of the stack: each is started with `--connect <endpoint>`."""
    return pids_with("--connect", endpoint)


@pytest.fixture
def stack():
    port = free_port()
    ep = endpoint_for(port)
    launcher = ServiceProcess("launch", None, ["up", "--profile", str(PROFILE), "--listen", ep])
    # ServiceProcess puts the module first: `python -m launch up ...`
    session = None
    try:
        assert launcher.wait_for_output("ready:", 30), launcher.text()
        session = client(ep)
        yield launcher, session, ep
    finally:
        if session is not None:
            session.close()
        launcher.stop()
        for pid in stack_pids(ep):  # never leave a child behind, even on failure
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


@pytest.mark.timeout(60)
def test_up_reports_ready_and_messages_flow(stack):
    launcher, session, _ = stack
    assert alive_services(session, NS) >= {"ticker", "relay"}
    ticks = Recorder(session, f"{NS}/test/ticker", m.Pose2D)
    relayed = Recorder(session, f"{NS}/test/relay", m.Pose2D)
    assert ticks.wait_for(timeout_s=5) is not None
    assert relayed.wait_for(timeout_s=5) is not None
    # Output lines carry the service's name as a prefix.
    assert any(line.startswith("ticker ") and "started" in line for line in launcher.output)
    assert any(line.startswith("relay ") and "started" in line for line in launcher.output)


@pytest.mark.timeout(60)
def test_kill_9_restarts_the_service_and_its_token_returns(stack):
    launcher, session, _ = stack
    relayed = Recorder(session, f"{NS}/test/relay", m.Pose2D)
    first = relayed.wait_for(timeout_s=5)
    assert first is not None
    old_pid = int(first.y)
    os.kill(old_pid, signal.SIGKILL)
    assert wait_until(lambda: "relay" not in alive_services(session, NS, 0.3), 5)
    restarted = relayed.wait_for(lambda msg: int(msg.y) != old_pid, timeout_s=15)
    assert restarted is not None, launcher.text()
    assert wait_until(lambda: "relay" in alive_services(session, NS, 0.3), 5)
    assert any("relay exited with code -9; restarting" in line for line in launcher.output)


@pytest.mark.timeout(60)
def test_garbage_on_an_input_key_leaves_the_service_running(stack):
    launcher, session, _ = stack
    echoed = Recorder(session, f"{NS}/test/echo_out", m.Pose2D)
    garbage = [b"", b"\xc1", b"not msgpack at all", m.encode(m.Twist(0.0, 1.0, 2.0)),
               b"\x81\xa5stamp\xa3bad", b'{"stamp": NaN}', b"\xcb\x7f\xf8\x00\x00\x00\x00\x00\x00"]
    for payload in garbage:
        session.put(f"{NS}/test/echo_in", payload)
    time.sleep(0.3)
    session.put(f"{NS}/test/echo_in", m.encode(m.Pose2D(stamp=1.0, x=0.1, y=0.2, theta=0.3)))
    got = echoed.wait_for(timeout_s=5)
    assert got is not None and got.x == pytest.approx(0.1)
    assert "ticker" in alive_services(session, NS)
    assert any("lt/test/echo_in: dropped message" in line for line in launcher.output)
    assert not any("restarting" in line for line in launcher.output)


@pytest.mark.timeout(60)
def test_sigterm_to_the_launcher_leaves_no_process_behind(stack):
    launcher, session, ep = stack
    children = stack_pids(ep)
    assert len(children) == 2, children
    t0 = time.monotonic()
    launcher.proc.send_signal(signal.SIGTERM)
    assert launcher.proc.wait(timeout=15) == 0  # the bound: children SIGKILLed after 5 s
    print(f"launcher stopped in {time.monotonic() - t0:.1f} s wall")
    assert wait_until(lambda: not stack_pids(ep), 5), stack_pids(ep)
    assert any("launch" in line and "stopped" in line for line in launcher.output)


@pytest.mark.timeout(60)
def test_a_service_that_never_comes_up_is_named():
    port = free_port()
    ep = endpoint_for(port)
    profile = REPO / "tests" / "integration" / "profiles" / "broken.toml"
    launcher = ServiceProcess("launch", None, ["up", "--profile", str(profile), "--listen", ep,
                                               "--ready-timeout", "5"])
    try:
        code = launcher.proc.wait(timeout=30)
    finally:
        launcher.stop()
    assert code != 0
    assert "error: silent did not come up within 5 s" in launcher.text()
    assert wait_until(lambda: not stack_pids(ep), 5), stack_pids(ep)
