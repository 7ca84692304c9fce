"""Every message of the navstack contract, typed, and the vocabularies of its fields.

Messages are dataclasses whose type hints say how each field travels and is validated
(``Annotated[np.ndarray, ArraySpec(...)]`` arrays, ``NumbersSpec`` number lists, vocabularies in
``field(metadata=choices(...))``); a ``__post_init__`` checks what the hints cannot say (a grid's
shape, a scan's angles and range limits). The codec that reads those specs lives in
`common.codec`; it is re-exported here, so ``from common import messages as m`` then
``m.encode(msg)``, ``m.decode(m.LaserScan, payload)``, ``m.MessageError`` and ``m.to_dict(msg)``
is all a user needs. docs/messages.md describes every message and the wire format.

User-facing messages (`Goal`, `Cancel`, `Pose2D` for ``initialpose``) also decode from a UTF-8
JSON object, so any Zenoh client can send one: ``{"x": 1.5, "y": -0.5, "theta": 0.0}``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Annotated, Any, ClassVar

import numpy as np

from common.codec import MAX_ARRAY_ELEMENTS as MAX_ARRAY_ELEMENTS
from common.codec import ArraySpec as ArraySpec
from common.codec import MessageError as MessageError
from common.codec import NumbersSpec as NumbersSpec
from common.codec import accept_json
from common.codec import choices as _choices
from common.codec import decode as decode
from common.codec import encode as encode
from common.codec import to_dict as to_dict

# --------------------------------------------------------------------------------------------
# The messages (ARCHITECTURE.md, "Messages")
# --------------------------------------------------------------------------------------------

F4Vector = Annotated[np.ndarray, ArraySpec("<f4", (None,))]
F4Ranges = Annotated[np.ndarray, ArraySpec("<f4", (None,), allow_posinf=True)]
F8Cov3 = Annotated[np.ndarray, ArraySpec("<f8", (3, 3))]
F8Points = Annotated[np.ndarray, ArraySpec("<f8", (None, 2))]
I1Grid = Annotated[np.ndarray, ArraySpec("|i1", (None, None))]

PLANNERS = ("astar", "dijkstra")
"""The planners every planner server registers; a server may register more (a Goal or
PlanRequest naming one it lacks is rejected by the planner, not by the codec)."""
HEURISTICS = ("manhattan", "diagonal", "euclidean")
DEFAULT_PLANNER = "astar"
DEFAULT_HEURISTIC = "diagonal"
"""What a goal naming no planner or heuristic gets, unless the profile's `[planner]` table
(or the `[navigator]` table) says otherwise."""


class NavState(StrEnum):
    """`NavStatus.state`: a goal's life as the navigator owns it (ARCHITECTURE.md)."""

    ACCEPTED = "accepted"
    REJECTED = "rejected"
    PLANNED = "planned"
    NO_PATH = "no_path"
    FOLLOWING = "following"
    RECOVERING = "recovering"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELED = "canceled"

    @property
    def terminal(self) -> bool:
        return self in TERMINAL_STATES


class FollowPhase(StrEnum):
    """`FollowState.state`: what the controller is doing with the path it was given."""

    IDLE = "idle"
    FOLLOWING = "following"
    ROTATING = "rotating"
    BLOCKED = "blocked"
    RECOVERING = "recovering"
    SUCCEEDED = "succeeded"
    FAILED = "failed"


class BehaviorKind(StrEnum):
    """`Behavior.kind`: a recovery motion the navigator asks the controller for."""

    SPIN = "spin"
    BACKUP = "backup"
    WAIT = "wait"
    STOP = "stop"


class PlanFailureState(StrEnum):
    REJECTED = "rejected"
    NO_PATH = "no_path"


class PlanFailureCause(StrEnum):
    """Why a plan failed, for the navigator to choose between waiting and ending the goal."""

    UNKNOWN = ""
    STATIC = "static"
    """The request itself or the static map refuses it: waiting cannot help."""
    OBSTACLES = "obstacles"
    """The obstacle layer alone: on the static map the start and goal are free and connected."""
    NOT_READY = "not_ready"
    """The planner has no map, or no pose, yet."""


NAV_STATES = tuple(s.value for s in NavState)
TERMINAL_STATES = frozenset({NavState.REJECTED, NavState.NO_PATH, NavState.FAILED,
                             NavState.SUCCEEDED, NavState.CANCELED})


PoseTriple = Annotated[tuple, NumbersSpec((3,))]
GoalTriple = Annotated[tuple, NumbersSpec((3,), nullable=frozenset({2}))]
Waypoints = Annotated[list, NumbersSpec((2, 3), nested=True)]


@dataclass
class Clock:
    stamp: float


@dataclass
class Pose2D:
    stamp: float
    x: float
    y: float
    theta: float


@dataclass
class Odometry:
    stamp: float
    x: float
    y: float
    theta: float
    v: float
    w: float


@dataclass
class PoseWithCovariance:
    stamp: float
    x: float
    y: float
    theta: float
    cov: F8Cov3


@dataclass
class Twist:
    stamp: float
    v: float
    w: float


@dataclass
class LaserScan:
    """Beam i points at angle_min + i * angle_increment (robot frame, counter-clockwise);
    +inf: nothing within range_max. The beams span at most one turn."""

    stamp: float
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: F4Ranges

    def __post_init__(self) -> None:
        # What makes a scan usable at all; decode() reports a failure as a MessageError.
        n = len(self.ranges)
        if n == 0:
            raise MessageError("LaserScan.ranges: no beams")
        if not self.angle_increment > 0.0 or self.angle_increment * n > 2.0 * math.pi + 1e-6:
            raise MessageError(f"LaserScan.angle_increment: {self.angle_increment} rad does not "
                               f"make a scan of {n} beams (need 0 < increment, n * increment "
                               "<= 2 pi)")
        if not 0.0 < self.range_min < self.range_max:
            raise MessageError(f"LaserScan.range_min: range limits [{self.range_min}, "
                               f"{self.range_max}] are not usable (need 0 < range_min < "
                               "range_max)")


@dataclass
class LandmarkObservation:
    id: int
    range: float
    bearing: float


@dataclass
class LandmarkObservations:
    stamp: float
    observations: list[LandmarkObservation]


@dataclass
class Landmark:
    id: int
    x: float
    y: float


@dataclass
class LandmarkMap:
    stamp: float
    landmarks: list[Landmark]


@dataclass
class Collision:
    """The robot touched something: the map (``with_ == "map"``) or an actor (its id).

    ``with_`` travels as ``"with"`` (a Python keyword)."""

    stamp: float
    x: float
    y: float
    with_: str = field(default="map", metadata={"wire": "with"})
    robot_speed: float = 0.0
    """The robot's speed at contact (m/s)."""


@dataclass
class Actor:
    id: str
    x: float
    y: float
    theta: float
    radius: float
    vx: float
    vy: float


@dataclass
class Actors:
    """True state of the obstacles the map does not show (tests and viz only)."""

    stamp: float
    actors: list[Actor]


@dataclass
class WheelSample:
    setpoint: float
    """rad/s"""
    measured: float
    """rad/s"""
    effort: float
    """-1..1 of the motor's torque limit"""


@dataclass
class WheelState:
    stamp: float
    left: WheelSample
    right: WheelSample


@dataclass
class OccupancyGrid:
    """A 2D occupancy grid: data[row, col], row 0 at origin_y, -1 unknown, 0 free .. 100 occupied.

    Cell (row, col) covers world x in [origin_x + col*res, origin_x + (col+1)*res) and likewise y.
    Geometry helpers live in `common.grid`.
    """

    stamp: float
    resolution: float
    origin_x: float
    origin_y: float
    width: int
    height: int
    data: I1Grid

    def __post_init__(self) -> None:
        # Keep the declared size honest; decode() reports this as a MessageError.
        if tuple(self.data.shape) != (self.height, self.width):
            raise MessageError(f"OccupancyGrid.data: shape {list(self.data.shape)} does not match "
                               f"height x width {self.height} x {self.width}")
        if not self.resolution > 0.0:
            raise MessageError(f"OccupancyGrid.resolution: must be > 0, got {self.resolution}")


@dataclass
class Goal:
    x: float
    y: float
    theta: float | None = None
    id: str | None = None
    via: Waypoints | None = None
    """Waypoints ``[x, y]`` or ``[x, y, theta]`` visited in order before (x, y)."""
    planner: str | None = None
    heuristic: str | None = field(default=None, metadata=_choices(*HEURISTICS))

    ACCEPTS_JSON: ClassVar[bool] = True


@dataclass
class Cancel:
    id: str | None = None

    ACCEPTS_JSON: ClassVar[bool] = True


@dataclass
class PlanRequest:
    """The query on ``<ns>/planner/plan``; answered with a Path or a PlanFailure."""

    goal_id: str
    goal: GoalTriple
    """[x, y, theta or None]"""
    planner: str
    heuristic: str = field(metadata=_choices(*HEURISTICS))
    start: PoseTriple | None = None
    """[x, y, theta]; absent: the planner's latest pose."""


@dataclass
class PlanFailure:
    goal_id: str
    state: str = field(metadata=_choices(*PlanFailureState))
    reason: str = ""
    cause: str = field(default="", metadata=_choices(*PlanFailureCause))
    """navstack extension (docs/messages.md): `PlanFailureCause`."""


@dataclass
class Path:
    stamp: float
    goal_id: str
    poses: F8Points
    planner: str
    heuristic: str
    expanded: int
    plan_ms: float
    length: float
    cost: float
    goal_theta: float | None = None
    """navstack extension (docs/messages.md): the goal's heading, so the controller can align."""


@dataclass
class MonitorZones:
    """navstack extension (docs/messages.md), on ``<ns>/controller/zones``: the collision
    monitor's stop and slow-down zones as the controller checks them, for viz."""

    stamp: float
    goal_id: str
    stop: F8Points
    """Closed outline of the stop zone, map frame ([n, 2], first point repeated last; [0, 2]:
    no zone, the controller is not following a path)."""
    slow: F8Points
    """Closed outline of the slow-down zone, likewise."""
    zone: str = ""
    """The monitor's last verdict: "stop", "slow", "clear", or "" (none yet)."""


@dataclass
class FollowState:
    stamp: float
    goal_id: str
    state: str = field(metadata=_choices(*FollowPhase))
    reason: str = ""
    distance_remaining: float = 0.0


@dataclass
class Behavior:
    goal_id: str
    kind: str = field(metadata=_choices(*BehaviorKind))
    amount: float = 0.0
    """rad (spin), m (backup) or s (wait); ignored by stop"""

    @property
    def started(self) -> str:
        """The reason of the controller's first `recovering` FollowState for this behavior
        (e.g. "spin 1.5708"), which it reports before anything else about it, a refusal too: a
        navigator that sent it takes the `succeeded` or `failed` after that report as this
        behavior's end, not a late one of the behavior before."""
        return f"{self.kind} {self.amount:g}"


@dataclass
class NavStatus:
    stamp: float
    goal_id: str
    state: str = field(metadata=_choices(*NAV_STATES))
    reason: str = ""
    distance_remaining: float = 0.0
    waypoint: int = 0
    """Index of the leg being driven (0 without via)."""


MESSAGE_TYPES: tuple[type, ...] = (
    Clock, Pose2D, Odometry, PoseWithCovariance, Twist, LaserScan, LandmarkObservations,
    LandmarkMap, Collision, Actors, WheelState, OccupancyGrid, Goal, Cancel, PlanRequest,
    PlanFailure, Path, FollowState, Behavior, NavStatus, MonitorZones,
)
JSON_MESSAGES = frozenset({Goal, Cancel, Pose2D})
accept_json(*JSON_MESSAGES)
