"""End to end on `house`: the mapping profile through the real launcher, `navstack explore`
until no reachable frontier is left, the map saved with `--save`; then a fresh stack simulating
that saved map (`--map`) must take the robot across the house."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
import zenoh

from common import messages as m
from common.client import Client
from common.keys import Keys
from common.map_io import load_map_yaml
from launch.profile import PROFILES_DIR
from services.mapping.quality import agreement, reachable_known_fraction
from services.sim.worlds import load_world
from tests.support import ServiceProcess, Stack

pytestmark = pytest.mark.integration

RTF = 6.0
SPAWN = (-4.0, -3.0, 0.0)
ACROSS = (3.5, 2.0)
"""In the study, from the living room's far corner: through two doors and the kitchen."""


MAP_WAIT_S = 60.0
"""A hang guard (wall time), not a figure: a `get` on `<ns>/map` is answered only once the
answering service has a map. The mapping service has none until its worker has inserted a scan
and its publish timer has run, which on a loaded 2-core machine can be seconds after the stack
reports ready; one 3 s `get` asked at once then timed out empty (issue 15, item 5)."""


def map_replies(session: zenoh.Session, keys: Keys) -> list[m.OccupancyGrid]:
    """The replies of the first `get` on the map key that anyone answers (3 s each, retried
    until MAP_WAIT_S)."""
    client = Client(session, keys.ns)
    deadline = time.monotonic() + MAP_WAIT_S
    while True:
        replies = client.get_all(keys.map, m.OccupancyGrid, timeout_s=3.0)
        if replies or time.monotonic() >= deadline:
            return replies
        time.sleep(0.5)


@pytest.mark.timeout(330)
def test_explore_the_house_save_the_map_and_navigate_on_it(tmp_path: Path) -> None:
    truth = load_world("house").occupancy_grid()
    saved = tmp_path / "house_explored.yaml"
    profile = PROFILES_DIR / "mapping.toml"

    stack = Stack(world="house", rtf=RTF, profile=str(profile))
    try:
        assert stack.session is not None
        replies = map_replies(stack.session, stack.keys)
        # Only the mapping service answers (its maps carry a sim stamp; the sim's static map
        # would be stamped 0).
        assert replies and all(g.stamp > 0 for g in replies), \
            "the sim still serves its static map"
        explore = ServiceProcess("launch", None, [
            "explore", "--connect", stack.endpoint, "--save", str(saved), "--timeout", "200",
            "--config", str(profile)])
        try:
            explore.proc.wait(timeout=240)
        finally:
            explore.stop()
        out = explore.text()
        print(out)
        assert explore.proc.returncode == 0, out[-3000:]
        assert "no reachable frontier left" in out
        assert saved.exists() and saved.with_suffix(".pgm").exists()
        assert not stack.run.collisions, f"collisions while exploring: {stack.run.collisions}"
        assert "collisions                  0" in out
    finally:
        stack.close()

    grid = load_map_yaml(saved)
    known = reachable_known_fraction(truth, grid, SPAWN[:2])
    agree, observed = agreement(truth, grid)
    print(f"explored: {known:.3f} of the reachable free area known; {agree:.3f} of {observed} "
          "known cells agree with the world")
    assert known >= 0.90, f"only {known:.3f} of the reachable free area known"
    assert agree >= 0.95

    # the saved map loads as the sim's world; a goal across the house succeeds on it
    stack = Stack(rtf=RTF, profile="headless",
                  extra=["--map", str(saved), "--spawn=" + ",".join(map(str, SPAWN))])
    try:
        served = map_replies(stack.session, stack.keys) if stack.session else []
        assert served and served[0].width == grid.width and served[0].height == grid.height
        started = time.monotonic()
        summary = stack.goal(*ACROSS, timeout_s=150)
        print("\n".join(summary.lines()), f"(wall {time.monotonic() - started:.1f} s)")
        assert summary.state == m.NavState.SUCCEEDED, summary
        assert summary.collisions == 0
        assert summary.position_error_m < 0.3
        assert summary.driven_length_m > math.hypot(ACROSS[0] - SPAWN[0], ACROSS[1] - SPAWN[1])
    finally:
        stack.close()
