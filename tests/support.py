"""Test support: real Zenoh routers, real service processes, message recorders.

No mock of Zenoh anywhere: tests start a router (a Python session in router mode) on a free
loopback port, multicast scouting off, start services as real child processes connected to it,
and observe them from a client session. Everything started is stopped at teardown, even when the
test fails (the fixtures in tests/conftest.py guarantee it).
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import zenoh

from common import messages as m
from common.client import Client, alive_services  # noqa: F401 - re-exported for the tests
from common.session import open_router, open_session
from common.waiting import wait_until  # noqa: F401 - re-exported for the tests

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint_for(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


class Router:
    """An in-process Zenoh router on a free loopback port."""

    def __init__(self, port: int | None = None) -> None:
        self.port = port or free_port()
        self.endpoint = endpoint_for(self.port)
        self.session = open_router([self.endpoint])

    def close(self) -> None:
        self.session.close()


class RouterProcess:
    """A Zenoh router in a process of its own (`open_router` in a ``python -c``), for killing
    the router apart from the stack (tests/integration/test_faults.py). `start()` again after a
    kill reopens it on the same endpoint."""

    CODE = ("import signal, sys; from common.session import open_router; "
            "s = open_router([sys.argv[1]]); print('router listening', flush=True); "
            "signal.sigwait({signal.SIGTERM, signal.SIGINT}); s.close()")

    def __init__(self, port: int | None = None) -> None:
        self.port = port or free_port()
        self.endpoint = endpoint_for(self.port)
        self.proc: subprocess.Popen[bytes] | None = None
        self.start()

    def start(self, timeout_s: float = 20.0) -> None:
        self.proc = subprocess.Popen([sys.executable, "-u", "-c", self.CODE, self.endpoint],
                                     cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()  # blocks until it listens (or dies: b"")
        if b"router listening" not in line:
            raise RuntimeError(f"the router did not start: {line!r}")

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def kill(self) -> None:
        assert self.proc is not None
        self.proc.kill()
        self.proc.wait(timeout=10)

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)


def client(endpoint: str) -> zenoh.Session:
    """A client session connected to `endpoint` (multicast scouting off)."""
    return open_session("client", [endpoint])


class ServiceProcess:
    """A real `python -m <module>` child process connected to a router.

    Output (stdout+stderr) is captured into `self.output` lines by a reader thread; `stop()`
    sends SIGTERM, then SIGKILL after `grace_s`, and is safe to call twice.
    """

    def __init__(self, module: str, endpoint: str | None, args: Sequence[str] = (),
                 ns: str | None = None, env: dict[str, str] | None = None,
                 echo: bool = False) -> None:
        cmd = [sys.executable, "-u", "-m", module]
        if endpoint is not None:
            cmd += ["--connect", endpoint]
        if ns is not None:
            cmd += ["--ns", ns]
        cmd += list(args)
        self.cmd = cmd
        self.output: list[str] = []
        self.killed = False
        """`stop()` had to SIGKILL it (it did not exit within its grace after SIGTERM)."""
        self._echo = echo
        full_env = dict(os.environ, PYTHONUNBUFFERED="1")
        full_env.update(env or {})
        self.proc = subprocess.Popen(cmd, cwd=REPO, env=full_env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, bufsize=1,
                                     start_new_session=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self.output.append(line)
            if self._echo:
                print(f"[{self.cmd[3]}] {line}", file=sys.stderr)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def text(self) -> str:
        return "\n".join(self.output)

    def wait_for_output(self, needle: str, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(needle in line for line in list(self.output)):
                return True
            if not self.alive():
                return any(needle in line for line in list(self.output))
            time.sleep(0.05)
        return False

    def stop(self, grace_s: float = 5.0) -> int | None:
        """SIGTERM the process group, then SIGKILL (`stop_group`); returns the exit code."""
        if self.proc.poll() is None:
            self.killed = stop_group(self.proc, signal.SIGTERM, grace_s)
        self._reader.join(timeout=2)
        return self.proc.returncode


def stop_group(proc: subprocess.Popen, first: signal.Signals, grace_s: float) -> bool:
    """Send `first` to the process group `proc` leads, wait up to `grace_s` for it, then SIGKILL
    what is left of the group (a child the leader left behind, too); True when the leader had
    not exited within its grace."""
    late = False
    try:
        os.killpg(proc.pid, first)
        proc.wait(timeout=grace_s)
    except ProcessLookupError:
        pass
    except subprocess.TimeoutExpired:
        late = True
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=5)
    return late


class Recorder:
    """Collects decoded messages (with receive wall time) from one key, from a test session."""

    def __init__(self, session: zenoh.Session, key: str, msg_type: type | None = None) -> None:
        self.key = key
        self.msg_type = msg_type
        self.items: list[tuple[float, Any]] = []
        self.errors: list[str] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        try:
            msg = m.decode(self.msg_type, payload) if self.msg_type else (str(sample.key_expr),
                                                                          payload)
        except m.MessageError as exc:
            with self._lock:
                self.errors.append(str(exc))
            return
        with self._lock:
            self.items.append((time.monotonic(), msg))

    @property
    def messages(self) -> list[Any]:
        with self._lock:
            return [msg for _, msg in self.items]

    def latest(self) -> Any | None:
        with self._lock:
            return self.items[-1][1] if self.items else None

    def clear(self) -> None:
        with self._lock:
            self.items.clear()

    def wait_for(self, predicate: Callable[[Any], bool] = lambda _m: True,
                 timeout_s: float = 10.0) -> Any | None:
        """The first message (already received or arriving) satisfying `predicate`, or None."""
        deadline = time.monotonic() + timeout_s
        seen = 0
        while True:
            with self._lock:
                batch = [msg for _, msg in self.items[seen:]]
                seen += len(batch)
            for msg in batch:
                if predicate(msg):
                    return msg
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.02)

    def close(self) -> None:
        self._sub.undeclare()


START_TIMEOUT_S = 90.0
"""A hang guard for a process to come up (import numpy, numba, zenoh; declare; announce): at
load 30-40 on 2 cores, services took over 30 s. The launcher's --ready-timeout is the same."""


def wait_alive(session: zenoh.Session, ns: str, services: Sequence[str],
               timeout_s: float = START_TIMEOUT_S) -> bool:
    """Whether every one of `services` is alive within `timeout_s` (common/client.py)."""
    return not Client(session, ns).wait_alive(services, timeout_s)


class Stack:
    """A whole navstack started through the launcher (`python -m launch up`) on a free port,
    observed from a client session; `goal()` sends one and returns its measured Summary."""

    def __init__(self, world: str | None = None, rtf: float = 4.0, profile: str = "headless",
                 extra: Sequence[str] = (), ready_timeout_s: float = 90.0,
                 router: str | None = None) -> None:
        """`router`: the endpoint of a router already running (``--no-router --connect``);
        default: the launcher opens one on a free port."""
        from common.keys import Keys
        from launch.demo import Run

        self.endpoint = router or endpoint_for(free_port())
        where = (["--no-router", "--connect", self.endpoint] if router
                 else ["--listen", self.endpoint])
        args = ["up", "--profile", profile, *where, "--rtf", str(rtf),
                "--ready-timeout", str(ready_timeout_s)]
        if world:
            args += ["--world", world]
        self.launcher = ServiceProcess("launch", None, [*args, *extra])
        self.session: zenoh.Session | None = None
        self.client: Client | None = None
        self.keys = Keys("tb3")
        try:
            if not self.launcher.wait_for_output("ready:", ready_timeout_s):
                raise RuntimeError("the stack did not come up:\n" + self.launcher.text()[-4000:])
            self.client = Client.open(self.keys.ns, "client", [self.endpoint])
            self.session = self.client.session
            self.run = Run()
            self.run.subscribe(self.client)
            wait_until(lambda: bool(self.run.poses) and self.run.clock > 0, 20)
        except BaseException:
            self.close()
            raise

    def put_goal(self, goal: m.Goal) -> float:
        """Put a goal (MessagePack); the sim time it was sent at."""
        assert self.client is not None
        start = self.run.clock
        self.client.put(self.keys.goal, goal)
        return start

    def wait_end(self, goal_id: str, timeout_s: float) -> m.NavStatus | None:
        wait_until(lambda: self.run.final_state(goal_id) is not None, timeout_s, 0.05)
        return self.run.final_state(goal_id)

    def goal(self, x: float, y: float, theta: float | None = None, goal_id: str | None = None,
             timeout_s: float = 120.0):
        from launch.demo import summarise

        goal = m.Goal(x=x, y=y, theta=theta, id=goal_id or f"t-{time.monotonic_ns()}")
        start = self.put_goal(goal)
        self.wait_end(goal.id, timeout_s)
        time.sleep(0.2)
        return summarise(self.run, goal, start)

    def truth(self) -> m.Pose2D | None:
        with self.run.lock:
            return self.run.truth[-1] if self.run.truth else None

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = self.session = None
        self.launcher.stop(grace_s=15)


def pids_with(*needles: str) -> list[int]:
    """Pids of the processes whose command line contains every one of `needles` as an argument
    (for finding a stack's children by their endpoint and module)."""
    want = [n.encode() for n in needles]
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            args = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if all(w in args for w in want):
            pids.append(int(entry))
    return pids


def robot_moving(stack: Stack, min_speed_mps: float, samples: int) -> bool:
    """Whether the robot's ground-truth speed over the last `samples` truth poses (sim time)
    is at least `min_speed_mps`."""
    with stack.run.lock:
        truth = list(stack.run.truth[-samples:])
    if len(truth) < 2 or truth[-1].stamp <= truth[0].stamp:
        return False
    d = math.hypot(truth[-1].x - truth[0].x, truth[-1].y - truth[0].y)
    return d / (truth[-1].stamp - truth[0].stamp) >= min_speed_mps


def terminal_statuses(stack: Stack, goal_id: str) -> list[m.NavStatus]:
    """The terminal NavStatus messages the stack's recorder saw for one goal."""
    return [s for s in stack.run.status_of(goal_id) if s.state in m.TERMINAL_STATES]
