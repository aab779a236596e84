"""The obstacle map at one mission altitude (Sharma et al. 2019, sec. 4.3), read off the site model.

Everything standing within the vertical clearance above the altitude, or reaching up to
``min_clearance_m + VERTICAL_ERROR_M`` below it (``planning.sitemodel``: the declared obstacles, the
reconnaissance mesh's cells, and the terrain within ``min_clearance_m`` below), is split in two roles:

* *obstacles*, kept the GPS margin from (dilated by twice the GPS error for planning) and
  occluding the view: declared obstacles, and mesh cells and terrain away from the target;
* the *building*, kept ``min_clearance_m`` from: the target's levels at this altitude, and the
  mesh cells and terrain within ``SMEAR_M`` of its footprint (a DSM's smeared walls, the ground at
  the wall's foot), which are not occluders of the wall they belong to.

The map keeps the real polygons (for the independent clearance check) and their dilation.
"""

from __future__ import annotations

from dataclasses import dataclass

import shapely
from shapely.geometry.base import BaseGeometry

from planning.boundary import clearance_building_at
from planning.geometry import EMPTY, as_polygons
from planning.scene import Scene

__all__ = ["TERRAIN_MARGIN_M", "VERTICAL_ERROR_M", "ObstacleMap", "obstacle_map"]

TERRAIN_MARGIN_M = 0.1  # terrain counts from min clearance plus this below the altitude
VERTICAL_ERROR_M = 0.5  # height error (barometer and EKF): what lies lower than min clearance plus
# this below the altitude is flown over; the GPS error is horizontal and widens the plan view only


@dataclass(frozen=True)
class ObstacleMap:
    """What must be avoided at one altitude: real obstacles, the building, and their dilations."""

    altitude_m: float
    obstacles: BaseGeometry  # real obstacles, undilated (not the target building)
    building: BaseGeometry  # the clearance building at this altitude
    dilated_obstacles: BaseGeometry  # obstacles grown by 2 x GPS error
    notes: tuple[str, ...]
    declared_obstacles: BaseGeometry = EMPTY  # the site file's obstacles only (full-height occluders)

    @property
    def hazards(self) -> BaseGeometry:
        """Building and obstacles together: what every leg keeps min clearance from."""
        return shapely.union_all([self.building, self.obstacles])


def _polygons(geom: BaseGeometry) -> BaseGeometry:
    polys = [p for p in as_polygons(geom) if p.area > 0.01]
    return shapely.union_all(polys) if polys else EMPTY


def obstacle_map(scene: Scene, altitude: float, vertical_clearance: float) -> ObstacleMap:
    """Build the obstacle map at ``altitude`` (local z)."""
    model = scene.site_model
    below = min(vertical_clearance, scene.plan.min_clearance_m + VERTICAL_ERROR_M)
    lo, hi = altitude - below, altitude + vertical_clearance
    terrain_lo = altitude - scene.plan.min_clearance_m - TERRAIN_MARGIN_M
    declared: list[BaseGeometry] = []
    sensed: list[BaseGeometry] = []
    for solid in model.standing(lo, hi, ("obstacle",)):
        (declared if solid.declared else sensed).append(solid.footprint)
    sensed += [solid.footprint for solid in model.standing(terrain_lo, hi, ("terrain",))]
    sensed_all = shapely.union_all(sensed) if sensed else EMPTY
    zone = model.target_zone
    near = sensed_all.intersection(zone) if not sensed_all.is_empty else EMPTY
    far = sensed_all.difference(zone) if not sensed_all.is_empty else EMPTY
    obstacles = _polygons(shapely.union_all([*declared, far]))
    building = _polygons(
        shapely.union_all([clearance_building_at(scene, altitude, vertical_clearance, below), near])
    )
    dilation = 2.0 * scene.plan.gps_error_m
    dilated = obstacles.buffer(dilation) if not obstacles.is_empty and dilation > 0 else obstacles
    declared_all = _polygons(shapely.union_all(declared)) if declared else EMPTY
    return ObstacleMap(altitude, obstacles, building, dilated, (), declared_all)
