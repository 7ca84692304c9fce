"""The EKF's motion and observation models: Jacobians against central finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from common.geometry import wrap_angle
from services.localization import models

EPS = 1e-6
TOL = 1e-6


def _f(state: np.ndarray, v: float, w: float, dt: float) -> np.ndarray:
    return np.array(models.motion(*state, v, w, dt))


def _h(state: np.ndarray, lx: float, ly: float) -> np.ndarray:
    return np.array(models.observe(*state, lx, ly))


def _central_difference(fn, state: np.ndarray, angle_rows: tuple[int, ...]) -> np.ndarray:
    """d fn / d state by central differences; rows that are angles difference through wrap."""
    cols = []
    for j in range(3):
        step = np.zeros(3)
        step[j] = EPS
        diff = fn(state + step) - fn(state - step)
        for i in angle_rows:
            diff[i] = wrap_angle(diff[i])
        cols.append(diff / (2 * EPS))
    return np.column_stack(cols)


def _random_states(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-3, 3, n),
                            rng.uniform(-math.pi, math.pi, n)])


def test_motion_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(11)
    for state in _random_states(1, 200):
        v, w, dt = rng.uniform(-0.22, 0.22), rng.uniform(-2.84, 2.84), rng.uniform(0.001, 1.0)
        a = models.motion_jacobian(state[2], v, dt)
        fd = _central_difference(lambda s: _f(s, v, w, dt), state, angle_rows=(2,))
        np.testing.assert_allclose(a, fd, atol=TOL, rtol=0)


def test_motion_jacobian_across_the_heading_wrap() -> None:
    for gamma in (math.pi - 1e-7, -math.pi + 1e-7, math.pi):
        state = np.array([0.3, -0.2, gamma])
        a = models.motion_jacobian(gamma, 0.2, 0.5)
        fd = _central_difference(lambda s: _f(s, 0.2, 1.0, 0.5), state, angle_rows=(2,))
        np.testing.assert_allclose(a, fd, atol=TOL, rtol=0)


def test_motion_is_the_unicycle_euler_step() -> None:
    x, y, g = models.motion(1.0, 2.0, math.pi / 2, 0.2, 1.0, 2.0)
    assert (x, y) == pytest.approx((1.0, 2.4), abs=1e-12)
    assert g == pytest.approx(math.pi / 2 + 2.0 - 2 * math.pi)  # wrapped into (-pi, pi]


def test_observation_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(12)
    for state in _random_states(2, 300):
        lx, ly = rng.uniform(-4, 4, 2)
        if math.hypot(lx - state[0], ly - state[1]) < 0.2:
            continue
        h = models.observation_jacobian(state[0], state[1], lx, ly)
        fd = _central_difference(lambda s: _h(s, lx, ly), state, angle_rows=(1,))
        np.testing.assert_allclose(h, fd, atol=TOL, rtol=0)


@pytest.mark.parametrize("offset", [1e-3, 1e-7, 0.0, -1e-7, -1e-3])
def test_observation_jacobian_near_bearing_pi(offset: float) -> None:
    # The landmark straight behind the robot: the bearing sits on the +-pi seam, where a
    # finite difference (and the filter's residual) must wrap.
    state = np.array([1.0, 0.5, 0.0])
    ang = math.pi + offset
    lx, ly = 1.0 + 2.0 * math.cos(ang), 0.5 + 2.0 * math.sin(ang)
    r, b = models.observe(*state, lx, ly)
    assert abs(abs(b) - math.pi) <= abs(offset) + 1e-12
    h = models.observation_jacobian(state[0], state[1], lx, ly)
    fd = _central_difference(lambda s: _h(s, lx, ly), state, angle_rows=(1,))
    np.testing.assert_allclose(h, fd, atol=TOL, rtol=0)


def test_bearing_is_the_landmark_in_the_robot_frame_not_the_papers_reverse() -> None:
    # A landmark 1 m straight ahead of a robot facing +y is at bearing 0; one to its left
    # at +pi/2. The paper's atan2(y - y_l, x - x_l) - gamma would say pi and -pi/2.
    r, b = models.observe(0.0, 0.0, math.pi / 2, 0.0, 1.0)
    assert (r, b) == pytest.approx((1.0, 0.0), abs=1e-12)
    _, b_left = models.observe(0.0, 0.0, math.pi / 2, -1.0, 0.0)
    assert b_left == pytest.approx(math.pi / 2, abs=1e-12)


def test_process_noise_is_w_sigma_wt_and_grows_with_motion() -> None:
    b, k, floor = 0.16, 2e-5, 1e-8
    gamma, dt = 0.7, 0.02
    cases = [(0.0, 0.0), (0.05, 0.2), (0.22, 2.0)]
    q = [models.process_noise(gamma, *models.wheel_travel_variances(v, w, dt, b, k, floor), b)
         for v, w in cases]
    c, s = math.cos(gamma), math.sin(gamma)
    wj = np.array([[c / 2, c / 2], [s / 2, s / 2], [1 / b, -1 / b]])
    var_r, var_l = models.wheel_travel_variances(0.22, 2.0, dt, b, k, floor)
    np.testing.assert_allclose(q[2], wj @ np.diag([var_r, var_l]) @ wj.T, atol=1e-18)
    for qi in q:
        np.testing.assert_array_equal(qi, qi.T)
        assert np.linalg.eigvalsh(qi).min() >= -1e-18
    traces = [np.trace(qi) for qi in q]
    assert 0 < traces[0] < traces[1] < traces[2]


def test_wheel_travel_variances_grow_with_the_distance_each_wheel_rolls() -> None:
    b, k = 0.16, 2e-5
    # Turning on the spot at w: both wheels roll |w| b/2 dt.
    var_r, var_l = models.wheel_travel_variances(0.0, 1.0, 0.5, b, k, 0.0)
    assert var_r == pytest.approx(k * 0.08 * 0.5) and var_l == pytest.approx(var_r)
    # Pivoting about the left wheel: only the right one rolls.
    var_r, var_l = models.wheel_travel_variances(0.08, 1.0, 1.0, b, k, 0.0)
    assert var_r == pytest.approx(k * 0.16) and var_l == pytest.approx(0.0, abs=1e-20)


def test_process_noise_matches_monte_carlo_of_wheel_errors() -> None:
    # Push independent wheel-travel errors through the motion model f; the sample covariance
    # of the resulting pose must match Q (to first order, which is exact for a small step).
    rng = np.random.default_rng(5)
    b, k, floor, v, w, dt, gamma = 0.16, 2e-5, 1e-8, 0.15, 1.5, 0.02, -2.5
    var_r, var_l = models.wheel_travel_variances(v, w, dt, b, k, floor)
    q = models.process_noise(gamma, var_r, var_l, b)
    e = rng.standard_normal((200_000, 2)) * np.sqrt([var_r, var_l])
    d_r, d_l = (v + w * b / 2) * dt + e[:, 0], (v - w * b / 2) * dt + e[:, 1]
    ds, dg = (d_r + d_l) / 2, (d_r - d_l) / b
    poses = np.column_stack([ds * math.cos(gamma), ds * math.sin(gamma), dg])
    np.testing.assert_allclose(np.cov(poses.T), q, rtol=0.02, atol=1e-3 * np.abs(q).max())


@pytest.mark.parametrize("p", [0.9, 0.95, 0.99, 0.999])
def test_gate_threshold_is_the_chi_square_2dof_quantile(p: float) -> None:
    assert models.gate_threshold(p) == pytest.approx(chi2.ppf(p, 2), rel=1e-12)
