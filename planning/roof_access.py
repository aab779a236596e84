"""Access routes flown higher than the mission: over the roof, into a courtyard."""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from planning.altitudes import vertical_clearance_m
from planning.geometry import FloatArray, closed_arclength, interpolate_closed
from planning.legs import leg_is_clear
from planning.obstacles import ObstacleMap, obstacle_map
from planning.safe_path import CLEARANCE_MARGIN_M
from planning.scene import Scene
from planning.takeoff import column_hazards

__all__ = ["access_over_roof"]

OVER_ROOF_CANDIDATES = 16  # entry points tried, nearest the take-off point first


def _top_near(scene: Scene, area: BaseGeometry) -> float:
    """The highest top of any solid of the site model (building, obstacles, mesh, terrain) in ``area``."""
    shapely.prepare(area)
    tops = [scene.base_m]
    tops += [s.top_m for s in scene.site_model.solids if area.intersects(s.footprint)]
    return max(tops)


def access_over_roof(
    scene: Scene, takeoff: FloatArray, path: FloatArray, altitude_m: float
) -> tuple[FloatArray, float, float] | None:
    """A straight access route flown higher than the mission (over the roof, into a courtyard).

    For entry points on ``path`` (nearest the take-off point first) the route's altitude is the
    lowest z >= the top of every building level and obstacle near the straight line
    + min_clearance_m + gps_error_m (rounded up to 0.1 m), not above the altitude limit; the
    line must keep the GPS margin from the obstacle map at that altitude, and the vertical
    columns at the entry point and the take-off point min clearance from every solid of the site
    model over their height ranges. Returns (route, arc position of the entry point, altitude) or None; None for a target
    given only as a mesh (no levels whose tops the route could be proven over).
    """
    if not scene.levels:
        return None
    plan = scene.plan
    dil = 2.0 * plan.gps_error_m
    need = max(plan.min_clearance_m + CLEARANCE_MARGIN_M, dil)
    # the climb and descent columns keep min clearance: the entry point lies on a tour whose
    # margin already shrank towards it where a gap needed (a tree beside the wall), and the
    # column rises from there
    column_need = plan.min_clearance_m + CLEARANCE_MARGIN_M
    vc = vertical_clearance_m(scene)
    total = float(closed_arclength(path)[-1])
    s = np.linspace(0.0, total, max(int(total), 8), endpoint=False)
    pts = interpolate_closed(path, s)
    dist = np.hypot(*(pts - takeoff).T)
    maps: dict[float, ObstacleMap] = {}
    columns: dict[float, tuple[BaseGeometry, BaseGeometry]] = {}  # (take-off climb, entry descent)
    takeoff_ground = float(scene.site_model.ground_at(takeoff[None, :])[0])
    for k in np.argsort(dist, kind="stable")[:OVER_ROOF_CANDIDATES]:
        line = shapely.LineString([takeoff, pts[k]])
        z = math.ceil((_top_near(scene, line.buffer(need)) + vc) * 10.0 - 1e-9) / 10.0
        if z <= altitude_m or z > scene.drone.max_altitude_m:
            continue
        if z not in maps:
            maps[z] = obstacle_map(scene, z, vc)
            columns[z] = (column_hazards(scene, z, takeoff_ground), column_hazards(scene, z, altitude_m))
        if not leg_is_clear(takeoff, pts[k], maps[z], plan.min_clearance_m, dil):
            continue
        # each column against its own hazards: the take-off climb starts on the take-off ground
        # (rising terrain beside the entry point far uphill is no hazard of it), the descent at
        # the entry point ends at the mission's altitude
        climb, descent = columns[z]
        gaps = [
            shapely.distance(shapely.Point(takeoff), climb) if not climb.is_empty else math.inf,
            shapely.distance(shapely.Point(pts[k]), descent) if not descent.is_empty else math.inf,
        ]
        if min(gaps) >= column_need:
            return np.vstack([takeoff, pts[k]]), float(s[k]), z
    return None
