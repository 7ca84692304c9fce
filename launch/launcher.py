"""`navstack up`: a Zenoh router plus every service of a profile, supervised.

What it does, in order:

1. opens a Zenoh router (a Python session in router mode, multicast scouting off) on the
   ``--listen`` endpoint (``tcp/127.0.0.1:7447`` by default), unless ``--no-router`` says one is
   already running at ``--connect``;
2. starts each service of the profile as a child process
   ``python -m <module> --connect <endpoint> --ns <ns> --config <profile> <args>``, in its own
   process group, prefixing every line it prints with its name;
3. waits until every service's liveliness token ``<ns>/alive/<name>`` is up and prints ``ready``,
   or names the services that did not come up within ``--ready-timeout`` (20 s) and exits 1;
4. supervises: a service that exits is restarted after a backoff (0.5 s, doubling to 8 s), at most
   ``--max-restarts`` times per service (each restart logged); a service marked ``resume_pose``
   (localization) restarts from the last ``<ns>/pose`` the launcher saw;
5. on SIGINT/SIGTERM says "stopping the stack" and stops every child (SIGTERM, then SIGKILL
   after 5 s) and the router, and exits 0. Children also get SIGTERM if the launcher itself
   dies (PR_SET_PDEATHSIG), so no process of the stack is left behind.

With ``service_configs`` (``navstack up --secure DIR``, launch/secure.py) each service gets the
Zenoh config of its own role instead of the one ``zenoh_config``.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, TextIO

import zenoh

from common import messages as m
from common.keys import Keys
from common.client import alive_services
from common.runtime import StopSignals
from common.session import open_router, open_session
from launch.profile import Profile, ServiceEntry

log = logging.getLogger("launch")

READY_TIMEOUT_S = 20.0
STOP_GRACE_S = 5.0
BACKOFF_START_S = 0.5
BACKOFF_MAX_S = 8.0
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


@dataclass
class Child:
    entry: ServiceEntry
    proc: subprocess.Popen[str] | None = None
    restarts: int = 0
    restart_at: float | None = None
    reader: threading.Thread | None = None


@dataclass
class LaunchOptions:
    endpoint: str
    start_router: bool = True
    zenoh_config: str | None = None
    service_configs: dict[str, str] = field(default_factory=dict)
    """A Zenoh config per service name, instead of `zenoh_config` (the locked bus's roles)."""
    ns: str | None = None
    service_args: dict[str, list[str]] = field(default_factory=dict)
    initial_pose: tuple[float, float, float] | None = None
    ready_timeout_s: float = READY_TIMEOUT_S
    max_restarts: int = 5
    log_level: str = "info"
    only: Sequence[str] | None = None
    skip: Sequence[str] = ()


class Launcher:
    """Starts, supervises and stops one stack."""

    def __init__(self, profile: Profile, opts: LaunchOptions, out: TextIO = sys.stdout) -> None:
        self.profile = profile
        self.opts = opts
        self.keys = Keys(opts.ns or profile.ns)
        self.out = out
        self._out_lock = threading.Lock()
        entries = [e for e in profile.services
                   if (not opts.only or e.name in opts.only) and e.name not in opts.skip]
        self.children = [Child(e) for e in entries]
        self.width = max([len(c.entry.name) for c in self.children] + [6])
        self.stopping = threading.Event()
        self.signals = StopSignals()
        self.session: zenoh.Session | None = None
        self._last_pose: m.PoseWithCovariance | None = None
        self._pose_sub: Any = None

    # -- output --------------------------------------------------------------------------------

    def say(self, name: str, line: str) -> None:
        with self._out_lock:
            self.out.write(f"{name:<{self.width}} | {line}\n")
            self.out.flush()

    def _pump(self, child: Child, proc: subprocess.Popen[str]) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            self.say(child.entry.name, line.rstrip("\n"))

    # -- children ------------------------------------------------------------------------------

    def command(self, child: Child) -> list[str]:
        e = child.entry
        cmd = [sys.executable, "-u", "-m", e.module, "--connect", self.opts.endpoint,
               "--ns", self.keys.ns, "--config", str(self.profile.path),
               "--log-level", self.opts.log_level]
        zenoh_config = self.opts.service_configs.get(e.name, self.opts.zenoh_config)
        if zenoh_config:
            cmd += ["--zenoh-config", zenoh_config]
        cmd += list(e.args)
        cmd += self.opts.service_args.get(e.name, [])
        pose = None
        if e.resume_pose:
            last = self._last_pose
            if child.restarts > 0 and last is not None:
                pose = (last.x, last.y, last.theta)
            elif self.opts.initial_pose is not None:
                pose = self.opts.initial_pose
        if pose is not None:
            # One token: a value such as -2.0,-0.5,0 would read as an option if separate.
            cmd.append("--initial-pose=" + ",".join(f"{v:.6f}" for v in pose))
        return cmd

    def _start(self, child: Child) -> None:
        cmd = self.command(child)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                bufsize=1, start_new_session=True, env=env,
                                preexec_fn=_die_with_parent)
        child.proc = proc
        child.reader = threading.Thread(target=self._pump, args=(child, proc), daemon=True)
        child.reader.start()
        log.debug("started %s (pid %d): %s", child.entry.name, proc.pid, " ".join(cmd))

    def _signal(self, child: Child, sig: int) -> None:
        if child.proc is not None and child.proc.poll() is None:
            try:
                os.killpg(child.proc.pid, sig)
            except ProcessLookupError:
                pass

    # -- liveliness ----------------------------------------------------------------------------

    def alive(self, timeout_s: float = 0.5) -> set[str]:
        assert self.session is not None
        return alive_services(self.session, self.keys.ns, timeout_s)

    def _on_pose(self, sample: zenoh.Sample) -> None:
        try:
            self._last_pose = m.decode(m.PoseWithCovariance, sample.payload.to_bytes())
        except m.MessageError:
            pass

    # -- lifecycle -----------------------------------------------------------------------------

    def run(self) -> int:
        """Bring the stack up, supervise it until stopped; the process exit code."""
        self.signals.install()  # no Event.set() in a handler (common/runtime.py StopSignals)
        try:
            if self.opts.start_router:
                self.session = open_router([self.opts.endpoint], self.opts.zenoh_config)
                self.say("launch", f"zenoh router listening on {self.opts.endpoint}")
            else:
                self.session = open_session("client", [self.opts.endpoint],
                                            config_file=self.opts.zenoh_config)
                self.say("launch", f"using the zenoh router at {self.opts.endpoint}")
        except Exception as exc:
            self.say("launch", f"error: cannot open zenoh on {self.opts.endpoint}: {exc}")
            return 1
        self._pose_sub = self.session.declare_subscriber(self.keys.pose, self._on_pose)
        try:
            for child in self.children:
                self._start(child)
            code = self._wait_ready()
            if code == 0:
                code = self._supervise()
            return code
        finally:
            self.stop()

    def _wait_ready(self) -> int:
        names = [c.entry.name for c in self.children]
        deadline = time.monotonic() + self.opts.ready_timeout_s
        while not self.signals.wait(self.stopping, 0.0):
            missing = [n for n in names if n not in self.alive()]
            if not missing:
                self.say("launch", f"ready: {', '.join(names)} (ns {self.keys.ns})")
                return 0
            for c in self.children:
                if c.proc is not None and c.proc.poll() is not None and c.restarts == 0:
                    # A crash during start-up is not worth waiting 20 s for.
                    self.say("launch", f"error: {c.entry.name} exited with code "
                             f"{c.proc.returncode} during start-up")
                    return 1
            if time.monotonic() > deadline:
                self.say("launch", f"error: {', '.join(missing)} did not come up within "
                         f"{self.opts.ready_timeout_s:.0f} s")
                return 1
            time.sleep(0.1)
        return 0

    def _supervise(self) -> int:
        while not self.signals.wait(self.stopping, 0.1):
            now = time.monotonic()
            for c in self.children:
                if c.proc is None or c.proc.poll() is None:
                    continue
                if c.restart_at is None:
                    code = c.proc.returncode
                    if c.restarts >= self.opts.max_restarts:
                        self.say("launch", f"error: {c.entry.name} exited with code {code} after "
                                 f"{c.restarts} restarts; giving up and stopping the stack")
                        return 1
                    backoff = min(BACKOFF_MAX_S, BACKOFF_START_S * 2 ** c.restarts)
                    c.restart_at = now + backoff
                    self.say("launch", f"{c.entry.name} exited with code {code}; restarting in "
                             f"{backoff:.1f} s (restart {c.restarts + 1}/{self.opts.max_restarts})")
                elif now >= c.restart_at:
                    c.restarts += 1
                    c.restart_at = None
                    self._start(c)
        return 0

    def stop(self) -> None:
        self.stopping.set()
        self.say("launch", "stopping the stack")
        for c in self.children:
            self._signal(c, signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for c in self.children:
            if c.proc is None:
                continue
            try:
                c.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.say("launch", f"{c.entry.name} did not stop within {STOP_GRACE_S:.0f} s; "
                         "killing it")
                self._signal(c, signal.SIGKILL)
                c.proc.wait(timeout=5)
        for c in self.children:
            if c.reader is not None:
                c.reader.join(timeout=1)
        if self._pose_sub is not None:
            try:
                self._pose_sub.undeclare()
            except Exception:
                pass
            self._pose_sub = None
        if self.session is not None:
            try:
                self.session.close()
            except Exception:
                pass
            self.session = None
            self.say("launch", "stopped")
