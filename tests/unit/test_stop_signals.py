"""A stop signal must not deadlock the main thread (common/runtime.py StopSignals).

Python runs a signal handler in the main thread between bytecodes. A handler that calls
`Event.set()` blocks forever when the signal lands while that thread holds the same Event's
lock, as it does inside `Event.wait()`: the process never stops (a launcher did not stop on
SIGTERM under load in session 8 and was killed after 15 s). Each case runs in a child process
that takes the Event's lock (CPython's `Event._cond`, where `wait` holds it), signals itself
and returns: the handler of services and the launcher lets it exit; the naive one hangs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

CHILD = """
import os, signal, sys, threading, time
from common.runtime import StopSignals
stop = threading.Event()
signals = StopSignals()
if sys.argv[1] == "naive":
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
else:
    signals.install()
with stop._cond:                       # where Event.wait() holds it
    os.kill(os.getpid(), signal.SIGTERM)
    for _ in range(1000):              # bytecodes: the handler runs among them, in this thread
        time.sleep(0.0001)
assert signals.wait(stop, 0.0) or sys.argv[1] == "naive", "the signal was not noted"
print("stopped", flush=True)
"""


def run(mode: str, timeout_s: float) -> subprocess.CompletedProcess[str] | None:
    try:
        return subprocess.run([sys.executable, "-c", CHILD, mode], cwd=REPO, text=True,
                              capture_output=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return None


def test_the_stop_handler_takes_no_lock_so_a_signal_inside_event_wait_stops_the_process():
    r = run("signals", 60.0)
    assert r is not None, "StopSignals deadlocked the main thread"
    assert r.returncode == 0 and "stopped" in r.stdout, r.stdout + r.stderr


def test_the_naive_handler_deadlocks_there_which_is_what_the_test_would_catch():
    assert run("naive", 5.0) is None  # Event.set() in the handler blocks on the lock held below it
