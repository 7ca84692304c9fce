"""Plane geometry shared by every service (one home for angle wrapping)."""

from __future__ import annotations

import math

import numpy as np

Pose = tuple[float, float, float]
"""A planar pose (x m, y m, theta rad) as a plain tuple, for cores that need no message."""


def wrap_angle(angle: float) -> float:
    """Normalise an angle in radians to (-pi, pi]."""
    a = math.fmod(angle + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def wrap_angles(angles: np.ndarray) -> np.ndarray:
    """Vectorised `wrap_angle` for numpy arrays: every element to (-pi, pi]."""
    a = np.mod(np.asarray(angles, dtype=float) + np.pi, 2.0 * np.pi)
    a = np.where(a <= 0.0, a + 2.0 * np.pi, a)
    return a - np.pi


def transform_point(x: float, y: float, theta: float, px: float, py: float) -> tuple[float, float]:
    """Map a point (px, py) given in the frame of pose (x, y, theta) to the parent frame."""
    c, s = math.cos(theta), math.sin(theta)
    return x + c * px - s * py, y + s * px + c * py
