"""The service runtime in a real process: start line, liveliness, clean stop on SIGINT/SIGTERM
within 2 s, bad configuration named at start-up, a Zenoh config file passed through."""

from __future__ import annotations

import json
import signal
import time

import pytest

from common import messages as m
from tests.support import Recorder, alive_services, wait_alive, wait_until

pytestmark = pytest.mark.integration


@pytest.mark.timeout(60)
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_service_stops_cleanly_within_2_s(start_service, zsession, sig):
    p = start_service("services.testing.ticker")
    assert wait_alive(zsession, "tb3", ["ticker"]), p.text()
    p.proc.send_signal(sig)
    t0 = time.monotonic()
    code = p.proc.wait(timeout=10)
    elapsed = time.monotonic() - t0
    assert code == 0, p.text()
    # Exit code 0 is the runtime's own bound: past STOP_DEADLINE_S (2 s) it exits 1.
    print(f"stopped in {elapsed:.2f} s wall")
    assert wait_until(lambda: "ticker" not in alive_services(zsession, "tb3", 0.3), 5)
    p.stop()
    text = p.text()
    assert ("ticker: started: ns=tb3, listens to [tb3/test/echo_in, tb3/clock], publishes "
            "[tb3/test/ticker, tb3/test/echo_out, tb3/test/sim_tick]") in text
    assert text.rstrip().endswith("ticker: stopped")


@pytest.mark.timeout(60)
def test_a_bad_config_value_is_an_error_naming_the_key(start_service, tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[ticker]\nperiod_s = -1.0\n")
    p = start_service("services.testing.ticker", ["--config", str(cfg)])
    assert p.proc.wait(timeout=30) == 2
    p.stop()
    assert "bad configuration: ticker.period_s: must be > 0, got -1.0" in p.text()

    cfg.write_text("[ticker]\nperiod = 1.0\n")
    p = start_service("services.testing.ticker", ["--config", str(cfg)])
    assert p.proc.wait(timeout=30) == 2
    p.stop()
    assert "ticker: unknown key(s) period" in p.text()


@pytest.mark.timeout(60)
def test_the_service_reads_its_table_from_the_config_file(start_service, zsession, tmp_path):
    cfg = tmp_path / "profile.toml"
    cfg.write_text("[other]\nx = 1\n\n[ticker]\nperiod_s = 0.5\n")
    ticks = Recorder(zsession, "tb3/test/ticker", m.Pose2D)
    start_service("services.testing.ticker", ["--config", str(cfg)])
    assert ticks.wait_for(timeout_s=20) is not None
    ticks.clear()
    time.sleep(2.0)
    n = len(ticks.messages)
    assert 2 <= n <= 6, n  # 0.5 s period, not the 0.05 s default


@pytest.mark.timeout(60)
def test_a_zenoh_config_file_passes_through(router, zsession, start_service, tmp_path):
    conf = tmp_path / "zenoh.json5"
    conf.write_text(json.dumps({"mode": "client", "connect": {"endpoints": [router.endpoint]},
                                "scouting": {"multicast": {"enabled": False}}}))
    # No --connect: the endpoint comes only from the file.
    from tests.support import ServiceProcess

    p = ServiceProcess("services.testing.ticker", None, ["--zenoh-config", str(conf)], ns="zc")
    try:
        assert wait_alive(zsession, "zc", ["ticker"]), p.text()
    finally:
        p.stop()


@pytest.mark.timeout(60)
def test_namespaces_keep_two_robots_apart(start_service, zsession):
    a = Recorder(zsession, "r1/test/ticker", m.Pose2D)
    b = Recorder(zsession, "r2/test/ticker", m.Pose2D)
    start_service("services.testing.ticker", ns="r1")
    assert wait_alive(zsession, "r1", ["ticker"])
    assert a.wait_for(timeout_s=5) is not None
    time.sleep(0.3)
    assert b.messages == []
    assert alive_services(zsession, "r2") == set()


@pytest.mark.timeout(60)
def test_timers_follow_sim_time_not_wall_time(start_service, zsession):
    ticks = Recorder(zsession, "tb3/test/sim_tick", m.Clock)
    start_service("services.testing.ticker")
    assert wait_alive(zsession, "tb3", ["ticker"])
    # 10 s of sim time in about 1 s of wall time: a 0.5 s sim timer fires ~20 times.
    for i in range(1001):
        zsession.put("tb3/clock", m.encode(m.Clock(stamp=i * 0.01)))
        if i % 100 == 0:
            time.sleep(0.1)
    time.sleep(0.5)
    stamps = [c.stamp for c in ticks.messages]
    assert 19 <= len(stamps) <= 21, stamps
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert all(abs(g - 0.5) < 0.011 for g in gaps), gaps
