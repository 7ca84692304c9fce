"""common/client.py against a real router and a real service: latest values, gets, puts,
liveliness, and the wait for a goal's terminal NavStatus."""

from __future__ import annotations

import threading

from common import messages as m
from common.client import Client, terminal_status
from common.keys import Keys
from tests.support import wait_alive, wait_until

NS = "cl"


def test_latest_get_put_and_alive(zsession, start_service) -> None:
    c = Client(zsession, NS)
    ticks = c.latest(f"{NS}/test/ticker", m.Pose2D)
    echoed: list[m.Pose2D] = []
    c.collect(f"{NS}/test/echo_out", m.Pose2D, echoed)
    proc = start_service("services.testing.ticker", ns=NS)
    assert wait_alive(zsession, NS, ["ticker"]), proc.text()
    assert "ticker" in c.alive_services()
    assert not c.wait_alive(["ticker"], 1.0)
    assert c.wait_alive(["ticker", "nobody"], 0.3) == {"nobody"}

    assert wait_until(lambda: ticks.count >= 3, 5)
    first = ticks.get()
    assert first is not None
    assert wait_until(lambda: (ticks.get() or first).x > first.x, 5)  # it is the latest

    zsession.put(f"{NS}/test/ticker", b"\xc1 not msgpack")  # skipped and counted, no exception
    assert wait_until(lambda: c.dropped >= 1, 5)

    c.put(f"{NS}/test/echo_in", m.Pose2D(stamp=1.0, x=4.0, y=5.0, theta=0.5))
    assert wait_until(lambda: bool(echoed), 5)
    assert echoed[0] == m.Pose2D(stamp=1.0, x=4.0, y=5.0, theta=0.5)

    assert c.get(f"{NS}/nothing/here", m.Pose2D, timeout_s=0.3) is None
    assert c.get_all(f"{NS}/nothing/here", m.Pose2D, timeout_s=0.3) == []
    c.close()
    assert proc.alive()  # a client around a session leaves the service (and session) alone


def test_wait_terminal_sees_only_its_goal(router, zsession) -> None:
    keys = Keys(NS)
    seen: list[m.NavStatus] = []

    def navigator() -> None:  # what a navigator would say, once the goal is out
        for goal_id, state in (("other", m.NavState.SUCCEEDED), ("g1", m.NavState.ACCEPTED),
                               ("g1", m.NavState.FOLLOWING), ("g1", m.NavState.FAILED),
                               ("g1", m.NavState.SUCCEEDED)):
            zsession.put(keys.nav_status, m.encode(m.NavStatus(stamp=1.0, goal_id=goal_id,
                                                               state=state, reason="x")))

    with Client.open(NS, "client", [router.endpoint]) as c:
        end = c.wait_terminal("g1", 5.0, on_status=seen.append,
                              send=lambda: threading.Thread(target=navigator).start())
        assert end is not None and end.state == m.NavState.FAILED
        assert [s.state for s in seen] == [m.NavState.ACCEPTED, m.NavState.FOLLOWING,
                                           m.NavState.FAILED]
        assert c.wait_terminal("never", 0.3) is None
    assert terminal_status(seen, "g1") == end
    assert terminal_status(seen, "other") is None
