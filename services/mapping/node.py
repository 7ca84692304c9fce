"""The mapping node: scans and poses in, the occupancy grid out, over Zenoh.

Listens to ``<ns>/scan`` (LaserScan), ``<ns>/pose`` (PoseWithCovariance, the EKF) and
``<ns>/clock``. Publishes ``<ns>/map`` (OccupancyGrid, every 1 / ``publish_rate_hz`` s of sim
time and once as soon as the first scan is in) and answers `get` on ``<ns>/map`` with the latest
grid; publishes ``<ns>/mapping/correction`` (Pose2D: the scan-matching correction dx, dy,
dtheta applied to each scan, stamped with the scan; a navstack extension, docs/mapping.md).

* **Pose at the scan's stamp.** Poses are kept for ``pose_buffer_s``; a scan is inserted at the
  pose interpolated between the two poses around its stamp, or the nearest one within
  ``max_pose_gap_s``. A scan newer than every pose waits for the next pose (the EKF may lag
  the scan by a step); one older than the whole buffer is skipped.
* **One worker.** Callbacks only record (under ``svc.lock``); one worker thread owns the core
  (match, insert, build the grid) and publishes, holding no lock. When scans come faster than
  the worker inserts them (a high real-time factor on a busy machine), the newest wins and the
  skipped ones are counted in the report.
* **Report.** Every ``report_period_s`` of sim time, one log line: scans inserted and matched,
  mean and max correction, timings, map size, known area.
* **Bad input.** Undecodable messages are dropped by the runtime, and so is a scan whose ranges
  and angle fields do not make a scan (LaserScan's own validation: no beams, a bad increment,
  range limits not 0 < range_min < range_max), with one log line naming the key.
"""

from __future__ import annotations

import bisect
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from common import messages as m
from common.geometry import Pose, wrap_angle
from common.gridops import distance_transform
from common.runtime import DropLog, Service, ServiceSpec
from services.mapping.config import MappingConfig
from services.mapping.core import Mapper, MatchResult, ScanError

def interpolate_pose(stamps: list[float], poses: list[Pose], stamp: float,
                     max_gap_s: float) -> Pose | None:
    """The pose at `stamp` from time-sorted samples: linear between the two around it (angle
    along the short way), else the nearest within `max_gap_s`, else None."""
    if not stamps:
        return None
    i = bisect.bisect_left(stamps, stamp)
    if i < len(stamps) and stamps[i] == stamp:
        return poses[i]
    if 0 < i < len(stamps):
        t0, t1 = stamps[i - 1], stamps[i]
        if t1 - t0 <= 2 * max_gap_s:
            a = (stamp - t0) / (t1 - t0)
            (x0, y0, th0), (x1, y1, th1) = poses[i - 1], poses[i]
            return (x0 + a * (x1 - x0), y0 + a * (y1 - y0),
                    wrap_angle(th0 + a * wrap_angle(th1 - th0)))
    j = min(range(max(i - 1, 0), min(i + 1, len(stamps))), key=lambda k: abs(stamps[k] - stamp))
    if abs(stamps[j] - stamp) <= max_gap_s:
        return poses[j]
    return None


def _reason_kind(reason: str) -> str:
    """A short name for why a scan went in unmatched (for the report's counts)."""
    for needle, kind in (("returns", "few returns"), ("occupied cells", "sparse map"),
                         ("score", "low score")):
        if needle in reason:
            return kind
    return reason


@dataclass
class _Stats:
    scans: int = 0
    matched: int = 0
    corrections_m: list[float] = field(default_factory=list)
    corrections_rad: list[float] = field(default_factory=list)
    insert_ms: list[float] = field(default_factory=list)
    skipped_busy: int = 0
    skipped_no_pose: int = 0
    unmatched_reasons: dict[str, int] = field(default_factory=dict)


class MappingNode:
    def __init__(self, svc: Service[MappingConfig]) -> None:
        self.svc = svc
        self.cfg = cfg = svc.config
        keys = svc.keys
        distance_transform(np.zeros((4, 4), bool))  # load the compiled EDT before going alive
        self.mapper = Mapper(cfg)
        self.map_pub = svc.publisher(keys.map, reliable=True)
        self.correction_pub = svc.publisher(svc.keys.mapping_correction)
        # shared with the worker, under svc.lock
        self.stamps: deque[float] = deque()
        self.poses: deque[Pose] = deque()
        self.pending: m.LaserScan | None = None
        self.publish_due: float | None = None
        self.latest_grid: m.OccupancyGrid | None = None
        self.stats = _Stats()
        self.wake = threading.Event()
        self._last_report: float | None = None
        self._published_first = False
        self._last_scan_stamp: float | None = None
        self._drops = DropLog(svc.log, per_s=1)

        svc.subscribe(keys.scan, m.LaserScan, self._on_scan)
        svc.subscribe(keys.pose, m.PoseWithCovariance, self._on_pose)
        svc.queryable(keys.map, lambda: self.latest_grid)
        svc.every(1.0 / cfg.publish_rate_hz, self._on_publish_tick)
        svc.spawn(self._worker, name="mapping-worker")

    # -- callbacks (under svc.lock) ------------------------------------------------------------

    def _on_scan(self, scan: m.LaserScan) -> None:
        # An unusable scan (no beams, bad angles or range limits) never gets here: LaserScan's
        # own validation makes it a MessageError that the runtime drops and logs.
        if self.pending is not None:
            self.stats.skipped_busy += 1
        self.pending = scan
        self.wake.set()

    def _on_pose(self, pose: m.PoseWithCovariance) -> None:
        if self.stamps and pose.stamp + 1.0 < self.stamps[-1]:
            self.svc.log.warning("%s: pose stamp went back from %.2f to %.2f s (sim restart?): "
                                 "pose history cleared", self.svc.keys.pose, self.stamps[-1],
                                 pose.stamp)
            self.stamps.clear()
            self.poses.clear()
        if self.stamps and pose.stamp <= self.stamps[-1]:
            return
        self.stamps.append(pose.stamp)
        self.poses.append((pose.x, pose.y, pose.theta))
        while self.stamps and self.stamps[0] < pose.stamp - self.cfg.pose_buffer_s:
            self.stamps.popleft()
            self.poses.popleft()
        if self.pending is not None:
            self.wake.set()

    def _on_publish_tick(self, stamp: float) -> None:
        self.publish_due = stamp
        self.wake.set()

    # -- the worker ----------------------------------------------------------------------------

    def _take(self) -> tuple[m.LaserScan, Pose] | None:
        """The pending scan and its pose, when both are there (under svc.lock)."""
        scan = self.pending
        if scan is None:
            return None
        stamps = list(self.stamps)
        pose = interpolate_pose(stamps, list(self.poses), scan.stamp, self.cfg.max_pose_gap_s)
        if pose is not None:
            self.pending = None
            return scan, pose
        if stamps and scan.stamp < stamps[0] - self.cfg.max_pose_gap_s:
            self.pending = None
            self.stats.skipped_no_pose += 1
            self._drops.dropped(self.svc.keys.scan,
                                f"scan at {scan.stamp:.2f} s is older than every pose "
                                f"buffered ({stamps[0]:.2f}..{stamps[-1]:.2f} s): skipped")
        return None  # waits for a pose at or after its stamp

    def _worker(self) -> None:
        svc = self.svc
        while not svc.stopping.is_set():
            self.wake.wait(0.2)
            self.wake.clear()
            with svc.lock:
                job = self._take()
                due, self.publish_due = self.publish_due, None
            if job is not None:
                self._insert(*job)
            if job is not None and not self._published_first:
                self._published_first = True
                due = due if due is not None else job[0].stamp
            if due is not None and self.mapper.map.scans > 0:
                self._publish()

    def _insert(self, scan: m.LaserScan, pose: Pose) -> None:
        n = len(scan.ranges)
        angles = scan.angle_min + scan.angle_increment * np.arange(n)
        started = time.perf_counter()
        try:
            result = self.mapper.add_scan(scan.ranges, angles, pose, scan.range_min,
                                          scan.range_max)
        except ScanError as exc:
            self._drops.dropped(self.svc.keys.scan, str(exc))
            return
        elapsed_ms = (time.perf_counter() - started) * 1e3
        self._last_scan_stamp = scan.stamp
        dx, dy, dth = result.correction(pose)
        self.correction_pub.put(m.Pose2D(stamp=scan.stamp, x=dx, y=dy, theta=dth))
        self._account(scan.stamp, result, math.hypot(dx, dy), abs(dth), elapsed_ms)

    def _account(self, stamp: float, result: MatchResult, dxy: float, dth: float,
                 elapsed_ms: float) -> None:
        st = self.stats
        st.scans += 1
        st.insert_ms.append(elapsed_ms)
        if result.matched:
            st.matched += 1
            st.corrections_m.append(dxy)
            st.corrections_rad.append(dth)
        else:
            key = _reason_kind(result.reason)
            st.unmatched_reasons[key] = st.unmatched_reasons.get(key, 0) + 1
        if self._last_report is None:
            self._last_report = stamp
        if stamp - self._last_report >= self.cfg.report_period_s:
            self._report(stamp)
            self._last_report = stamp
            self.stats = _Stats()

    def _report(self, stamp: float) -> None:
        st = self.stats
        mp = self.mapper.map
        grid = mp.classes()
        known_m2 = float((grid == 0).sum()) * mp.resolution ** 2
        if st.corrections_m:
            corr = (f"correction mean {np.mean(st.corrections_m):.3f} m / "
                    f"{math.degrees(float(np.mean(st.corrections_rad))):.2f} deg, max "
                    f"{np.max(st.corrections_m):.3f} m / "
                    f"{math.degrees(float(np.max(st.corrections_rad))):.2f} deg")
        else:
            corr = "no correction"
        unmatched = ", ".join(f"{k}: {v}" for k, v in sorted(st.unmatched_reasons.items()))
        self.svc.log.info(
            "[%.1f s] %d scans inserted (%d matched; %s)%s; %.1f ms per scan (mean); skipped "
            "%d (busy) %d (no pose); map %d x %d cells, %.1f m^2 known free",
            stamp, st.scans, st.matched, corr, f"; unmatched: {unmatched}" if unmatched else "",
            float(np.mean(st.insert_ms)) if st.insert_ms else 0.0, st.skipped_busy,
            st.skipped_no_pose, grid.shape[1], grid.shape[0], known_m2)

    def _publish(self) -> None:
        grid = self.mapper.to_grid(self._last_scan_stamp or 0.0)
        with self.svc.lock:
            self.latest_grid = grid
        self.map_pub.put(grid)


SPEC = ServiceSpec("mapping", MappingConfig, MappingNode,
                   description="occupancy-grid mapping (log-odds, scan-to-map matching): "
                               "<ns>/scan + <ns>/pose in, <ns>/map out")
