"""Motion and observation models of the localization EKF, with their Jacobians.

State ``x = [x, y, gamma]`` (map frame, metres and radians; gamma counter-clockwise from +x).

Motion model (the paper's unicycle, Euler step over ``dt`` with the *measured* v, w)::

    f(x, u) = [ x + v cos(gamma) dt ]        A = df/dx = [ 1  0  -v sin(gamma) dt ]
              [ y + v sin(gamma) dt ]                    [ 0  1   v cos(gamma) dt ]
              [ gamma + w dt        ]                    [ 0  0   1               ]

Process noise (`process_noise`): the error of the measured (v, w) comes from the two wheel
encoders. Over a step, wheel i (i = r, l) rolls ``d_i = s_i dt`` with rim speed
``s_r = v + w b / 2``, ``s_l = v - w b / 2`` (``b`` the wheel separation); its measured travel
has an independent error whose variance grows with the distance rolled (the odometry error
model of Siegwart et al., as the sim's encoders do) plus a small floor that keeps the filter
humble when the robot stands still::

    sigma_i^2 = k_travel |d_i| + q_floor dt          (m^2; k_travel in m^2/m, q_floor in m^2/s)

The pose moves by ``(d_r + d_l)/2`` along gamma and turns by ``(d_r - d_l)/b``, so with
``W = d f / d(d_r, d_l) = [[c/2, c/2], [s/2, s/2], [1/b, -1/b]]`` (c = cos gamma, s = sin gamma)
the process noise is ``Q = W diag(sigma_r^2, sigma_l^2) W^T``. It grows with |v| and |w| (as the
drift of dead reckoning does) and linearly with dt, and is tiny but non-zero at rest.

Observation model of a landmark at ``(x_l, y_l)``: its range and its bearing *in the robot frame*,
as the sim measures them::

    dx = x_l - x,  dy = y_l - y,  q = dx^2 + dy^2,  r = sqrt(q)

    h(x) = [ r                          ]     H = dh/dx = [ -dx/r    -dy/r     0 ]
           [ atan2(dy, dx) - gamma      ]                 [  dy/q    -dx/q    -1 ]

with the bearing wrapped to (-pi, pi]. Note on the paper: it writes the bearing as
``atan2(y_t - y_l, x_t - x_l) - gamma``, the direction from the landmark to the robot, which is
off by pi from what a sensor on the robot measures. We use ``atan2(y_l - y, x_l - x) - gamma``.
(The two differ by a constant, so their Jacobians happen to coincide; the predicted measurement
does not, and with the paper's form every update would pull the heading by pi.)

Reference: the EKF localisation in Thrun, Burgard, Fox, *Probabilistic Robotics* (2005), ch. 7,
tables 7.2 and 7.3, with the per-wheel noise model of Siegwart, Nourbakhsh, Scaramuzza,
*Introduction to Autonomous Mobile Robots* (2011), sec. 5.2.4.

Every function here is pure numpy on plain floats; the EKF in `core` calls them per step.
"""

from __future__ import annotations

import math

import numpy as np

from common.geometry import wrap_angle


def motion(x: float, y: float, gamma: float, v_mps: float, w_radps: float,
           dt_s: float) -> tuple[float, float, float]:
    """f(x, u): the pose after driving (v, w) for dt from (x, y, gamma); gamma wrapped."""
    return (x + v_mps * math.cos(gamma) * dt_s,
            y + v_mps * math.sin(gamma) * dt_s,
            wrap_angle(gamma + w_radps * dt_s))


def motion_jacobian(gamma: float, v_mps: float, dt_s: float, out: np.ndarray | None = None
                    ) -> np.ndarray:
    """A = df/dx at heading gamma (3x3); written into `out` when given (no allocation)."""
    a = np.eye(3) if out is None else out
    a[0, 2] = -v_mps * math.sin(gamma) * dt_s
    a[1, 2] = v_mps * math.cos(gamma) * dt_s
    return a


def wheel_travel_variances(v_mps: float, w_radps: float, dt_s: float,
                           wheel_separation_m: float, travel_noise_m2_per_m: float,
                           floor_m2_per_s: float) -> tuple[float, float]:
    """(sigma_r^2, sigma_l^2): variances of the two wheels' measured travel over dt (m^2)."""
    half = 0.5 * wheel_separation_m * w_radps
    d_r, d_l = abs(v_mps + half) * dt_s, abs(v_mps - half) * dt_s
    floor = floor_m2_per_s * dt_s
    return travel_noise_m2_per_m * d_r + floor, travel_noise_m2_per_m * d_l + floor


def process_noise(gamma: float, var_r: float, var_l: float, wheel_separation_m: float,
                  out: np.ndarray | None = None) -> np.ndarray:
    """Q = W diag(var_r, var_l) W^T (3x3) at heading gamma."""
    q = np.empty((3, 3)) if out is None else out
    c, s = math.cos(gamma), math.sin(gamma)
    b = wheel_separation_m
    along = 0.25 * (var_r + var_l)
    cross = 0.5 * (var_r - var_l) / b
    q[0, 0] = c * c * along
    q[0, 1] = q[1, 0] = c * s * along
    q[1, 1] = s * s * along
    q[0, 2] = q[2, 0] = c * cross
    q[1, 2] = q[2, 1] = s * cross
    q[2, 2] = (var_r + var_l) / (b * b)
    return q


def observe(x: float, y: float, gamma: float, x_l: float, y_l: float) -> tuple[float, float]:
    """h(x): (range, bearing in the robot frame, wrapped) of landmark (x_l, y_l)."""
    dx, dy = x_l - x, y_l - y
    return math.hypot(dx, dy), wrap_angle(math.atan2(dy, dx) - gamma)


def observation_jacobian(x: float, y: float, x_l: float, y_l: float,
                         out: np.ndarray | None = None) -> np.ndarray:
    """H = dh/dx (2x3) of landmark (x_l, y_l) from (x, y); undefined at range 0."""
    h = np.empty((2, 3)) if out is None else out
    dx, dy = x_l - x, y_l - y
    q = dx * dx + dy * dy
    r = math.sqrt(q)
    h[0, 0], h[0, 1], h[0, 2] = -dx / r, -dy / r, 0.0
    h[1, 0], h[1, 1], h[1, 2] = dy / q, -dx / q, -1.0
    return h


def gate_threshold(probability: float) -> float:
    """Chi-square quantile with 2 degrees of freedom: ``-2 ln(1 - p)`` (9.21 for p = 0.99).

    For 2 dof the chi-square CDF is ``1 - exp(-d2 / 2)``, so the quantile has this closed form.
    """
    return -2.0 * math.log1p(-probability)
