"""EKF localization core: filterpy's ExtendedKalmanFilter with the models of `models`.

Two layers, both pure (numpy and filterpy only; no Zenoh, no threads, no clock):

* `PoseFilter`: the filter algebra on the state [x, y, gamma]. ``predict(v, w, dt)`` sets
  filterpy's ``F`` (= A) and ``Q`` for the step and runs ``ExtendedKalmanFilter.predict``, whose
  ``predict_x`` we override with the nonlinear motion model f(x, u) (filterpy's default is the
  linear ``F x + B u``). ``update(landmark, range, bearing)`` gates one observation by its
  Mahalanobis distance ``d2 = y^T S^-1 y`` (chi-square, 2 dof) and passes it to
  ``ExtendedKalmanFilter.update`` with ``residual=`` wrapping the bearing residual to (-pi, pi]
  (filterpy's default residual is a plain subtraction). filterpy's update uses the Joseph form
  ``P = (I - KH) P (I - KH)^T + K R K^T``. Updates are sequential, one landmark at a time:
  with independent measurement noise that equals one stacked update for a linear model (the
  EKF relinearises in between, which only helps), and each observation is gated on its own.
* `Localizer`: what the node feeds it, with time as an argument. Predict on each odometry
  message over the dt between stamps (skip dt <= 0 and out-of-order stamps, clamp gaps longer
  than ``max_dt_s``, re-anchor when stamps jump back as after a sim restart); match
  observations to the landmark map by id; an observation stamped after the filter's time waits
  for the odometry that reaches its stamp, so the filter predicts exactly to the observation
  time, updates, then predicts on to the odometry stamp; one that arrives late is inserted at
  its stamp into a short history of odometry steps, which is replayed. When the gate has
  rejected the observations for a while (the robot moved without its odometry seeing it), the
  estimate is declared lost and re-initialised at the pose the observations fix
  (`services.localization.relocalize`).

The maths of the models and their Jacobians is in `services.localization.models`.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from common.geometry import wrap_angle
from services.localization import models
from services.localization.config import LocalizationConfig
from services.localization.relocalize import AGREE_M, AGREE_RAD, LostDetector, PoseFix, fit_pose

MIN_RANGE_M = 1e-3
"""A landmark predicted closer than this gives no usable bearing (H is singular): skip it."""
MAX_PENDING_SCANS = 8
"""Observation batches waiting for odometry to reach their stamp; older ones are dropped."""


class UnicycleEKF(ExtendedKalmanFilter):
    """filterpy's EKF whose state prediction is the nonlinear unicycle step f(x, u).

    ``predict(u)`` with ``u = (v_mps, w_radps, dt_s)``: filterpy then propagates
    ``P = F P F^T + Q`` with the ``F`` and ``Q`` the caller set for this step.
    """

    def predict_x(self, u: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        v, w, dt = u
        x = self.x
        x[0, 0], x[1, 0], x[2, 0] = models.motion(x[0, 0], x[1, 0], x[2, 0], v, w, dt)


def _finite(x: np.ndarray, P: np.ndarray) -> bool:
    """Whether the belief is all finite (a NaN or inf anywhere in P makes its sum non-finite)."""
    return (math.isfinite(x[0, 0]) and math.isfinite(x[1, 0]) and math.isfinite(x[2, 0])
            and math.isfinite(P.sum()))


def _given(_x: np.ndarray, value: np.ndarray) -> np.ndarray:
    """HJacobian / Hx for filterpy: return the H or h(x) already computed at this x for gating."""
    return value


def _wrapped_residual(z: np.ndarray, hx: np.ndarray) -> np.ndarray:
    """z - h(x) with the bearing residual wrapped to (-pi, pi]."""
    y = z - hx
    y[1, 0] = wrap_angle(y[1, 0])
    return y


class Verdict(enum.Enum):
    ACCEPTED = "accepted"
    REJECTED = "rejected"          # failed the Mahalanobis gate: an outlier
    DEGENERATE = "degenerate"      # landmark on top of the robot, or S not positive definite


class PoseFilter:
    """The EKF on [x, y, gamma]: predict with measured (v, w), update with range-bearing."""

    def __init__(self, config: LocalizationConfig, x: float | None = None,
                 y: float | None = None, theta: float | None = None) -> None:
        self.config = config
        self.gate_d2 = models.gate_threshold(config.gate_probability)
        self.ekf = UnicycleEKF(dim_x=3, dim_z=2)
        self.ekf.R = np.diag([config.range_sigma_m ** 2, config.bearing_sigma_rad ** 2])
        self._P0 = np.diag([config.initial_sigma_xy_m ** 2, config.initial_sigma_xy_m ** 2,
                            config.initial_sigma_theta_rad ** 2])
        self._H = np.empty((2, 3))
        self._hx = np.empty((2, 1))
        self._z = np.empty((2, 1))
        self.last_d2 = math.nan
        self.reset(config.initial_x_m if x is None else x,
                   config.initial_y_m if y is None else y,
                   config.initial_theta_rad if theta is None else theta)

    def reset(self, x: float, y: float, theta: float, cov: np.ndarray | None = None) -> None:
        """Re-initialise the belief at (x, y, theta) with `cov` (default: the configured P0)."""
        self.ekf.x = np.array([[x], [y], [wrap_angle(theta)]], dtype=float)
        self.ekf.P = np.array(self._P0 if cov is None else cov, dtype=float)

    # -- the two steps --------------------------------------------------------------------------

    def predict(self, v_mps: float, w_radps: float, dt_s: float) -> bool:
        """Propagate the belief by (v, w) over dt; False (belief untouched) if it went non-finite."""
        ekf, cfg = self.ekf, self.config
        gamma = ekf.x[2, 0]
        x_before, p_before = ekf.x.copy(), ekf.P
        models.motion_jacobian(gamma, v_mps, dt_s, out=ekf.F)
        var_r, var_l = models.wheel_travel_variances(
            v_mps, w_radps, dt_s, cfg.robot.wheel_separation_m, cfg.wheel_noise_m2_per_m,
            cfg.wheel_noise_floor_m2_per_s)
        models.process_noise(gamma, var_r, var_l, cfg.robot.wheel_separation_m, out=ekf.Q)
        ekf.predict(u=(v_mps, w_radps, dt_s))
        if not _finite(ekf.x, ekf.P):
            ekf.x, ekf.P = x_before, p_before
            return False
        return True

    def update(self, x_l: float, y_l: float, range_m: float, bearing_rad: float) -> Verdict:
        """Fuse one range-bearing observation of the landmark at (x_l, y_l), if it passes the gate.

        The gate: ``d2 = y^T S^-1 y <= chi2_2(p)`` with ``y = [r - r_hat, wrap(b - b_hat)]`` and
        ``S = H P H^T + R``; `last_d2` keeps the value for the caller.
        """
        ekf = self.ekf
        x, y, gamma = ekf.x[0, 0], ekf.x[1, 0], ekf.x[2, 0]
        r_hat, b_hat = models.observe(x, y, gamma, x_l, y_l)
        if r_hat < MIN_RANGE_M:
            return Verdict.DEGENERATE
        H = models.observation_jacobian(x, y, x_l, y_l, out=self._H)
        S = H @ ekf.P @ H.T + ekf.R
        e0, e1 = range_m - r_hat, wrap_angle(bearing_rad - b_hat)
        det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
        if not (det > 0.0 and S[0, 0] > 0.0):
            return Verdict.DEGENERATE
        # y^T S^-1 y for a 2x2 S, in closed form.
        d2 = (S[1, 1] * e0 * e0 - (S[0, 1] + S[1, 0]) * e0 * e1 + S[0, 0] * e1 * e1) / det
        self.last_d2 = d2
        if not d2 <= self.gate_d2:
            return Verdict.REJECTED
        self._z[0, 0], self._z[1, 0] = range_m, bearing_rad
        self._hx[0, 0], self._hx[1, 0] = r_hat, b_hat
        x_before, p_before = ekf.x, ekf.P
        ekf.update(self._z, _given, _given, args=(H,), hx_args=(self._hx,),
                   residual=_wrapped_residual)
        ekf.x[2, 0] = wrap_angle(ekf.x[2, 0])
        ekf.P = 0.5 * (ekf.P + ekf.P.T)
        if not _finite(ekf.x, ekf.P):
            ekf.x, ekf.P = x_before, p_before
            return Verdict.DEGENERATE
        return Verdict.ACCEPTED

    # -- the belief ------------------------------------------------------------------------------

    @property
    def pose(self) -> tuple[float, float, float]:
        x = self.ekf.x
        return float(x[0, 0]), float(x[1, 0]), float(x[2, 0])

    @property
    def covariance(self) -> np.ndarray:
        """A copy of P (3x3 over x, y, theta)."""
        return self.ekf.P.copy()


class OdomOutcome(enum.Enum):
    FIRST = "first"                # the first stamp: time anchored, nothing to integrate yet
    PREDICTED = "predicted"
    CLAMPED = "clamped"            # a gap longer than max_dt_s: predicted over max_dt_s only
    RESTARTED = "restarted"        # stamps jumped back (sim restart): time re-anchored
    DUPLICATE = "duplicate"        # dt == 0: skipped
    OUT_OF_ORDER = "out_of_order"  # dt < 0: skipped
    NON_FINITE = "non_finite"      # the step would have produced NaN/inf: skipped

    @property
    def publishes(self) -> bool:
        """Whether the node publishes a pose after this outcome."""
        return self in (OdomOutcome.FIRST, OdomOutcome.PREDICTED, OdomOutcome.CLAMPED,
                        OdomOutcome.RESTARTED)


@dataclass
class Observation:
    """One range-bearing observation of landmark `id` (robot frame)."""

    id: int
    range_m: float
    bearing_rad: float


@dataclass
class ObservationReport:
    """What became of one batch of observations (counts), as the node logs it."""

    accepted: int = 0
    rejected: int = 0
    degenerate: int = 0
    invalid: int = 0               # range <= 0
    stale: int = 0                 # stamped too long before the filter's time
    pending: int = 0               # waiting for odometry to reach their stamp
    unknown_ids: list[int] = field(default_factory=list)

    def add(self, other: ObservationReport) -> None:
        self.accepted += other.accepted
        self.rejected += other.rejected
        self.degenerate += other.degenerate
        self.invalid += other.invalid
        self.stale += other.stale
        self.pending += other.pending
        # Distinct ids only, so the running totals stay bounded.
        self.unknown_ids.extend(i for i in dict.fromkeys(other.unknown_ids)
                                if i not in self.unknown_ids)


@dataclass
class Counters:
    """Running totals since start (the node logs them periodically)."""

    predicts: int = 0
    skipped_odom: int = 0
    clamped: int = 0
    observations: ObservationReport = field(default_factory=ObservationReport)


class LostKind(enum.Enum):
    LOST = "lost"                  # the gate has rejected the observations for a while
    RELOCALIZED = "relocalized"    # re-initialised at the pose the observations fix
    REGAINED = "regained"          # the gate accepts observations again without a reset


@dataclass(frozen=True)
class LostEvent:
    """A change of the lost state, for the node to log once."""

    kind: LostKind
    stamp: float                             # of the batch that caused it
    streak: int                              # inconsistent batches in a row at that point
    pose_before: tuple[float, float, float]
    pose_after: tuple[float, float, float]
    fix: PoseFix | None = None


@dataclass
class _Step:
    """One odometry step of the history: the inputs over (previous stamp, stamp], the batches
    fused inside it (in stamp order) and the belief at its end, so it can be replayed."""

    stamp: float
    v_mps: float
    w_radps: float
    dt_s: float                    # dt integrated: 0 for a base step, max_dt_s when clamped
    clamped: bool = False
    scans: list[tuple[float, list[Observation]]] = field(default_factory=list)
    x: np.ndarray | None = None
    P: np.ndarray | None = None


class Localizer:
    """The localization service's logic: odometry stamps, landmark map, late observations.

    It keeps the last `max_observation_age_s` of odometry steps with the belief after each
    (like robot_localization's ``history_length``). An observation stamped inside that window
    but before the current belief (it arrived late) is inserted at its own time and the steps
    after it are replayed; one stamped after the belief waits for the odometry that reaches it.
    """

    def __init__(self, config: LocalizationConfig) -> None:
        self.config = config
        self.filter = PoseFilter(config)
        self.landmarks: dict[int, tuple[float, float]] | None = None
        self.stamp: float | None = None
        """The time of the current belief (the last odometry stamp integrated)."""
        self._pending: list[tuple[float, list[Observation]]] = []
        self._history: list[_Step] = []
        self.counters = Counters()
        self.detector = LostDetector(config.relocalize_min_landmarks, config.lost_rejected_share,
                                     config.lost_after_scans, config.lost_after_s)
        self.lost = False
        """Whether the estimate is declared lost (and a fix is being looked for)."""
        self.events: list[LostEvent] = []
        """Lost / relocalized / regained events not yet taken by the caller (`take_events`)."""
        self.relocalizations = 0
        self._agreeing: list[tuple[float, float, float]] = []
        """Two-landmark fixes in a row that agree (carried to the filter's time), until
        `relocalize_confirm_fixes` of them make one usable."""

    def set_landmark_map(self, landmarks: Mapping[int, tuple[float, float]]) -> None:
        self.landmarks = {int(i): (float(x), float(y)) for i, (x, y) in landmarks.items()}

    def reset(self, x: float, y: float, theta: float) -> None:
        """Re-initialise at (x, y, theta) with the configured covariance; time is kept.

        Nothing before a reset is replayed: the history restarts from the new belief.
        """
        self.filter.reset(x, y, theta)
        self._pending.clear()
        self._history.clear()
        self.detector.clear()
        self.lost = False
        self._agreeing.clear()
        if self.stamp is not None:
            self._history.append(self._snapshot(_Step(self.stamp, 0.0, 0.0, 0.0)))

    # -- odometry ------------------------------------------------------------------------------

    def on_odom(self, stamp: float, v_mps: float, w_radps: float) -> OdomOutcome:
        """Predict from the last odometry stamp to `stamp` with the measured (v, w).

        (v, w) are what the encoders measured over the interval ending at `stamp`, so they drive
        the whole interval; pending observations inside it are fused at their own stamps.
        """
        cfg = self.config
        if self.stamp is None:
            step = _Step(stamp, v_mps, w_radps, 0.0, clamped=True,
                         scans=self._take_pending(stamp, young_only=True))
            outcome = OdomOutcome.FIRST
        else:
            dt = stamp - self.stamp
            if dt < -cfg.restart_backjump_s:
                self.stamp = stamp
                self._pending.clear()
                self._history = [self._snapshot(_Step(stamp, 0.0, 0.0, 0.0))]
                return OdomOutcome.RESTARTED
            if dt < 0.0:
                self.counters.skipped_odom += 1
                return OdomOutcome.OUT_OF_ORDER
            if dt == 0.0:
                self.counters.skipped_odom += 1
                return OdomOutcome.DUPLICATE
            clamped = dt > cfg.max_dt_s
            step = _Step(stamp, v_mps, w_radps, min(dt, cfg.max_dt_s), clamped=clamped,
                         scans=self._take_pending(stamp, young_only=clamped))
            outcome = OdomOutcome.CLAMPED if clamped else OdomOutcome.PREDICTED
        x_before, p_before = self.filter.ekf.x.copy(), self.filter.ekf.P.copy()
        reports = {id(batch): ObservationReport() for _, batch in step.scans}
        if not self._run(step, self.stamp, reports):
            self.filter.ekf.x, self.filter.ekf.P = x_before, p_before
            self.counters.skipped_odom += 1
            self.counters.observations.stale += sum(len(b) for _, b in step.scans)
            return OdomOutcome.NON_FINITE
        for r in reports.values():
            self.counters.observations.add(r)
        self.stamp = stamp
        self._history.append(step)
        self._trim()
        for obs_stamp, batch in step.scans:
            self._track(obs_stamp, batch, reports[id(batch)])
        if outcome is not OdomOutcome.FIRST:
            self.counters.predicts += 1
        if outcome is OdomOutcome.CLAMPED:
            self.counters.clamped += 1
        return outcome

    def _take_pending(self, stamp: float, young_only: bool) -> list[tuple[float, list[Observation]]]:
        """Remove and return the pending batches stamped at or before `stamp`, in stamp order.

        With `young_only` (first stamp, clamped gap: their time cannot be placed exactly) only
        batches at most `max_observation_age_s` old are kept; the rest count as stale.
        """
        due = sorted((p for p in self._pending if p[0] <= stamp), key=lambda p: p[0])
        if not due:
            return []
        self._pending = [p for p in self._pending if p[0] > stamp]
        if young_only:
            old = [p for p in due if stamp - p[0] > self.config.max_observation_age_s]
            self.counters.observations.stale += sum(len(b) for _, b in old)
            due = [p for p in due if stamp - p[0] <= self.config.max_observation_age_s]
        return due

    def _run(self, step: _Step, t_prev: float | None,
             reports: dict[int, ObservationReport]) -> bool:
        """Advance the filter through one step from its belief at `t_prev`; snapshot the end.

        Batches inside the step are fused at their own stamps (predict to each, fuse, go on);
        in a first or clamped step, whose timing is not exact, at its end. A batch's verdicts go
        to ``reports[id(batch)]`` when present (a replay does not count old batches twice).
        """
        f = self.filter
        if step.clamped:
            if step.dt_s > 0 and not f.predict(step.v_mps, step.w_radps, step.dt_s):
                return False
            for _, batch in step.scans:
                self._fuse(batch, reports.get(id(batch)))
        else:
            t = step.stamp if t_prev is None else t_prev
            for obs_stamp, batch in step.scans:
                if obs_stamp > t:
                    if not f.predict(step.v_mps, step.w_radps, obs_stamp - t):
                        return False
                    t = obs_stamp
                self._fuse(batch, reports.get(id(batch)))
            if step.stamp > t and not f.predict(step.v_mps, step.w_radps, step.stamp - t):
                return False
        self._snapshot(step)
        return True

    def _snapshot(self, step: _Step) -> _Step:
        step.x, step.P = self.filter.ekf.x.copy(), self.filter.ekf.P.copy()
        return step

    def _trim(self) -> None:
        """Keep one step at or before (now - max_observation_age_s) as the replay base."""
        assert self.stamp is not None, "trimmed before the first odometry"
        horizon = self.stamp - self.config.max_observation_age_s
        while len(self._history) >= 2 and self._history[1].stamp <= horizon:
            self._history.pop(0)

    # -- observations --------------------------------------------------------------------------

    def on_landmarks(self, stamp: float, observations: Iterable[Observation]
                     ) -> ObservationReport:
        """Fuse a batch of observations stamped `stamp`: now, at its own time in the recent past
        (replaying what came after), or later when odometry reaches it."""
        batch = list(observations)
        report = ObservationReport()
        if self.stamp is None or stamp > self.stamp:
            self._pending.append((stamp, batch))
            report.pending = len(batch)
            if len(self._pending) > MAX_PENDING_SCANS:
                _, dropped = self._pending.pop(0)
                report.stale += len(dropped)
        elif stamp == self.stamp:
            self._fuse(batch, report)
            last = self._history[-1]
            last.scans.append((stamp, batch))
            self._snapshot(last)
        elif (self.stamp - stamp > self.config.max_observation_age_s
              or not self._replay(stamp, batch, report)):
            report.stale = len(batch)
        self.counters.observations.add(ObservationReport(
            accepted=report.accepted, rejected=report.rejected, degenerate=report.degenerate,
            invalid=report.invalid, stale=report.stale, unknown_ids=list(report.unknown_ids)))
        if not (report.pending or report.stale):
            self._track(stamp, batch, report)
        return report

    def _replay(self, stamp: float, batch: list[Observation], report: ObservationReport) -> bool:
        """Insert a late batch into the step that contains `stamp` and replay from there.

        False (nothing changed) when the history does not reach back that far.
        """
        hist = self._history
        j = next((i for i in range(1, len(hist)) if hist[i - 1].stamp < stamp <= hist[i].stamp),
                 None)
        if j is None:
            return False
        f = self.filter
        saved = [(st.x, st.P) for st in hist[j:]]
        x_now, p_now = f.ekf.x, f.ekf.P
        scans_before = list(hist[j].scans)
        at = sum(1 for s, _ in hist[j].scans if s <= stamp)
        hist[j].scans.insert(at, (stamp, batch))
        base = hist[j - 1]
        assert base.x is not None and base.P is not None, "history steps are snapshotted"
        f.ekf.x, f.ekf.P = base.x.copy(), base.P.copy()
        for i in range(j, len(hist)):
            if not self._run(hist[i], hist[i - 1].stamp, {id(batch): report}):
                # Leave everything as it was before the late batch.
                f.ekf.x, f.ekf.P = x_now, p_now
                hist[j].scans = scans_before
                for st, (x, P) in zip(hist[j:], saved):
                    st.x, st.P = x, P
                report.accepted = report.rejected = 0
                report.degenerate = len(batch)
                return True
        return True

    def _fuse(self, batch: list[Observation], report: ObservationReport | None) -> None:
        if report is None:
            report = ObservationReport()
        for ob in batch:
            if not (ob.range_m > 0.0 and math.isfinite(ob.range_m)
                    and math.isfinite(ob.bearing_rad)):
                report.invalid += 1
                continue
            where = None if self.landmarks is None else self.landmarks.get(ob.id)
            if where is None:
                report.unknown_ids.append(ob.id)
                continue
            verdict = self.filter.update(where[0], where[1], ob.range_m, ob.bearing_rad)
            if verdict is Verdict.ACCEPTED:
                report.accepted += 1
            elif verdict is Verdict.REJECTED:
                report.rejected += 1
            else:
                report.degenerate += 1

    # -- lost estimate ---------------------------------------------------------------------------

    def take_events(self) -> list[LostEvent]:
        """The lost-state changes since the last call (oldest first)."""
        events, self.events = self.events, []
        return events

    def _track(self, stamp: float, batch: list[Observation], report: ObservationReport) -> None:
        """Feed one batch's verdicts (fused once, at its stamp) to the lost detector; while
        lost, try to relocalise from the batch."""
        if not self.config.relocalize:
            return
        lost = self.detector.note(stamp, report.accepted + report.rejected, report.rejected)
        pose = self.filter.pose
        if lost and not self.lost:
            self.lost = True
            self.events.append(LostEvent(LostKind.LOST, stamp, self.detector.streak, pose, pose))
        elif self.lost and not lost and self.detector.streak == 0:
            self.lost = False
            self._agreeing.clear()
            self.events.append(LostEvent(LostKind.REGAINED, stamp, 0, pose, pose))
        if self.lost:
            self._relocalize(stamp, batch)

    def _relocalize(self, stamp: float, batch: list[Observation]) -> None:
        """Re-initialise at the pose `batch` fixes, if it is a consistent fix.

        The fix is at the batch's stamp; the odometry since (at most the history's length, all
        of it rejected-only, so the belief moved by odometry alone) is carried over as the
        belief's own motion, expressed in its frame at that stamp.
        """
        cfg = self.config
        assert self.landmarks is not None and self.stamp is not None, "lost needs a map"
        obs = [(*self.landmarks[o.id], o.range_m, o.bearing_rad) for o in batch
               if o.id in self.landmarks and o.range_m > 0.0 and math.isfinite(o.range_m)
               and math.isfinite(o.bearing_rad)]
        if len(obs) < cfg.relocalize_min_landmarks:
            return
        fix = fit_pose(obs, cfg.range_sigma_m, cfg.bearing_sigma_rad, cfg.gate_probability)
        if fix is None or not fix.consistent:
            self._agreeing.clear()
            return
        then = next((st for st in self._history if st.stamp >= stamp and st.x is not None),
                    None)
        x_now = self.filter.ekf.x
        dx = dy = dth = 0.0
        if then is not None and then.x is not None:
            xs, ys, ths = then.x[0, 0], then.x[1, 0], then.x[2, 0]
            c, s = math.cos(ths), math.sin(ths)
            ex, ey = x_now[0, 0] - xs, x_now[1, 0] - ys
            dx, dy, dth = c * ex + s * ey, -s * ex + c * ey, wrap_angle(x_now[2, 0] - ths)
        c, s = math.cos(fix.theta_rad), math.sin(fix.theta_rad)
        new = (fix.x_m + c * dx - s * dy, fix.y_m + s * dx + c * dy,
               wrap_angle(fix.theta_rad + dth))
        if len(obs) < 3:  # one redundant measurement: wait for fixes in a row to agree
            last = self._agreeing[-1] if self._agreeing else None
            if last is not None and not (
                    math.hypot(new[0] - last[0], new[1] - last[1]) <= AGREE_M
                    and abs(wrap_angle(new[2] - last[2])) <= AGREE_RAD):
                self._agreeing.clear()
            self._agreeing.append(new)
            if len(self._agreeing) < cfg.relocalize_confirm_fixes:
                return
        self._agreeing.clear()
        before = self.filter.pose
        self.filter.reset(*new, cov=fix.cov)
        self._history = [self._snapshot(_Step(self.stamp, 0.0, 0.0, 0.0))]
        streak = self.detector.streak
        self.detector.clear()
        self.lost = False
        self.relocalizations += 1
        self.events.append(LostEvent(LostKind.RELOCALIZED, stamp, streak, before,
                                     self.filter.pose, fix))

    # -- the belief ------------------------------------------------------------------------------

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.filter.pose

    @property
    def covariance(self) -> np.ndarray:
        return self.filter.covariance
