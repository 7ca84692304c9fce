"""Configuration of the viz service: the ``[viz]`` table of a stack profile."""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass, field

from common.config import require, require_non_negative, require_one_of, require_positive
from common.robot import RobotModel

LOGGABLE_KEYS: tuple[str, ...] = (
    "clock", "sim/truth", "sim/collision", "odom", "scan", "landmarks", "map", "landmark_map",
    "pose", "initialpose", "goal", "goal/cancel", "path", "cmd_vel", "nav/status", "wheels",
)
"""Every contract key viz understands, as the suffix after ``<ns>/`` (ARCHITECTURE.md)."""
LOGGABLE_KEYS = LOGGABLE_KEYS + ("sim/actors", "costmap", "controller/zones")
"""... and what the map does not show (services.viz.dynamic)."""

SCAN_POSE_SOURCES = ("estimate", "truth")


@dataclass(frozen=True)
class VizConfig:
    """What viz records, where it sends it, and how much it may buffer.

    Sinks (any combination; with none, ``navstack.rrd`` in the working directory):
    ``save_path`` writes a .rrd recording, ``viewer_url`` streams to a running rerun viewer,
    ``serve`` hosts a gRPC server on ``grpc_port`` plus the web viewer on ``web_port``, both bound
    to ``serve_address`` (loopback by default).
    """

    save_path: str = ""
    """Write the recording to this .rrd file (``--save FILE``)."""
    viewer_url: str = ""
    """Stream to a running viewer, e.g. ``rerun+http://127.0.0.1:9876/proxy`` (``--viewer``)."""
    serve: bool = False
    """Host a gRPC server and the web viewer (``--serve``)."""
    serve_address: str = "127.0.0.1"
    """The address ``serve`` binds its gRPC server and web viewer to (``--serve-address``):
    loopback unless told otherwise; ``0.0.0.0`` is every interface, without authentication."""
    grpc_port: int = 9876
    web_port: int = 9090
    application_id: str = "navstack"

    keys: tuple[str, ...] = LOGGABLE_KEYS
    """Which keys to log, as suffixes after ``<ns>/``; the rest are ignored."""
    max_queue_len: int = 4096
    """Bound on small messages waiting for the logging thread; the oldest is dropped beyond it."""
    batch_period_s: float = 0.05
    """The logging thread takes what arrived at most this often (wall time: pacing only, it
    decides how big each batch is, never what is logged): latency to a live viewer."""
    pose_period_s: float = 0.04
    """Log truth, estimate and odometry at most once per this much sim time (0: every one)."""
    trail_min_step_m: float = 0.02
    """A trail gets a new point once the robot moved this far from the last one."""
    trail_max_points: int = 5000
    trail_period_s: float = 0.5
    """Re-log a trail (the whole strip) at most once per this much sim time."""
    history_s: float = 5.0
    """How much pose history (sim time) to keep for matching stamps."""
    match_max_dt_s: float = 0.05
    """Largest stamp gap for which an estimate and a truth pose count as the same instant."""
    scan_pose: str = "estimate"
    """Pose that places the lidar returns in the world: the estimate (as RViz would show them
    through the localization's transform; falls back to truth without one) or the truth."""
    file_chunk_s: float = 1.0
    """When only saving to a file: how long rerun may gather rows into one chunk (bigger chunks,
    smaller file); live sinks keep rerun's default of 0.2 s."""
    flush_timeout_s: float = 1.0
    """How long stopping may wait for the recording to reach its sinks."""
    robot: RobotModel = field(default_factory=RobotModel)
    """The profile's ``[robot]`` table: the footprint drawn (set by the runtime)."""

    def __post_init__(self) -> None:
        for name in ("grpc_port", "web_port"):
            port = getattr(self, name)
            require(0 < port < 65536, f"viz.{name}", f"must be a TCP port, got {port}")
        try:
            ipaddress.ip_address(self.serve_address)
            address_ok = True
        except ValueError:
            address_ok = False
        require(address_ok, "viz.serve_address",
                f"must be an IP address (127.0.0.1, 0.0.0.0, ...), got {self.serve_address!r}")
        require(bool(self.application_id), "viz.application_id", "must not be empty")
        unknown = sorted(set(self.keys) - set(LOGGABLE_KEYS))
        require(not unknown, "viz.keys",
                f"unknown key(s) {', '.join(unknown)}; known: {', '.join(LOGGABLE_KEYS)}")
        require(self.max_queue_len >= 16, "viz.max_queue_len",
                f"must be >= 16, got {self.max_queue_len}")
        require(self.trail_max_points >= 2, "viz.trail_max_points",
                f"must be >= 2, got {self.trail_max_points}")
        require_non_negative(self, "viz", "batch_period_s", "pose_period_s", "trail_min_step_m",
                             "trail_period_s")
        require(self.batch_period_s <= 1.0, "viz.batch_period_s",
                f"must be in [0, 1] s, got {self.batch_period_s}")
        require_positive(self, "viz", "history_s", "match_max_dt_s", "file_chunk_s",
                         "flush_timeout_s")
        require(self.file_chunk_s <= 10.0, "viz.file_chunk_s",
                f"must be in (0, 10] s, got {self.file_chunk_s}")
        require_one_of(self, "viz", "scan_pose", SCAN_POSE_SOURCES)

    @property
    def has_sink(self) -> bool:
        return bool(self.save_path or self.viewer_url or self.serve)
