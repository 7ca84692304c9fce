"""Lost-estimate detection and relocalisation from known landmarks (pure maths, no I/O).

Why: the filter's Mahalanobis gate protects the estimate from outliers, but it also locks a
wrong estimate in. When the robot moves without its wheels seeing it (a pedestrian shoves it,
it slides, it is carried), the belief is left far off with a small covariance, every
observation fails the gate, and the filter dead-reckons for good. AMCL answers this with
random particles when the observation likelihood collapses (``recovery_alpha_slow/fast``);
with landmarks of known identity the pose can be solved for directly.

**Detection** (`LostDetector`). A batch of observations is *inconsistent* with the belief when
at least ``relocalize_min_landmarks`` of its observations matched the map and at least
``lost_rejected_share`` of them failed the gate. The estimate is *lost* when
``lost_after_scans`` batches in a row are inconsistent and they span at least
``lost_after_s`` of sim time (batch stamps). A batch in which the gate accepts enough (a
consistent one) ends the streak; batches with too few landmarks in view neither extend nor end
it. In normal running a 99 % gate rejects about 1 % of observations, so a streak of even two
inconsistent batches is rare, and ten in a row does not happen; a single outlier never makes
one (its batch-mates pass).

**Relocalisation** (`fit_pose`): each observation ``i`` of landmark ``l_i = (x_i, y_i)`` gives
the landmark in the robot frame, ``q_i = r_i (cos b_i, sin b_i)``, and ``l_i = R(theta) q_i + t``
with ``t = (x, y)``. A closed-form start (the 2-D rigid registration of Umeyama / Kabsch, equal
weights): with centred points ``q'_i = q_i - mean(q)``, ``l'_i = l_i - mean(l)``::

    theta_0 = atan2( sum q'_i x l'_i , sum q'_i . l'_i ),   t_0 = mean(l) - R(theta_0) mean(q)

then Gauss-Newton on the range-bearing residuals weighted by ``R^-1 = diag(1/sigma_r^2,
1/sigma_b^2)`` (the observation model and ``H`` of `models`)::

    e_i = [r_i - r_hat_i, wrap(b_i - b_hat_i)],   I = sum H_i^T R^-1 H_i,
    delta = I^-1 sum H_i^T R^-1 e_i,   x <- x + delta        (until |delta| < 1e-9)

The fit's covariance is ``I^-1`` and its consistency ``chi2 = sum e_i^T R^-1 e_i`` with
``2 n - 3`` degrees of freedom. The fix is used only when ``chi2`` is inside the chi-square
quantile at ``gate_probability`` for those dof: observations that do not agree on any pose
(garbage, a ghost, a wrong association) are not a fix, and the estimate is kept. With ``n = 2``
there is only one redundant measurement, which random observations pass too often, so a fix
from two landmarks is used only once ``relocalize_confirm_fixes`` of them in a row agree
(`AGREE_M`, `AGREE_RAD`); a fix from three or more is used at once.

Reference: Umeyama, *Least-squares estimation of transformation parameters between two point
patterns*, IEEE PAMI 13(4), 1991; Thrun, Burgard, Fox, *Probabilistic Robotics* (2005),
sec. 8.3.5 (AMCL's recovery from global localisation failures).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from common.geometry import wrap_angle
from services.localization import models

AGREE_M = 0.10
AGREE_RAD = 0.10
"""Two fixes (each carried to the filter's time by the odometry since its batch) agree when
they are this close: a few centimetres of the fixes' own noise plus the robot's motion that
odometry got wrong between two batches; garbage fixes land anywhere."""
MAX_ITERATIONS = 20
"""Gauss-Newton iterations of `fit_pose` (it converges in 3-5 from the closed-form start)."""


def chi2_quantile(dof: int, probability: float) -> float:
    """The chi-square quantile with `dof` degrees of freedom at `probability`.

    Exact for 1 dof (``z^2`` at ``(1 + p) / 2``) and 2 dof (``-2 ln(1 - p)``); Wilson-Hilferty
    above, ``k (1 - 2/(9k) + z sqrt(2/(9k)))^3`` (within 1 % for k >= 3 at p = 0.99).
    """
    if dof < 1:
        raise ValueError(f"dof must be >= 1, got {dof}")
    if dof == 1:
        return NormalDist().inv_cdf(0.5 * (1.0 + probability)) ** 2
    if dof == 2:
        return models.gate_threshold(probability)
    z = NormalDist().inv_cdf(probability)
    c = 2.0 / (9.0 * dof)
    return dof * (1.0 - c + z * math.sqrt(c)) ** 3


@dataclass(frozen=True)
class PoseFix:
    """A pose solved from one batch of observations: mean, covariance, consistency."""

    x_m: float
    y_m: float
    theta_rad: float
    cov: np.ndarray          # 3x3, the inverse of the Gauss-Newton information
    chi2: float              # sum of squared normalised residuals at the fix
    dof: int                 # 2 n - 3
    consistent: bool         # chi2 within the quantile at the configured probability


def fit_pose(observations: Sequence[tuple[float, float, float, float]], range_sigma_m: float,
             bearing_sigma_rad: float, probability: float) -> PoseFix | None:
    """Solve (x, y, theta) from >= 2 observations ``(x_l, y_l, range_m, bearing_rad)``.

    None when there are fewer than two, or they do not fix the pose (the information matrix is
    singular, e.g. two landmarks at one place, or a landmark on the robot).
    """
    n = len(observations)
    if n < 2:
        return None
    obs = np.asarray(observations, dtype=float)
    lm, r, b = obs[:, :2], obs[:, 2], obs[:, 3]
    q = np.column_stack((r * np.cos(b), r * np.sin(b)))
    qc, lc = q - q.mean(axis=0), lm - lm.mean(axis=0)
    cross = float(np.sum(qc[:, 0] * lc[:, 1] - qc[:, 1] * lc[:, 0]))
    dot = float(np.sum(qc[:, 0] * lc[:, 0] + qc[:, 1] * lc[:, 1]))
    theta = math.atan2(cross, dot)
    c, s = math.cos(theta), math.sin(theta)
    mq = q.mean(axis=0)
    x = float(lm[:, 0].mean() - (c * mq[0] - s * mq[1]))
    y = float(lm[:, 1].mean() - (s * mq[0] + c * mq[1]))
    w = np.array([1.0 / range_sigma_m ** 2, 1.0 / bearing_sigma_rad ** 2])
    h = np.empty((2, 3))
    for _ in range(MAX_ITERATIONS):
        step_info, grad, _ = _normal_equations(obs, x, y, theta, w, h)
        if step_info is None:
            return None
        try:
            delta = np.linalg.solve(step_info, grad)
        except np.linalg.LinAlgError:
            return None
        x, y, theta = x + float(delta[0]), y + float(delta[1]), wrap_angle(theta + float(delta[2]))
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
            return None
        if float(np.abs(delta).max()) < 1e-9:
            break
    info, _, chi2 = _normal_equations(obs, x, y, theta, w, h)
    if info is None or np.linalg.cond(info) > 1e12:
        return None
    dof = 2 * n - 3
    return PoseFix(x, y, theta, np.linalg.inv(info), chi2, dof,
                   chi2 <= chi2_quantile(dof, probability))


def _normal_equations(obs: np.ndarray, x: float, y: float, theta: float, w: np.ndarray,
                      h: np.ndarray) -> tuple[np.ndarray | None, np.ndarray, float]:
    """(I, g, chi2): ``sum H^T W H``, ``sum H^T W e`` and ``sum e^T W e`` at (x, y, theta)."""
    info = np.zeros((3, 3))
    grad = np.zeros(3)
    chi2 = 0.0
    for x_l, y_l, r, b in obs:
        r_hat, b_hat = models.observe(x, y, theta, x_l, y_l)
        if r_hat < 1e-3:
            return None, grad, math.inf
        models.observation_jacobian(x, y, x_l, y_l, out=h)
        e = np.array([r - r_hat, wrap_angle(b - b_hat)])
        hw = h.T * w
        info += hw @ h
        grad += hw @ e
        chi2 += float(e @ (w * e))
    return info, grad, chi2


class LostDetector:
    """Counts inconsistent batches in a row (see the module docstring); pure state, no clock."""

    def __init__(self, min_landmarks: int, rejected_share: float, after_scans: int,
                 after_s: float) -> None:
        self.min_landmarks = min_landmarks
        self.rejected_share = rejected_share
        self.after_scans = after_scans
        self.after_s = after_s
        self.streak = 0
        self.since_s: float | None = None
        """Stamp of the first inconsistent batch of the current streak."""

    def note(self, stamp_s: float, matched: int, rejected: int) -> bool:
        """Record one batch (`matched` observations gated, `rejected` of them failed); whether
        the estimate is now lost."""
        if matched < self.min_landmarks:
            return self.lost(stamp_s)
        if rejected >= self.rejected_share * matched:
            if self.streak == 0 or self.since_s is None or stamp_s < self.since_s:
                self.since_s = stamp_s
            self.streak += 1
        else:
            self.clear()
        return self.lost(stamp_s)

    def lost(self, stamp_s: float) -> bool:
        return (self.streak >= self.after_scans and self.since_s is not None
                and stamp_s - self.since_s >= self.after_s)

    def clear(self) -> None:
        self.streak = 0
        self.since_s = None
