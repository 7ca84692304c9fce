"""Moving AI grid benchmark files (Sturtevant 2012): maps and scenarios, for tests and bench.

Map format: ``type octile``, ``height H``, ``width W``, ``map``, then H rows of W characters;
``.`` and ``G`` are passable, ``@ O T S W`` are not. x is the column, y the row, (0, 0) the
top-left corner. Scenario format: ``version 1``, then one tab-separated query a line:
``bucket map width height start_x start_y goal_x goal_y optimal_length`` (8-connected, cardinal
1, diagonal sqrt(2), no corner cutting). Some files have CRLF line endings.

The planner's grid convention puts row 0 at origin_y; a Moving AI map is used as is, row = y, so
(row, col) = (y, x) and the picture is merely mirrored, which no path length notices.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common import grid as gridlib
from common.messages import OccupancyGrid

PASSABLE = frozenset(".G")


@dataclass(frozen=True)
class Scenario:
    bucket: int
    start_x: int
    start_y: int
    goal_x: int
    goal_y: int
    optimal_length: float


def load_map(path: str | Path) -> np.ndarray:
    """The map as a boolean [height, width] array, True where blocked."""
    lines = Path(path).read_text().splitlines()
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip() != "map":
        parts = lines[i].split()
        if len(parts) == 2:
            header[parts[0]] = parts[1]
        i += 1
    h, w = int(header["height"]), int(header["width"])
    rows = [line.rstrip("\r\n") for line in lines[i + 1:i + 1 + h]]
    if len(rows) != h or any(len(r) < w for r in rows):
        raise ValueError(f"{path}: expected {h} rows of {w} characters")
    chars = np.array([list(r[:w]) for r in rows])
    return ~np.isin(chars, list(PASSABLE))


def load_scenarios(path: str | Path) -> list[Scenario]:
    out = []
    for line in Path(path).read_text().splitlines():
        parts = line.strip().split("\t")
        if len(parts) < 9:
            continue  # the "version 1" line
        b, sx, sy, gx, gy = (int(parts[j]) for j in (0, 4, 5, 6, 7))
        out.append(Scenario(b, sx, sy, gx, gy, float(parts[8])))
    return out


def spread(scenarios: list[Scenario], count: int) -> list[Scenario]:
    """`count` scenarios evenly spaced over the file, which is sorted by bucket (so they spread
    over every bucket, short queries to long); all of them if there are fewer."""
    if len(scenarios) <= count:
        return list(scenarios)
    ordered = sorted(scenarios, key=lambda s: s.bucket)
    idx = np.unique(np.linspace(0, len(ordered) - 1, count).round().astype(int))
    return [ordered[j] for j in idx]


def as_grid(blocked: np.ndarray) -> OccupancyGrid:
    """An OccupancyGrid with 1 m cells at the origin: world metres = cell units."""
    return gridlib.make_grid(np.where(blocked, gridlib.OCCUPIED, gridlib.FREE), 1.0, 0.0, 0.0)


MAPS = ("arena", "Berlin_0_256", "maze512-1-0", "random512-10-0", "8room_000")
