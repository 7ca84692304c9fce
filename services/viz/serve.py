"""``--serve``: the rerun web viewer and its gRPC server, bound to one address (loopback unless
told otherwise).

rerun's Python API binds the web viewer's HTTP server to every interface and takes no address
for it (rerun-io/rerun issue 5882), so viz runs the rerun CLI that ships in the ``rerun-sdk``
wheel, ``rerun --serve-web --bind ADDR --port GRPC --web-viewer-port WEB``, as a child, and
streams to it like to any viewer. The child has its own process group, so a SIGTERM to viz's
group does not cut it off before viz has flushed; viz stops it last, and PR_SET_PDEATHSIG ends it
if viz dies without stopping. The gRPC server (the data) and the web viewer (the page) then listen on ADDR alone.
Neither has authentication: an address other than loopback shows the recording to whoever can
reach it (docs/reliability.md).
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

START_TIMEOUT_S = 15.0
_PR_SET_PDEATHSIG = 1


class ServeError(RuntimeError):
    """The rerun server could not be started (binary missing, port taken, bad address)."""


def rerun_binary() -> Path:
    """The rerun CLI binary of the installed rerun-sdk wheel (``rerun_cli/rerun``)."""
    import rerun_cli

    path = Path(rerun_cli.__file__).resolve().parent / "rerun"
    if not path.exists():
        raise ServeError(f"the rerun CLI is not installed with rerun-sdk (no {path})")
    return path


def connect_host(bind: str) -> str:
    """Where a local client reaches a server bound to `bind` (any address: loopback)."""
    if bind in ("0.0.0.0", "::", ""):
        return "127.0.0.1"
    return f"[{bind}]" if ":" in bind else bind


def _die_with_parent() -> None:  # in the child, between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


def _listening(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        s.settimeout(0.2)
        return s.connect_ex((host.strip("[]"), port)) == 0


class RerunServer:
    """A running ``rerun --serve-web`` bound to `bind`."""

    def __init__(self, bind: str, grpc_port: int, web_port: int, memory_limit: str = "1GiB"
                 ) -> None:
        self.bind = bind
        self.grpc_port = grpc_port
        self.web_port = web_port
        host = connect_host(bind)
        self.grpc_uri = f"rerun+http://{host}:{grpc_port}/proxy"
        self.web_url = f"http://{host}:{web_port}/?url={self.grpc_uri}"
        cmd = [str(rerun_binary()), "--serve-web", "--bind", bind, "--port", str(grpc_port),
               "--web-viewer-port", str(web_port), "--server-memory-limit", memory_limit]
        env = dict(os.environ, RERUN_TELEMETRY_ENABLED=os.environ.get(
            "RERUN_TELEMETRY_ENABLED", "false"))
        self._log = tempfile.TemporaryFile()  # rerun's own log, read only if it fails to start
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self._log,
                                     stderr=subprocess.STDOUT, env=env, start_new_session=True,
                                     preexec_fn=_die_with_parent)
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (_listening(host, grpc_port) and _listening(host, web_port)):
            if self.proc.poll() is not None:
                self._log.seek(0)
                err = self._log.read().decode(errors="replace")
                raise ServeError(f"rerun --serve-web exited with code {self.proc.returncode}: "
                                 f"{err.strip()[-500:]}")
            if time.monotonic() > deadline:
                self.stop()
                raise ServeError(f"rerun --serve-web did not listen on {bind}:{grpc_port} and "
                                 f":{web_port} within {START_TIMEOUT_S:.0f} s")
            time.sleep(0.1)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=2)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=2)
        self._log.close()
