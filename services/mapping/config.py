"""Configuration of the mapping service: the ``[mapping]`` table of a stack profile.

Log-odds values are natural logarithms of the odds p / (1 - p): +0.85 is one hit read as
p = 0.70, -0.4 one pass-through read as p = 0.40 (the usual inverse sensor model values of
gmapping / Cartographer-style grids). docs/mapping.md explains every field.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.config import require, require_negative, require_non_negative, require_positive


@dataclass(frozen=True)
class MappingConfig:
    resolution_m: float = 0.05
    """Cell size; cells are world-aligned (cell (i, j) spans [j*res, (j+1)*res) x [i*res, ...))."""
    hit_log_odds: float = 0.85
    """Added to the cell a beam ends in (once per scan)."""
    miss_log_odds: float = -0.4
    """Added to each cell a beam passes through (once per scan; a hit in the same scan wins)."""
    min_log_odds: float = -2.0
    max_log_odds: float = 3.5
    """Clamp, so a cell can change its mind after a bounded number of contrary scans."""
    occupied_log_odds: float = 0.5
    """Cells above this are published as occupied (100)."""
    free_log_odds: float = -0.2
    """Cells below this are published as free (0); cells in between stay unknown (-1)."""
    hit_depth_m: float = 0.0125
    """The occupied point is taken this far beyond the measured range (a quarter cell): a return
    is the boundary of the obstacle, so the cell behind the surface is the occupied one."""
    free_margin_m: float = 0.025
    """Each beam clears cells up to this short of its return (half a cell)."""
    fill_between_beams: bool = True
    """Clear the space between neighbouring beams up to the shorter of their reaches, so that
    the cells between diverging beams at long range do not stay unknown (core._between_beams)."""
    grow_margin_m: float = 2.0
    """When a scan reaches past the grid, the grid grows by at least this much on that side."""

    match_enabled: bool = True
    """Align each scan to the map built so far before inserting it (scan-to-map matching)."""
    match_window_xy_m: float = 0.15
    """Search half-width in x and y around the EKF pose."""
    match_window_theta_rad: float = 0.1
    """Search half-width in heading around the EKF pose (about 5.7 degrees)."""
    match_step_xy_m: float = 0.05
    match_step_theta_rad: float = 0.025
    """Coarse search steps; the best coarse pose is then refined by halving them
    `match_refine_levels` times on a 3 x 3 x 3 neighbourhood."""
    match_refine_levels: int = 3
    match_sigma_m: float = 0.05
    """Width of the likelihood field: exp(-d^2 / (2 sigma^2)), d the distance to an occupied cell."""
    match_min_points: int = 30
    """Fewer returns than this: insert at the EKF pose, unmatched."""
    match_min_map_cells: int = 50
    """Fewer occupied cells near the robot than this (the start): insert unmatched."""
    match_min_score: float = 0.35
    """Best mean likelihood below this: the match is not trusted, insert at the EKF pose."""
    match_min_gain: float = 0.02
    """A matched pose replaces the EKF pose only when its score beats the EKF pose's by this
    much (smaller gains are range noise at cell borders and would let the map creep)."""
    match_max_points: int = 180
    """Returns used for matching (evenly subsampled); insertion always uses all beams."""

    publish_rate_hz: float = 1.0
    """`<ns>/map` publication rate, in sim time."""
    pose_buffer_s: float = 2.0
    """How much pose history (sim time) is kept to find the pose at a scan's stamp."""
    max_pose_gap_s: float = 0.1
    """A scan whose stamp is farther than this from every buffered pose waits or is skipped."""
    report_period_s: float = 10.0
    """Log the scan-matching corrections (mean, max) and timings this often (sim time)."""

    def __post_init__(self) -> None:
        w = "mapping"
        require_positive(self, w, "resolution_m", "hit_log_odds", "max_log_odds",
                         "occupied_log_odds", "grow_margin_m", "match_window_xy_m",
                         "match_window_theta_rad", "match_step_xy_m", "match_step_theta_rad",
                         "match_sigma_m", "publish_rate_hz", "pose_buffer_s", "max_pose_gap_s",
                         "report_period_s")
        require_negative(self, w, "miss_log_odds", "min_log_odds", "free_log_odds")
        require_non_negative(self, w, "hit_depth_m", "free_margin_m", "match_min_score",
                             "match_min_gain")
        require(self.min_log_odds < self.free_log_odds, "mapping.free_log_odds",
                f"must be above min_log_odds ({self.min_log_odds}), got {self.free_log_odds}")
        require(self.occupied_log_odds < self.max_log_odds, "mapping.occupied_log_odds",
                f"must be below max_log_odds ({self.max_log_odds}), got "
                f"{self.occupied_log_odds}")
        require(self.hit_depth_m < self.resolution_m, "mapping.hit_depth_m",
                f"must be below resolution_m ({self.resolution_m}), got {self.hit_depth_m}")
        require(self.match_refine_levels >= 0, "mapping.match_refine_levels",
                f"must be >= 0, got {self.match_refine_levels}")
        require(self.match_min_points >= 1, "mapping.match_min_points",
                f"must be >= 1, got {self.match_min_points}")
        require(self.match_min_map_cells >= 1, "mapping.match_min_map_cells",
                f"must be >= 1, got {self.match_min_map_cells}")
        require(self.match_max_points >= self.match_min_points, "mapping.match_max_points",
                f"must be >= match_min_points ({self.match_min_points}), got "
                f"{self.match_max_points}")
        require(self.match_step_xy_m <= self.match_window_xy_m, "mapping.match_step_xy_m",
                f"must not exceed match_window_xy_m ({self.match_window_xy_m})")
        require(self.match_step_theta_rad <= self.match_window_theta_rad,
                "mapping.match_step_theta_rad",
                f"must not exceed match_window_theta_rad ({self.match_window_theta_rad})")
