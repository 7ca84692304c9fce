"""Recovery behaviors the navigator asks for on ``<ns>/controller/behavior``: spin, backup, wait.

Pure: numpy only; time enters as the ``stamp`` of each call. Each behavior is judged on the
pose (map frame) and the scan, as Nav2's behavior server runs Spin, BackUp and Wait:

* **spin** `amount` rad (signed: counter-clockwise positive): turn in place, integrating the
  heading change tick by tick (unwrapped, so amounts beyond pi work), with
  w = sign * min(spin_speed, rotate_to_heading(remaining)) so it stops on the amount without
  overshoot; done within ``spin_tolerance_rad``. A disc turning in place sweeps no new ground,
  so the scan check only refuses while returns lie within ``spin_clearance_m`` of the footprint
  (it would rub them).
* **backup** `amount` m: drive straight backwards at ``backup_speed_mps``, slowing over the last
  few centimetres (v = min(speed, 2 /s * remaining), floored), until the distance from where it
  started reaches the amount. Returns behind the footprint within ``stop_margin_m`` end it
  ``failed`` (it never drives into something it can see). With the collision monitor on, a
  moving return that would reach the footprint within ``monitor_approach_horizon_s`` of the
  robot backing at its speed (`time_to_contact`, as the path follower's check) holds it
  still until it has passed; the hold counts toward the time limit (a walker behind it is
  waited for, not backed into).
* **wait** `amount` s of sim time: zero Twist, then done.

A spin or a backup that has not finished within factor * (amount / speed) + margin seconds ends
``failed`` (a wheel stuck, a pose that does not follow), as does a pose outage longer than
``pose_outage_timeout_s``; a stale pose gives a zero Twist at once. ``stop`` is the node's.
"""

from __future__ import annotations

import math

import numpy as np

from common.geometry import wrap_angle
from common.messages import BehaviorKind, FollowPhase
from services.controller.collision_monitor import mover_reason, time_to_contact
from services.controller.config import ControllerConfig
from services.controller.core import (BLOCKED, NO_POSE, POSE_AHEAD_LIMIT_S, Command,
                                      limit_acceleration, rotate_to_heading)
from services.controller.obstacles import collision_imminent

RECOVERING = FollowPhase.RECOVERING.value
SUCCEEDED = FollowPhase.SUCCEEDED.value
FAILED = FollowPhase.FAILED.value
IDLE = FollowPhase.IDLE.value
BACKUP_GAIN_PER_S = 2.0
MIN_BACKUP_SPEED_MPS = 0.02
BACKUP_TOLERANCE_M = 0.005


class BehaviorRunner:
    """Runs one behavior at a time: `start`, then `compute` on every control tick."""

    def __init__(self, config: ControllerConfig) -> None:
        self.cfg = config
        self.monitor = config.monitor_config()
        self.kind: str | None = None
        self.amount = 0.0
        self._clear_progress()

    @property
    def active(self) -> bool:
        return self.kind is not None

    def _clear_progress(self) -> None:
        self._started: float | None = None
        self._last_theta: float | None = None
        self._turned = 0.0
        self._origin: tuple[float, float] | None = None
        self._moved = 0.0
        self._outage_since: float | None = None
        self._v_prev = 0.0
        self._w_prev = 0.0
        self._last_stamp: float | None = None

    def start(self, kind: str, amount: float) -> str | None:
        """Begin `kind` with `amount`; the reason it cannot run (then it does not), or None."""
        self.clear()
        cfg = self.cfg
        if kind not in (BehaviorKind.SPIN, BehaviorKind.BACKUP, BehaviorKind.WAIT):
            return f"unknown behavior {kind!r}: expected spin, backup, wait or stop"
        if not math.isfinite(amount) or abs(amount) > cfg.max_behavior_amount:
            return (f"{kind} amount {amount} is beyond controller.max_behavior_amount "
                    f"({cfg.max_behavior_amount:g})")
        if kind in (BehaviorKind.BACKUP, BehaviorKind.WAIT) and amount < 0.0:
            unit = "m" if kind == BehaviorKind.BACKUP else "s"
            return f"{kind} amount must be >= 0 {unit}, got {amount:g}"
        self.kind, self.amount = str(kind), float(amount)
        return None

    def clear(self) -> None:
        self.kind = None
        self.amount = 0.0
        self._clear_progress()

    def time_limit_s(self) -> float:
        cfg = self.cfg
        if self.kind == BehaviorKind.SPIN:
            nominal = abs(self.amount) / cfg.spin_speed_rps
        elif self.kind == BehaviorKind.BACKUP:
            nominal = self.amount / cfg.backup_speed_mps
        else:
            return math.inf
        return cfg.behavior_time_factor * nominal + cfg.behavior_time_margin_s

    def _end(self, state: str, reason: str) -> Command:
        self.clear()
        return Command(0.0, 0.0, state, reason, 0.0, "stopped")

    def _hold(self, reason: str, mode: str) -> Command:
        self._v_prev = self._w_prev = 0.0
        return Command(0.0, 0.0, RECOVERING, reason, self._left(), mode)

    def _left(self) -> float:
        if self.kind == BehaviorKind.BACKUP:
            return max(self.amount - self._moved, 0.0)
        return 0.0

    def compute(self, pose_xytheta: tuple[float, float, float] | None, stamp: float,
                scan_points_robot_frame: np.ndarray | None = None,
                pose_stamp: float | None = None,
                movers_robot_frame: np.ndarray | None = None) -> Command:
        """The command at sim time `stamp`; `recovering` until `succeeded` or `failed`.
        `movers_robot_frame` ([k, 4]: x, y, vx, vy) are the moving returns the backup waits
        for (module docstring)."""
        cfg = self.cfg
        if self.kind is None:
            return Command(0.0, 0.0, IDLE)
        last, self._last_stamp = self._last_stamp, stamp
        dt = cfg.period_s if last is None or stamp < last else min(stamp - last, 1.0)
        if self._started is None or stamp < self._started:
            self._started = stamp  # first tick (or the sim restarted)
        elapsed = stamp - self._started
        kind, amount = self.kind, self.amount

        if kind == BehaviorKind.WAIT:
            if elapsed >= amount:
                return self._end(SUCCEEDED, f"waited {elapsed:.1f} s")
            return self._hold(f"waiting {amount - elapsed:.1f} s more", "wait")

        if elapsed > self.time_limit_s():
            done = (f"turned {abs(self._turned):.2f} of {abs(amount):.2f} rad"
                    if kind == BehaviorKind.SPIN else f"backed up {self._moved:.2f} of "
                                                      f"{amount:.2f} m")
            return self._end(FAILED, f"{kind} did not finish within {self.time_limit_s():.1f} s "
                                     f"({done})")

        age = math.inf if pose_xytheta is None else (
            0.0 if pose_stamp is None else stamp - pose_stamp)
        if pose_xytheta is None or not (-POSE_AHEAD_LIMIT_S <= age <= cfg.pose_timeout_s):
            if self._outage_since is None:
                self._outage_since = stamp
            outage = stamp - self._outage_since
            if outage >= cfg.pose_outage_timeout_s:
                return self._end(FAILED, f"{kind}: no pose from localization for {outage:.1f} s")
            # _last_theta is kept: the turn made across the gap (the robot brakes at once on a
            # stale pose, so far less than pi) is counted once, by the first fresh pose after it;
            # forgetting it made the spin overshoot by every gap's turn on a loaded machine
            return self._hold(f"{kind}: waiting for a fresh pose", NO_POSE)
        self._outage_since = None
        x, y, th = pose_xytheta

        if kind == BehaviorKind.SPIN:
            if self._last_theta is not None:
                self._turned += wrap_angle(th - self._last_theta)
            self._last_theta = th
            remaining = amount - self._turned
            if abs(remaining) <= cfg.spin_tolerance_rad:
                return self._end(SUCCEEDED, f"spun {self._turned:.2f} rad")
            pts = scan_points_robot_frame
            if pts is not None and len(pts):
                nearest = (float(np.min(np.hypot(pts[:, 0], pts[:, 1])))
                           - cfg.robot.footprint_radius_m)
                if nearest < cfg.spin_clearance_m:
                    return self._end(FAILED, f"cannot spin: an obstacle {max(nearest, 0.0):.2f} "
                                             "m from the footprint")
            w = math.copysign(min(cfg.spin_speed_rps, abs(rotate_to_heading(remaining, cfg))),
                              remaining)
            v, w = limit_acceleration(0.0, w, self._v_prev, self._w_prev, dt, cfg)
            self._v_prev, self._w_prev = v, w
            return Command(v, w, RECOVERING, f"spinning: {abs(remaining):.2f} rad to go", 0.0,
                           "spin")

        # backup
        if self._origin is None:
            self._origin = (x, y)
        self._moved = math.hypot(x - self._origin[0], y - self._origin[1])
        remaining = amount - self._moved
        if remaining <= BACKUP_TOLERANCE_M:
            return self._end(SUCCEEDED, f"backed up {self._moved:.2f} m")
        speed = min(cfg.backup_speed_mps, max(BACKUP_GAIN_PER_S * remaining,
                                              MIN_BACKUP_SPEED_MPS))
        if cfg.collision_monitor:
            # before the static check: a walker passing within its margin is waited for, not a
            # reason to fail
            contact_s = time_to_contact(movers_robot_frame, -speed, self.monitor)
            if contact_s <= self.monitor.approach_horizon_s:
                return self._hold(f"backing up: waiting, {mover_reason(contact_s, -speed)}",
                                  BLOCKED)
        blocked, clearance = collision_imminent(scan_points_robot_frame, -1.0, cfg)
        if blocked:
            return self._end(FAILED, f"cannot back up: an obstacle {max(clearance, 0.0):.2f} m "
                                     f"behind the footprint (after {self._moved:.2f} m)")
        v, w = limit_acceleration(-speed, 0.0, self._v_prev, self._w_prev, dt, cfg)
        self._v_prev, self._w_prev = v, w
        return Command(v, w, RECOVERING, f"backing up: {remaining:.2f} m to go", remaining,
                       "backup")
