"""What the map does not show, in rerun: the sim's actors with their trails, the planner's
costmap and the collision monitor's zones. Kept apart from `services.viz.scene` so the two grow
independently.

=============================  =============================================================
``world/actors``               LineStrips3D: each actor's disc outline, labelled with its id
``world/actors/heading``       Arrows3D: each actor's velocity (0.5 s worth)
``world/actors/trails``        LineStrips3D: where each actor walked (last TRAIL_POINTS)
``world/map/costmap``          GridMap: the cost grid (0 free .. 99 inscribed, 100 lethal, -1
                               unknown) with rerun's RvizCostmap colours, half transparent, just
                               above the map plane and under the map in the entity tree
``world/zones/stop``, ``.../slow``  LineStrips3D: the collision monitor's stop zone (red) and
                               slow-down zone (amber) from ``<ns>/controller/zones``, on the
                               floor under the robot; the zone of the monitor's last verdict
                               drawn thicker; cleared when the controller stops following
=============================  =============================================================

Actor trails: an actor absent from the latest message loses its trail, and a clock that went
back more than a second (a restarted sim) starts every trail afresh.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import rerun as rr

from common import messages as m
from services.viz import core

TIMELINE = "sim_time"
TRAIL_POINTS = 200
"""Per actor: 20 s of 10 Hz states."""
TRAIL_MIN_STEP_M = 0.02
ACTOR_COLOR = (230, 120, 30)
TRAIL_COLOR = (230, 120, 30, 120)
Z_COSTMAP, Z_ZONES, Z_ACTORS = 0.002, 0.008, 0.02
COSTMAP_OPACITY = 0.5
STOP_COLOR = (230, 40, 40)
SLOW_COLOR = (255, 190, 0)
ZONE_RADIUS_M, ACTIVE_ZONE_RADIUS_M = 0.004, 0.01
RESTART_JUMP_S = 1.0


class DynamicLayers:
    """Actors and costmap onto one recording; one thread only (the node's logging thread)."""

    def __init__(self, rec: rr.RecordingStream) -> None:
        self.rec = rec
        self.trails: dict[str, deque[tuple[float, float]]] = {}
        self._outline = core.circle(1.0, 24)
        self._actors_stamp = -1e300

    def on_actors(self, msg: m.Actors, stamp: float) -> None:
        self.rec.set_time(TIMELINE, duration=msg.stamp)
        if msg.stamp < self._actors_stamp - RESTART_JUMP_S:
            self.trails.clear()
        self._actors_stamp = msg.stamp
        present = {a.id for a in msg.actors}
        for gone in [k for k in self.trails if k not in present]:
            del self.trails[gone]
        strips, labels, origins, vectors = [], [], [], []
        for a in msg.actors:
            outline = self._outline * a.radius + (a.x, a.y)
            strips.append(np.column_stack((outline, np.full(len(outline), Z_ACTORS))))
            labels.append(a.id)
            origins.append((a.x, a.y, Z_ACTORS))
            vectors.append((0.5 * a.vx, 0.5 * a.vy, 0.0))
            trail = self.trails.setdefault(a.id, deque(maxlen=TRAIL_POINTS))
            if not trail or np.hypot(a.x - trail[-1][0], a.y - trail[-1][1]) >= TRAIL_MIN_STEP_M:
                trail.append((a.x, a.y))
        self.rec.log("world/actors", rr.LineStrips3D(strips, colors=[ACTOR_COLOR], radii=0.01,
                                                     labels=labels, show_labels=True))
        self.rec.log("world/actors/heading", rr.Arrows3D(origins=origins, vectors=vectors,
                                                         colors=[ACTOR_COLOR], radii=0.01))
        trails = [np.column_stack((np.array(t), np.full(len(t), Z_ACTORS / 2)))
                  for t in self.trails.values() if len(t) >= 2]
        self.rec.log("world/actors/trails", rr.LineStrips3D(trails, colors=[TRAIL_COLOR],
                                                            radii=0.006))

    def on_zones(self, msg: m.MonitorZones, stamp: float) -> None:
        self.rec.set_time(TIMELINE, duration=msg.stamp)
        for name, outline, color in (("stop", msg.stop, STOP_COLOR),
                                     ("slow", msg.slow, SLOW_COLOR)):
            path = f"world/zones/{name}"
            if len(outline) < 2:
                self.rec.log(path, rr.Clear(recursive=False))
                continue
            radius = ACTIVE_ZONE_RADIUS_M if msg.zone == name else ZONE_RADIUS_M
            strip = np.column_stack((outline, np.full(len(outline), Z_ZONES)))
            self.rec.log(path, rr.LineStrips3D([strip], colors=[color], radii=radius))

    def on_costmap(self, grid: m.OccupancyGrid, stamp: float) -> None:
        self.rec.set_time(TIMELINE, duration=grid.stamp)
        image = core.grid_image(grid.data)
        self.rec.log("world/map/costmap", rr.GridMap(
            data=image.tobytes(),
            format=rr.components.ImageFormat(width=grid.width, height=grid.height,
                                             color_model="L", channel_datatype="U8"),
            cell_size=grid.resolution,
            translation=(grid.origin_x, grid.origin_y, Z_COSTMAP),
            colormap=rr.components.Colormap.RvizCostmap, opacity=COSTMAP_OPACITY))
