"""The mapping core against ground truth: scans cast by the sim's own lidar model from known
poses in the `house` world, compared with the sim's rasterisation of the same world."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.grid import OCCUPIED_THRESHOLD
from common.messages import OccupancyGrid
from services.mapping.config import MappingConfig
from services.mapping.core import LogOddsMap, Mapper, ScanError, match
from services.mapping.quality import agreement
from common.robot import LidarModel
from services.sim.sensors import Lidar, NumpyCaster
from services.sim.worlds import World, load_world

RANGE_MIN, RANGE_MAX = 0.12, 3.5

# A route through every room of the house (ARCHITECTURE's robot at its spawn first), through
# the doors' centres, clear of the furniture.
ROUTE = [(-4.0, -3.0), (-1.5, -3.0), (-1.1, -1.2), (-3.7, -0.5), (-3.7, 1.5), (-3.2, 2.0),
         (-3.7, 0.0), (-1.1, 0.0), (-1.1, 1.6), (-1.7, 2.2), (-1.1, 0.2), (-0.7, -2.2),
         (0.8, -2.2), (2.5, -1.2), (4.3, -1.2), (4.3, -2.6), (4.3, -1.2), (2.5, -1.0),
         (2.45, 0.5), (3.5, 1.5), (1.5, 2.5), (0.5, 2.0)]


def route_poses(step_m: float = 0.15) -> list[tuple[float, float, float]]:
    out = []
    for (x0, y0), (x1, y1) in zip(ROUTE, ROUTE[1:]):
        d = math.hypot(x1 - x0, y1 - y0)
        th = math.atan2(y1 - y0, x1 - x0)
        n = max(1, int(d / step_m))
        out += [(x0 + i / n * (x1 - x0), y0 + i / n * (y1 - y0), th) for i in range(n)]
    return out


class House:
    def __init__(self) -> None:
        self.world: World = load_world("house")
        self.truth: OccupancyGrid = self.world.occupancy_grid()
        self.caster = NumpyCaster(self.world.polygons, self.world.circles)
        self.lidar = Lidar(LidarModel(), self.caster, np.random.default_rng(1))
        self.poses = route_poses()
        self.scans = [self.lidar.scan(*p) for p in self.poses]
        self.angles = self.lidar.angles


@pytest.fixture(scope="module")
def house() -> House:
    return House()


@pytest.fixture(scope="module")
def plain_map(house: House) -> Mapper:
    """Every scan inserted at its exact pose, no matching."""
    return build(house, MappingConfig(match_enabled=False))[0]


def build(house: House, config: MappingConfig, pose_noise: tuple[float, float] | None = None,
          seed: int = 7) -> tuple[Mapper, list[float]]:
    """Insert every scan; with `pose_noise` (sigma m, sigma rad) the poses given to the mapper
    are perturbed, except the first, which anchors the map frame (as the EKF starts at the
    known spawn). Returns the mapper and each scan's final position error (m)."""
    rng = np.random.default_rng(seed)
    mapper = Mapper(config)
    errors = []
    for i, ((x, y, th), scan) in enumerate(zip(house.poses, house.scans)):
        if pose_noise is not None and i > 0:
            sxy, sth = pose_noise
            prior = (x + rng.normal() * sxy, y + rng.normal() * sxy, th + rng.normal() * sth)
        else:
            prior = (x, y, th)
        result = mapper.add_scan(scan, house.angles, prior, RANGE_MIN, RANGE_MAX)
        errors.append(math.hypot(result.pose[0] - x, result.pose[1] - y))
    return mapper, errors


# -- insertion from known poses -----------------------------------------------------------------

def test_known_poses_reproduce_the_world(house: House, plain_map: Mapper) -> None:
    grid = plain_map.to_grid()
    agree, observed = agreement(house.truth, grid)
    assert observed > 20000, f"only {observed} cells observed along the whole route"
    assert agree >= 0.95, f"{agree:.4f} of {observed} observed cells agree with the ground truth"


def test_every_wall_within_range_appears(house: House, plain_map: Mapper) -> None:
    """For every obstacle the lidar hits from the route (each wall segment, box, circle and
    the shelf separately), the cells its true returns fall in are occupied in the map: all of
    them to within one cell, and most exactly. (Exactly is resolution-limited on curved and
    slanted surfaces: a rim cell that the obstacle barely overlaps is mostly free space, and
    the beams that graze through it clear it.)"""
    grid = plain_map.to_grid()
    shapes = [("polygon", i, NumpyCaster((p,), ())) for i, p in enumerate(house.world.polygons)]
    shapes += [("circle", i, NumpyCaster((), (c,))) for i, c in enumerate(house.world.circles)]
    hits: dict[tuple[str, int], set[tuple[int, int]]] = {}
    depth = 0.001  # just behind the surface: the cell of the obstacle the return lands on
    for x, y, th in house.poses[::3]:
        a = house.angles + th
        all_r = house.caster.cast(x, y, a, RANGE_MAX)
        for kind, i, caster in shapes:
            own = caster.cast(x, y, a, RANGE_MAX)
            with np.errstate(invalid="ignore"):  # inf - inf where neither hits
                mine = np.isfinite(own) & (np.abs(own - all_r) < 1e-9)
            if not mine.any():
                continue
            px = x + (own[mine] + depth) * np.cos(a[mine])
            py = y + (own[mine] + depth) * np.sin(a[mine])
            cells = zip(np.floor((py - grid.origin_y) / grid.resolution).astype(int),
                        np.floor((px - grid.origin_x) / grid.resolution).astype(int))
            hits.setdefault((kind, i), set()).update(cells)
    assert len(hits) == len(shapes), "the route sees every obstacle of the house"
    occ = np.pad(grid.data >= OCCUPIED_THRESHOLD, 1)
    near = np.zeros_like(occ)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            near |= np.roll(np.roll(occ, dr, axis=0), dc, axis=1)
    exact_all, total = 0, 0
    for (kind, i), cells in hits.items():
        rows, cols = np.array(sorted(cells)).T
        exact = occ[rows + 1, cols + 1]
        close = near[rows + 1, cols + 1]
        assert close.mean() >= 0.97, (f"{kind} {i}: only {close.mean():.2f} of the "
                                      f"{len(cells)} cells it was seen in are occupied to "
                                      f"within one cell")
        assert exact.mean() >= 0.7, (f"{kind} {i}: only {exact.mean():.2f} of the "
                                     f"{len(cells)} cells it was seen in are occupied")
        exact_all += int(exact.sum())
        total += len(cells)
    assert exact_all / total >= 0.97, f"{exact_all} of {total} seen wall cells occupied"


def test_pose_noise_scan_matching_restores_agreement(house: House) -> None:
    noise = (0.05, math.radians(3.0))
    plain, plain_err = build(house, MappingConfig(match_enabled=False), noise)
    matched, matched_err = build(house, MappingConfig(match_enabled=True), noise)
    plain_agree, _ = agreement(house.truth, plain.to_grid())
    matched_agree, _ = agreement(house.truth, matched.to_grid())
    assert matched_agree > 0.95, f"with scan matching: {matched_agree:.4f}"
    assert matched_agree > 0.90
    assert plain_agree < matched_agree - 0.03, (f"plain {plain_agree:.4f} vs matched "
                                                f"{matched_agree:.4f}: not measurably below")
    # the correction is real: matched poses are much closer to the truth than the noisy ones
    assert np.mean(matched_err) < 0.5 * np.mean(plain_err), (np.mean(matched_err),
                                                             np.mean(plain_err))


def test_matching_with_exact_poses_does_not_drift(house: House) -> None:
    mapper, errors = build(house, MappingConfig(match_enabled=True))
    assert max(errors) < 0.03, f"scan matching moved an exact pose by {max(errors):.3f} m"
    agree, _ = agreement(house.truth, mapper.to_grid())
    assert agree >= 0.99


def test_match_recovers_a_known_offset(house: House, plain_map: Mapper) -> None:
    mapper = plain_map
    x, y, th = house.poses[40]
    scan = house.scans[40]
    for dx, dy, dth in ((0.08, -0.06, 0.05), (-0.1, 0.04, -0.07), (0.0, 0.12, 0.0)):
        result = match(mapper.map, scan, house.angles, (x + dx, y + dy, th + dth), RANGE_MIN,
                       RANGE_MAX)
        assert result.matched, result.reason
        assert math.hypot(result.pose[0] - x, result.pose[1] - y) < 0.03, (dx, dy, result)
        assert abs(result.pose[2] - th) < math.radians(1.0), (dth, result)
        assert result.score > result.prior_score
        cx, cy, cth = result.correction((x + dx, y + dy, th + dth))
        assert cx == pytest.approx(-dx, abs=0.03) and cy == pytest.approx(-dy, abs=0.03)


def test_match_declines_without_enough_evidence(house: House, plain_map: Mapper) -> None:
    empty = LogOddsMap(MappingConfig())
    res = match(empty, house.scans[0], house.angles, house.poses[0], RANGE_MIN, RANGE_MAX)
    assert not res.matched and "occupied cells" in res.reason
    mapper = plain_map
    few = np.full(len(house.angles), np.inf, np.float32)
    few[:5] = 1.0
    res = match(mapper.map, few, house.angles, house.poses[0], RANGE_MIN, RANGE_MAX)
    assert not res.matched and "returns" in res.reason
    assert res.pose == house.poses[0]


# -- the grid itself ----------------------------------------------------------------------------

def test_one_beam_clears_its_cells_and_marks_its_end() -> None:
    cfg = MappingConfig(fill_between_beams=False)
    grid = LogOddsMap(cfg)
    grid.insert(np.array([1.0, np.inf]), np.array([0.0, math.pi / 2]), (0.025, 0.025, 0.0),
                RANGE_MIN, RANGE_MAX)
    out = grid.to_grid(crop=False)
    cell = lambda x, y: out.data[int(math.floor((y - out.origin_y) / out.resolution)),  # noqa
                                 int(math.floor((x - out.origin_x) / out.resolution))]
    assert cell(0.5, 0.025) == 0 and cell(0.95, 0.025) == 0       # along the beam: free
    assert cell(1.04, 0.025) == 100                                 # its end: occupied
    assert cell(1.2, 0.025) == -1                                   # beyond: unknown
    # the max-range beam clears up to range_max and marks nothing
    assert cell(0.025, 3.4) == 0
    assert (out.data == 100).sum() == 1
    assert cell(0.5, 0.5) == -1


def test_the_space_between_diverging_beams_is_cleared() -> None:
    """360 beams with no return: without filling, the cells between the beams far out stay
    unknown (a speckle the planner would inflate into obstacles); with it, the disc is free."""
    angles = np.arange(360) * (2 * math.pi / 360)
    ranges = np.full(360, np.inf)
    unknown_inside = []
    for fill in (False, True):
        grid = LogOddsMap(MappingConfig(fill_between_beams=fill))
        grid.insert(ranges, angles, (0.0, 0.0, 0.0), RANGE_MIN, RANGE_MAX)
        out = grid.to_grid(crop=False)
        rows, cols = np.indices(out.data.shape)
        xs = out.origin_x + (cols + 0.5) * out.resolution
        ys = out.origin_y + (rows + 0.5) * out.resolution
        inside = np.hypot(xs, ys) < RANGE_MAX - 0.1
        unknown_inside.append(int((out.data[inside] == -1).sum()))
        assert not (out.data == 100).any()
    assert unknown_inside[0] > 100, "without filling, beams at 3.4 m leave gaps"
    assert unknown_inside[1] == 0, f"{unknown_inside[1]} unknown cells left inside the disc"


def test_log_odds_are_clamped_and_updated_once_per_scan() -> None:
    cfg = MappingConfig()
    grid = LogOddsMap(cfg)
    # 50 beams all ending in the same cell: one hit for that scan, not fifty
    angles = np.linspace(-0.001, 0.001, 50)
    grid.insert(np.full(50, 1.0), angles, (0.025, 0.025, 0.0), RANGE_MIN, RANGE_MAX)
    assert grid.log_odds.max() == pytest.approx(cfg.hit_log_odds)
    assert grid.log_odds.min() == pytest.approx(cfg.miss_log_odds)
    for _ in range(20):
        grid.insert(np.full(50, 1.0), angles, (0.025, 0.025, 0.0), RANGE_MIN, RANGE_MAX)
    assert grid.log_odds.max() == pytest.approx(cfg.max_log_odds)
    assert grid.log_odds.min() == pytest.approx(cfg.min_log_odds)


def test_grid_grows_world_aligned_and_keeps_what_it_knew() -> None:
    cfg = MappingConfig(grow_margin_m=0.5)
    grid = LogOddsMap(cfg)
    grid.insert(np.array([1.0]), np.array([0.0]), (0.0, 0.0, 0.0), RANGE_MIN, RANGE_MAX)
    before = grid.to_grid()
    grid.insert(np.array([3.0]), np.array([0.0]), (10.0, 5.0, math.pi / 2), RANGE_MIN,
                RANGE_MAX)
    after = grid.to_grid()
    assert after.width > before.width and after.height > before.height
    for g in (before, after):  # origins on whole cells of the world lattice
        assert g.origin_x / g.resolution == pytest.approx(round(g.origin_x / g.resolution))
        assert g.origin_y / g.resolution == pytest.approx(round(g.origin_y / g.resolution))
    # the first beam's cells are unchanged in the grown grid
    dc = round((before.origin_x - after.origin_x) / after.resolution)
    dr = round((before.origin_y - after.origin_y) / after.resolution)
    np.testing.assert_array_equal(
        after.data[dr:dr + before.height, dc:dc + before.width], before.data)
    # the second scan's end: (10, 8 + depth) is occupied
    r = int(math.floor((8.01 - after.origin_y) / after.resolution))
    c = int(math.floor((10.0 - after.origin_x) / after.resolution))
    assert after.data[r, c] == 100


def test_empty_map_and_bad_scans() -> None:
    grid = LogOddsMap(MappingConfig())
    g = grid.to_grid()
    assert (g.width, g.height) == (1, 1) and g.data[0, 0] == -1
    with pytest.raises(ScanError):
        grid.insert(np.ones(3), np.zeros(4), (0.0, 0.0, 0.0), RANGE_MIN, RANGE_MAX)
    with pytest.raises(ScanError):
        grid.insert(np.ones(3), np.zeros(3), (0.0, 0.0, 0.0), 1.0, 0.5)
    # nothing usable (NaN, below range_min): nothing changes
    assert grid.insert(np.array([np.nan, 0.01]), np.zeros(2), (0.0, 0.0, 0.0), RANGE_MIN,
                       RANGE_MAX) == 0
    assert grid.scans == 0


def test_config_is_validated() -> None:
    from common.config import ConfigError

    with pytest.raises(ConfigError, match="mapping.resolution_m"):
        MappingConfig(resolution_m=0.0)
    with pytest.raises(ConfigError, match="mapping.miss_log_odds"):
        MappingConfig(miss_log_odds=0.3)
    with pytest.raises(ConfigError, match="mapping.hit_depth_m"):
        MappingConfig(hit_depth_m=0.1)
    with pytest.raises(ConfigError, match="mapping.match_step_xy_m"):
        MappingConfig(match_step_xy_m=0.5)
