"""<ns>/controller/zones from a real controller process over a real router: the collision
monitor's zones while it follows a path, at most 5 Hz of sim time, then one empty message."""

from __future__ import annotations

import numpy as np
import pytest

from common import messages as m
from tests.integration.test_controller_node import (KEYS, controller, ended,  # noqa: F401
                                                    make_path, put, robot_factory, states)
from tests.support import Recorder, wait_until

pytestmark = pytest.mark.integration


@pytest.mark.timeout(60)
def test_zones_are_published_while_following_then_cleared(controller, robot_factory, zsession):
    proc = controller()
    rec = states(zsession)
    zones = Recorder(zsession, KEYS.controller_zones, m.MonitorZones)
    robot = robot_factory(walls=(3.0,))
    assert wait_until(lambda: robot.t > 0.5, 5)
    assert zones.messages == []                    # idle: nothing
    put(zsession, KEYS.path, make_path([(0.0, 0.0), (1.5, 0.0)], "z1"))
    end = rec.wait_for(ended("z1"), timeout_s=30)
    assert end is not None and end.state == "succeeded", proc.text()
    assert wait_until(lambda: any(len(z.stop) == 0 for z in zones.messages), 5), proc.text()
    msgs = [z for z in zones.messages if z.goal_id == "z1"]
    drawn = [z for z in msgs if len(z.stop)]
    assert len(drawn) >= 5, len(drawn)
    gaps = np.diff([z.stamp for z in drawn])
    assert gaps.min() >= 0.2 - 1e-6                # 5 Hz of sim time at most
    assert drawn[-1].stamp <= end.stamp + 1e-6
    h = 0.105 + 0.02                               # footprint + the monitor's lateral margin
    for z in drawn:
        assert z.zone in ("clear", "slow", "stop", "")
        for ring in (z.stop, z.slow):
            np.testing.assert_array_equal(ring[0], ring[-1])   # closed
            # round the straight path y = 0, in the map frame
            assert np.abs(ring[:, 1]).max() <= h + 0.03
            assert ring[:, 0].min() >= -h - 0.03 and ring[:, 0].max() <= 1.5 + h + 0.03
        # the slow zone reaches at least as far (near the path's end both stop at it, each at
        # its own last centre-line sample, which may differ by one 2 cm sample step)
        assert z.slow[:, 0].max() >= z.stop[:, 0].max() - 0.025
    # the zones move with the robot along the path
    assert drawn[-1].stop[:, 0].min() > drawn[0].stop[:, 0].min() + 0.5
    last = msgs[-1]
    assert last.stop.shape == (0, 2) and last.slow.shape == (0, 2)
    assert proc.alive()
    zones.close()
