"""The controller's path-following algorithms, by name: a small interface and a registry.

As Nav2's ``nav2_core::Controller::computeVelocityCommands(pose, velocity, plan)``, an algorithm
answers one question on every control tick: the velocity (v, w) that follows this path from this
pose. Everything a follower needs besides (the stale-pose watchdog and its outage failure,
carrying a lagging pose forward, the robot's progress along the path, the goal check and the
final alignment to goal_theta, the no-progress failure, the collision stop and the `blocked`
report, the acceleration limits) sits in `services.controller.core.PathFollower`, outside the
algorithm, so a new controller reuses all of it.

Adding a controller (docs/controller.md, "Adding a controller"): one module in
``services/controller/`` that calls ``register("name", params=NameConfig)`` on a factory
``(ControllerConfig, NameConfig) -> Controller``, plus its tests; the profile's
``[controller] algorithm`` may then name it, and its own parameters (a frozen dataclass, validated
once) sit in ``[controller.name]``. The registry imports every module of the package
(`common.plugins`), so nothing else changes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from common.plugins import Registry, UnknownName

if TYPE_CHECKING:
    from services.controller.config import ControllerConfig
    from services.controller.path import PolylinePath


@dataclass(frozen=True)
class TrackingInput:
    """What an algorithm sees on one tick (sim time; map frame unless said otherwise)."""

    pose: tuple[float, float, float]
    """(x, y, theta), carried forward to `stamp` when the estimate lags."""
    stamp: float
    path: PolylinePath
    progress_m: float
    """Arc length of the robot's projection on the path (it only moves forward)."""
    remaining_m: float
    """Distance left to the goal along the path (at least the straight-line distance)."""
    velocity: tuple[float, float]
    """The last command sent (v m/s, w rad/s)."""
    scan_points: np.ndarray | None
    """Recent lidar returns [k, 2] in the robot frame, or None when no recent scan."""


@dataclass(frozen=True)
class Proposal:
    """An algorithm's answer: the velocity it wants, what it is doing and why."""

    v: float
    w: float
    rotating: bool = False
    """Turning in place (reported as FollowState ``rotating``)."""
    reason: str = ""


class Controller(Protocol):
    """A path-following algorithm; one instance follows one path at a time."""

    def set_path(self, path: PolylinePath, same_goal: bool) -> None:
        """A new path; `same_goal` when it replaces the path of the goal being followed."""

    def reset(self) -> None:
        """Forget the path (stop, preemption)."""

    def compute(self, tick: TrackingInput) -> Proposal:
        """The velocity for this tick (before the collision stop and acceleration limits)."""


Factory = Callable[["ControllerConfig", Any], Controller]
"""``(config, params) -> Controller``: `params` is the algorithm's own table (None without)."""
UnknownController = UnknownName


@dataclass(frozen=True)
class Entry:
    factory: Factory
    params: type | None = None
    """The frozen dataclass of the algorithm's own parameters, ``[controller.<name>]``."""


_REGISTRY: Registry[Entry] = Registry("controller", "services.controller")


def register(name: str, params: type | None = None) -> Callable[[Factory], Factory]:
    """Register a controller factory (a class taking the config and its params does) under
    `name`, with `params` the dataclass of its ``[controller.<name>]`` table."""

    def add(factory: Factory) -> Factory:
        _REGISTRY.add(name, Entry(factory, params))
        return factory

    return add


def unregister(name: str) -> None:
    _REGISTRY.remove(name)


def names() -> tuple[str, ...]:
    return _REGISTRY.names()


def params_classes() -> dict[str, type | None]:
    """Each registered controller's parameter class (None: it has none), by name."""
    return {name: entry.params for name, entry in _REGISTRY.entries().items()}


def create(name: str, config: ControllerConfig) -> Controller:
    """A new instance of the controller registered as `name` (`UnknownController` otherwise),
    given its own parameters from `config` (their defaults when the profile set none)."""
    entry = _REGISTRY.get(name)
    params = config.tables.get(name)
    if params is None and entry.params is not None:
        params = entry.params()
    return entry.factory(config, params)
