"""The navigator's pure helpers: goal checks and legs, the costmap under a path, sim time, the
state file. No Zenoh, no threads; time comes in as sim stamps.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common import grid as gridlib
from common import limits
from common.messages import Goal, OccupancyGrid
from services.navigator.ledger import Leg

MAX_ID_CHARS = 200
"""A goal id longer than this is not an id (nor is one read back from garbage)."""


# -- goals -----------------------------------------------------------------------------------


def legs_of(goal: Goal) -> tuple[Leg, ...]:
    """The targets of a goal in order: its `via` waypoints, then the goal itself."""
    legs = [Leg(float(p[0]), float(p[1]), None if len(p) < 3 or p[2] is None else float(p[2]))
            for p in (goal.via or [])]
    legs.append(Leg(goal.x, goal.y, goal.theta))
    return tuple(legs)


def check_goal(goal: Goal, max_coordinate_m: float) -> str | None:
    """Why a decoded goal cannot be used before any planning (None: it can).

    NaN and +-inf never get here (the codec rejects them); this catches finite coordinates too
    large to mean anything, which would overflow a grid index downstream, and a bad id.
    """
    if goal.id is not None and (not goal.id or len(goal.id) > MAX_ID_CHARS):
        return f"goal id must be 1..{MAX_ID_CHARS} characters, got {len(goal.id)}"
    for i, leg in enumerate(legs_of(goal)):
        what = "goal" if i == len(goal.via or []) else f"via[{i}]"
        if abs(leg.x) > max_coordinate_m or abs(leg.y) > max_coordinate_m:
            return (f"{what} ({leg.x:g}, {leg.y:g}) lies beyond +-{max_coordinate_m:g} m "
                    "(navigator.max_coordinate_m): no map is that large")
    return None


def goal_id_of(payload: bytes, key: str = "tb3/goal") -> str:
    """The `id` of an undecodable goal when one can be read (MessagePack or JSON map), else ""."""
    obj: object = None
    limit = limits.for_key(key)
    try:  # within the goal key's caps, as every decoder (common/limits.py)
        obj = (limits.loads_json(payload, limit) if payload.lstrip()[:1] == b"{"
               else limits.unpack_msgpack(payload, limit))
    except Exception:  # garbage of any kind: no id to read
        return ""
    if isinstance(obj, dict):
        gid = obj.get("id")
        if isinstance(gid, str) and 0 < len(gid) <= MAX_ID_CHARS:
            return gid
    return ""


# -- paths and the costmap -------------------------------------------------------------------


def nearest_index(poses: np.ndarray, x: float, y: float) -> int:
    """Index of the path segment (poses[i] -> poses[i+1]) nearest to (x, y); 0 for one pose."""
    if len(poses) < 2:
        return 0
    a, b = poses[:-1], poses[1:]
    ab = b - a
    denom = np.maximum((ab * ab).sum(axis=1), 1e-12)
    t = np.clip(((np.array([x, y]) - a) * ab).sum(axis=1) / denom, 0.0, 1.0)
    proj = a + ab * t[:, None]
    return int(np.argmin(((proj - (x, y)) ** 2).sum(axis=1)))


def remaining_path(poses: np.ndarray, x: float, y: float) -> np.ndarray:
    """The path ahead of the robot at (x, y): its projection on the path, then the rest."""
    if len(poses) < 2:
        return poses
    i = nearest_index(poses, x, y)
    a, b = poses[i], poses[i + 1]
    ab = b - a
    t = float(np.clip(np.dot((x, y) - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
    return np.vstack([a + t * ab, poses[i + 1:]])


def sample_polyline(poses: np.ndarray, step_m: float) -> np.ndarray:
    """Points along a polyline at most `step_m` apart, both ends included."""
    if len(poses) < 2:
        return np.asarray(poses, dtype=float).reshape(-1, 2)
    out = [poses[:1]]
    for a, b in zip(poses[:-1], poses[1:]):
        n = max(1, int(math.ceil(float(np.hypot(*(b - a))) / step_m)))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + (b - a) * t)
    return np.vstack(out)


def blocked_on_path(costmap: OccupancyGrid, path_ahead: np.ndarray, lethal_cost: int,
                    skip_m: float = 0.0) -> tuple[float, float] | None:
    """The first point of `path_ahead` (beyond `skip_m` of it) on a costmap cell of cost at least
    `lethal_cost` (99 inscribed, 100 lethal), or None. Unknown (-1) and off-map points are
    not obstacles here: the planner decides about those."""
    pts = sample_polyline(np.asarray(path_ahead, dtype=float), costmap.resolution / 2.0)
    if skip_m > 0.0 and len(pts) > 1:
        along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        pts = pts[along >= skip_m]
    if len(pts) == 0:
        return None
    vals = gridlib.values_at(costmap, pts[:, 0], pts[:, 1], outside=gridlib.UNKNOWN)
    hit = np.nonzero(vals >= lethal_cost)[0]
    if len(hit) == 0:
        return None
    return float(pts[hit[0], 0]), float(pts[hit[0], 1])


# -- time ------------------------------------------------------------------------------------


class SimClock:
    """Monotonic seconds of sim time, from `<ns>/clock` stamps.

    ``now_s`` advances by each forward step of the stamps; when the clock goes back (the sim
    restarted at 0) it does not move back, so deadlines and timers set before keep their meaning
    (the time the sim was away does not count, as no sim time passed)."""

    def __init__(self) -> None:
        self.now_s = 0.0
        self.stamp: float | None = None

    def advance(self, stamp: float) -> float:
        if self.stamp is not None and stamp > self.stamp:
            self.now_s += stamp - self.stamp
        self.stamp = stamp
        return self.now_s


# -- the state file --------------------------------------------------------------------------


def default_state_file(ns: str) -> Path:
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in ns)
    return Path(tempfile.gettempdir()) / f"navstack-navigator-{safe}.json"


@dataclass(frozen=True)
class SavedState:
    goal_ids: tuple[str, ...] = ()
    stamp: float = 0.0
    """The sim time of the last transition (the stamp of the `failed` sent after a restart)."""


def save_state(path: Path, state: SavedState) -> None:
    """Write atomically (a crash leaves the old file or the new one, never half of one)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump({"active": list(state.goal_ids), "stamp": state.stamp}, fh)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def load_state(path: Path) -> tuple[SavedState, str]:
    """The saved state and "" , or an empty state and why the file could not be used."""
    try:
        obj = json.loads(path.read_text())
    except FileNotFoundError:
        return SavedState(), ""
    except (OSError, ValueError) as exc:
        return SavedState(), f"{path}: unreadable ({exc}); starting with no goals"
    ids = obj.get("active") if isinstance(obj, dict) else None
    stamp = obj.get("stamp", 0.0) if isinstance(obj, dict) else 0.0
    if (not isinstance(ids, list) or not all(isinstance(i, str) for i in ids)
            or type(stamp) not in (int, float) or not math.isfinite(stamp)):
        return SavedState(), f"{path}: not a navigator state file; starting with no goals"
    return SavedState(tuple(ids), float(stamp)), ""
