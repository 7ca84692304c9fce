"""Shared fixtures: a real router per test, client sessions and service processes that are
always stopped at teardown."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.support import Router, ServiceProcess, client  # noqa: E402


@pytest.fixture
def router() -> Iterator[Router]:
    r = Router()
    try:
        yield r
    finally:
        r.close()


@pytest.fixture
def zsession(router: Router):
    s = client(router.endpoint)
    try:
        yield s
    finally:
        s.close()


@pytest.fixture
def start_service(router: Router):
    """Factory: start_service("services.sim", args=[...]) -> ServiceProcess, stopped at teardown."""
    started: list[ServiceProcess] = []

    def start(module: str, args: list[str] | tuple[str, ...] = (), ns: str | None = None,
              **kw) -> ServiceProcess:
        p = ServiceProcess(module, router.endpoint, args, ns=ns, **kw)
        started.append(p)
        return p

    try:
        yield start
    finally:
        for p in reversed(started):
            p.stop()


def pytest_sessionstart(session) -> None:
    """Compile the planner's numba kernels once, into their on-disk cache, before any test
    starts a planner process (a cold compile on a busy 2-core machine can take 20 s)."""
    try:
        from services.planner.core import warm_up
    except ImportError:
        return
    warm_up()
