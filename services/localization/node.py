"""The localization node: wires `core.Localizer` to the navstack keys.

Listens to ``<ns>/odom`` (predict, then publish ``<ns>/pose``), ``<ns>/landmarks`` (update),
``<ns>/landmark_map`` (a `get` at start, then kept current from the key) and
``<ns>/initialpose`` (re-initialise). Time comes from the message stamps only.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from common import messages as m
from common.cli_args import pose_triple
from common.runtime import DropLog, Service, ServiceSpec
from services.localization.config import LocalizationConfig
from services.localization.core import (Localizer, LostEvent, LostKind, Observation,
                                        ObservationReport, OdomOutcome)
from services.localization.odom_gate import GateLimits, GateVerdict, OdometryGate

STATS_PERIOD_S = 10.0
"""Sim seconds between the one-line summaries of what the filter fused and rejected."""


class LocalizationNode:
    def __init__(self, svc: Service[LocalizationConfig]) -> None:
        self.svc = svc
        self.cfg = cfg = svc.config
        self.keys = keys = svc.keys
        self.log = svc.log
        self.loc = Localizer(cfg)
        self._drops = DropLog(svc.log, per_s=5)
        self._gate_drops = DropLog(svc.log, per_s=1)
        self.gate = OdometryGate(gate_limits(cfg))
        self._unknown_ids: set[int] = set()
        self._next_stats_s: float | None = None
        self._stats_base = ObservationReport()
        self.pose_pub = svc.publisher(keys.pose)
        svc.subscribe(keys.landmark_map, m.LandmarkMap, self._on_landmark_map)
        svc.subscribe(keys.odom, m.Odometry, self._on_odom)
        svc.subscribe(keys.landmarks, m.LandmarkObservations, self._on_landmarks)
        svc.subscribe(keys.initialpose, m.Pose2D, self._on_initialpose)
        self.log.info("initial pose (%.3f, %.3f, %.3f), sigma xy %.3f m, theta %.3f rad; "
                      "wheel noise %.2g m^2/m; landmark sigma %.3f m, %.4f rad; gate p=%.3f",
                      cfg.initial_x_m, cfg.initial_y_m, cfg.initial_theta_rad,
                      cfg.initial_sigma_xy_m, cfg.initial_sigma_theta_rad,
                      cfg.wheel_noise_m2_per_m, cfg.range_sigma_m, cfg.bearing_sigma_rad,
                      cfg.gate_probability)
        if not self._fetch_landmark_map(cfg.landmark_map_timeout_s):
            self.log.info("%s: no landmark map yet; dead-reckoning until one arrives",
                          keys.landmark_map)
            svc.spawn(self._keep_fetching_landmark_map, name="landmark-map-get")

    # -- landmark map ----------------------------------------------------------------------------

    def _fetch_landmark_map(self, timeout_s: float) -> bool:
        msg = self.svc.get(self.keys.landmark_map, m.LandmarkMap, timeout_s=timeout_s)
        if msg is None:
            return False
        with self.svc.lock:
            if self.loc.landmarks is None:     # the subscription may have been faster
                self._on_landmark_map(msg)
        return self.loc.landmarks is not None

    def _keep_fetching_landmark_map(self) -> None:
        # I/O retry only (the latched map may have been published before we subscribed).
        while self.loc.landmarks is None and not self.svc.stopping.wait(1.0):
            self._fetch_landmark_map(1.0)

    def _on_landmark_map(self, msg: m.LandmarkMap) -> None:
        ids = [lm.id for lm in msg.landmarks]
        if len(set(ids)) != len(ids):
            dup = sorted({i for i in ids if ids.count(i) > 1})
            self.log.warning("%s: dropped landmark map: duplicate id(s) %s", self.keys.landmark_map,
                             dup)
            return
        first = self.loc.landmarks is None
        self.loc.set_landmark_map({lm.id: (lm.x, lm.y) for lm in msg.landmarks})
        self._unknown_ids.clear()
        self.log.info("%s: %s landmark map with %d landmarks", self.keys.landmark_map,
                      "got the" if first else "updated the", len(ids))

    # -- inputs ----------------------------------------------------------------------------------

    def _on_odom(self, msg: m.Odometry) -> None:
        key = self.keys.odom
        verdict, why = self.gate.check(msg)
        if verdict.dropped:
            self._gate_drops.dropped(key, f"{why} (odometry gate: {self._gate_counts()})")
            return
        if verdict is GateVerdict.REANCHORED:
            self.log.warning("%s: odometry gate re-anchored at stamp %.3f on %d plausible "
                             "messages in a row (the previous reference was not followed)",
                             key, msg.stamp, self.cfg.odom_reanchor_count)
        before = self.loc.stamp
        before_obs = self._snapshot()
        outcome = self.loc.on_odom(msg.stamp, msg.v, msg.w)
        if outcome is OdomOutcome.CLAMPED:
            self.log.warning("%s: %.3f s since the last odometry (%.3f -> %.3f); predicted over "
                             "max_dt_s = %.3f s only", key, msg.stamp - (before or msg.stamp),
                             before or msg.stamp, msg.stamp, self.cfg.max_dt_s)
        elif outcome is OdomOutcome.RESTARTED:
            self.log.warning("%s: stamp went back from %.3f to %.3f s: the sim restarted; "
                             "re-anchored time, keeping the estimate", key, before, msg.stamp)
        elif outcome in (OdomOutcome.DUPLICATE, OdomOutcome.OUT_OF_ORDER):
            self._drops.dropped(key, f"skipped {outcome.value.replace('_', '-')} stamp "
                                     f"{msg.stamp:.3f} (filter at {before:.3f})")
        elif outcome is OdomOutcome.NON_FINITE:
            self.log.warning("%s: skipped v=%.3g, w=%.3g at %.3f: the step would not be finite",
                             key, msg.v, msg.w, msg.stamp)
        self._note_fused(self._diff(before_obs))
        self._log_events()
        if outcome.publishes:
            self._publish()
            self._maybe_log_stats(msg.stamp)

    def _gate_counts(self) -> str:
        d = self.gate.dropped
        return f"{d[GateVerdict.JUMP]} pose jumps, {d[GateVerdict.TWIST]} twists dropped so far"

    def _on_landmarks(self, msg: m.LandmarkObservations) -> None:
        report = self.loc.on_landmarks(
            msg.stamp, [Observation(o.id, o.range, o.bearing) for o in msg.observations])
        self._note_fused(report)
        self._log_events()

    def _log_events(self) -> None:
        """One line per change of the lost state (the core reports each once)."""
        for e in self.loc.take_events():
            self.log.warning("%s", describe(e, self.cfg))

    def _on_initialpose(self, msg: m.Pose2D) -> None:
        self.loc.reset(msg.x, msg.y, msg.theta)
        self.log.info("%s: re-initialised at (%.3f, %.3f, %.3f)", self.keys.initialpose,
                      msg.x, msg.y, msg.theta)
        self._publish(msg.stamp if self.loc.stamp is None else self.loc.stamp)

    # -- outputs ---------------------------------------------------------------------------------

    def _publish(self, stamp: float | None = None) -> None:
        stamp = self.loc.stamp if stamp is None else stamp
        x, y, theta = self.loc.pose
        cov = self.loc.covariance
        cov = 0.5 * (cov + cov.T)
        if stamp is None or not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)
                                 and np.isfinite(cov).all()):
            self.log.error("%s: not publishing a non-finite estimate", self.keys.pose)
            return
        self.pose_pub.put(m.PoseWithCovariance(stamp=stamp, x=x, y=y, theta=theta, cov=cov))

    def _snapshot(self) -> tuple[int, ...]:
        o = self.loc.counters.observations
        return (o.accepted, o.rejected, o.degenerate, o.invalid, o.stale,
                len(o.unknown_ids))

    def _diff(self, before: tuple[int, ...]) -> ObservationReport:
        o = self.loc.counters.observations
        return ObservationReport(accepted=o.accepted - before[0], rejected=o.rejected - before[1],
                                 degenerate=o.degenerate - before[2],
                                 invalid=o.invalid - before[3], stale=o.stale - before[4],
                                 unknown_ids=o.unknown_ids[before[5]:])

    def _note_fused(self, report: ObservationReport) -> None:
        key = self.keys.landmarks
        new = sorted(set(report.unknown_ids) - self._unknown_ids)
        if new:
            self._unknown_ids.update(new)
            if self.loc.landmarks is None:
                self.log.warning("%s: no landmark map yet; observations not used", key)
            else:
                self.log.warning("%s: landmark id(s) %s not in the landmark map; ignored", key, new)
        if report.invalid:
            self._drops.dropped(key, f"{report.invalid} observation(s) with a range <= 0")

    def _maybe_log_stats(self, stamp: float) -> None:
        if self._next_stats_s is None or stamp < self._next_stats_s - 2 * STATS_PERIOD_S:
            self._next_stats_s = stamp + STATS_PERIOD_S
            return
        if stamp < self._next_stats_s:
            return
        self._next_stats_s = stamp + STATS_PERIOD_S
        o, b = self.loc.counters.observations, self._stats_base
        cov = self.loc.covariance
        self.log.info("t=%.1f s: fused %d observations, gated out %d, stale %d; "
                      "sigma xy %.3f m, theta %.2f deg", stamp, o.accepted - b.accepted,
                      o.rejected - b.rejected, o.stale - b.stale,
                      math.sqrt(max(cov[0, 0] + cov[1, 1], 0.0)),
                      math.degrees(math.sqrt(max(cov[2, 2], 0.0))))
        self._stats_base = ObservationReport(accepted=o.accepted, rejected=o.rejected,
                                             stale=o.stale)


def describe(e: LostEvent, cfg: LocalizationConfig) -> str:
    """The log line of a lost-state change."""
    x, y, th = e.pose_before
    if e.kind is LostKind.LOST:
        return (f"t={e.stamp:.2f} s: estimate lost: the gate rejected the landmarks in {e.streak} "
                f"scans in a row (>= {cfg.lost_after_scans} over >= {cfg.lost_after_s:g} s) at "
                f"({x:.3f}, {y:.3f}, {th:.3f}); relocalising from the landmarks in view")
    if e.kind is LostKind.REGAINED:
        return (f"t={e.stamp:.2f} s: landmarks accepted again at ({x:.3f}, {y:.3f}, {th:.3f}); "
                f"estimate kept (no consistent fix was found while lost)")
    nx, ny, nth = e.pose_after
    fix = e.fix
    fit = "" if fix is None else f"; fix chi2 {fix.chi2:.1f} on {fix.dof} dof"
    return (f"t={e.stamp:.2f} s: relocalised from ({x:.3f}, {y:.3f}, {th:.3f}) to "
            f"({nx:.3f}, {ny:.3f}, {nth:.3f}), a jump of {math.hypot(nx - x, ny - y):.3f} m and "
            f"{abs(math.remainder(nth - th, math.tau)):.3f} rad{fit}")


def gate_limits(cfg: LocalizationConfig) -> GateLimits:
    """The odometry gate's bounds: the profile's [robot] limits times the margin."""
    k = cfg.odom_speed_margin
    return GateLimits(max_speed_mps=k * cfg.robot.max_linear_mps,
                      max_turn_radps=k * cfg.robot.max_angular_radps,
                      slack_m=cfg.odom_slack_m, slack_rad=cfg.odom_slack_rad,
                      reanchor_count=cfg.odom_reanchor_count,
                      restart_backjump_s=cfg.restart_backjump_s)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--initial-pose", type=pose_triple, default=None, metavar="X,Y,THETA",
                        help="start pose (m, m, rad); overrides [localization] initial_*")


def overrides(args: argparse.Namespace) -> dict[str, Any]:
    if args.initial_pose is None:
        return {}
    x, y, theta = args.initial_pose
    return {"initial_x_m": x, "initial_y_m": y, "initial_theta_rad": theta}


SPEC = ServiceSpec("localization", LocalizationConfig, LocalizationNode,
                   add_arguments=add_arguments, overrides=overrides,
                   description="EKF localization: odometry + landmarks -> <ns>/pose")
