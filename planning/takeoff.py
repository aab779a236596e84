"""The take-off point: outside every offset path, with a clear vertical column (safety first).

When the site gives none, candidates are sampled on rings around the building beyond the
offset distance; the chosen point keeps at least min clearance + GPS error from the building,
every obstacle and every section of the reconnaissance mesh up to the highest mission altitude,
preferring more clearance (up to a comfortable margin) and, among equals, the first found from
the south, counter-clockwise, so the choice is deterministic.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from missions.errors import PlanningError, SiteError
from planning.altitudes import layer_floor_m
from planning.boundary import footprint_all
from planning.geometry import FloatArray, interpolate_closed
from planning.scene import Scene

__all__ = ["COMFORT_CLEARANCE_M", "choose_takeoff", "column_hazards"]

RING_OFFSETS_M = (5.0, 8.0, 12.0, 18.0, 26.0)  # beyond the flight offset
RING_STEP_M = 2.0
COMFORT_CLEARANCE_M = 8.0  # more clearance than this is not preferred further
BANK_MARGIN_M = 0.3  # the ground within min clearance + 0.5 m of a take-off spot rises less than
# min clearance minus this above it (the climb must not graze a bank); flatter spots are preferred
ROUGH_COST = 2.0  # score per metre of unevenness round a take-off spot
HIGH_TAKEOFF_COST = 1.0  # score per metre the take-off ground lies above the lowest layer's reach
COLUMN_GROUND_STEP_M = 0.5  # candidates are grouped by their ground height in steps of this


def column_hazards(scene: Scene, top_m: float, ground_z: float | None = None) -> BaseGeometry:
    """Everything a vertical column from the ground (``ground_z``, default the building's) to
    ``top_m`` could touch, projected: the site model's solids, the building's footprint always."""
    z0 = scene.base_m if ground_z is None else ground_z
    column = scene.site_model.column_hazards(z0, top_m, scene.plan.min_clearance_m)
    return shapely.union_all([footprint_all(scene), column])


def _clearances(scene: Scene, top_m: float, points: FloatArray) -> FloatArray:
    """Clearance of each candidate's column from its own ground up (grouped by ground rung), the
    terrain's credited with the GPS error: the operator stands the vehicle on the spot, and the
    ground beside it only needs min clearance, where a tree or a wall needs the GPS margin too."""
    model = scene.site_model
    c = scene.plan.min_clearance_m
    ground = model.ground_at(points)
    rung = np.round(ground / COLUMN_GROUND_STEP_M) * COLUMN_GROUND_STEP_M
    out = np.zeros(len(points))
    objects = shapely.union_all(
        [
            footprint_all(scene),
            model.hazards(float(np.min(rung)) - 1.0 - c, top_m + c, ("building", "obstacle")),
        ]
    )
    for value in np.unique(rung):
        sel = rung == value
        terrain = model.hazards(float(value) - COLUMN_GROUND_STEP_M / 2 + c, top_m + c, ("terrain",))
        pts = shapely.points(points[sel])
        to_terrain = (
            shapely.distance(pts, terrain) + scene.plan.gps_error_m if not terrain.is_empty else np.inf
        )
        out[sel] = np.minimum(shapely.distance(pts, objects), to_terrain)
    return out


def _terrain_penalty(scene: Scene, cand: FloatArray) -> FloatArray:
    """On modelled terrain: a bank rising near min clearance beside the spot rules it out (the climb
    would graze it); unevenness costs (the vehicle should stand level), and so does ground higher
    than the lowest layer can be flown from (every low mission would be entered from above)."""
    model = scene.site_model
    c = scene.plan.min_clearance_m
    ring = np.array(
        [
            [r * np.cos(a), r * np.sin(a)]
            for r in (0.5 * (c + 0.5), c + 0.5)
            for a in np.linspace(0, 2 * np.pi, 12)
        ]
    )
    out = np.zeros(len(cand))
    floor = layer_floor_m(scene)
    for i, xy in enumerate(cand):
        here = model.standing_ground_at(xy)
        around = model.ground_at(xy + ring)
        if model.surface is not None:
            surf = model.surface.sample(xy + ring)
            around = np.concatenate([around, surf[np.isfinite(surf)]])
        rise = float(np.max(around - here))
        rough = float(np.max(np.abs(around - here)))
        steep = np.inf if rise > c - BANK_MARGIN_M else 0.0
        out[i] = steep + ROUGH_COST * rough + HIGH_TAKEOFF_COST * max(0.0, here + c - floor)
    return out


def choose_takeoff(scene: Scene, top_m: float) -> tuple[FloatArray, str]:
    """The take-off point (local x, y) and a note on how it was chosen."""
    need = scene.plan.min_clearance_m + scene.plan.gps_error_m
    if scene.takeoff_xy is not None:
        xy = np.asarray(scene.takeoff_xy, float)
        clear = float(_clearances(scene, top_m, xy[None, :])[0])
        if clear < need:
            raise SiteError(
                f"the take-off point is {clear:.1f} m from the building or an obstacle; at least {need:.1f} m needed",
                source=scene.site_file,
                field="takeoff",
            )
        return xy, f"take-off point from the site file ({clear:.1f} m clearance)"
    base = footprint_all(scene)
    for extra in RING_OFFSETS_M:
        grown = shapely.union_all([base.buffer(scene.plan.distance_m + extra)])
        ring = (
            grown.exterior
            if isinstance(grown, shapely.Polygon)
            else max(grown.geoms, key=lambda g: g.area).exterior
        )
        pts = np.asarray(ring.coords, float)[:-1]
        length = ring.length
        s = np.arange(0.0, length, RING_STEP_M)
        cand = interpolate_closed(pts, s)
        start = int(np.argmin(cand[:, 1] - 1e-3 * cand[:, 0]))
        cand = np.roll(cand, -start, axis=0)
        clears = _clearances(scene, top_m, cand)
        score = np.where(clears >= need, np.minimum(clears, COMFORT_CLEARANCE_M), -np.inf)
        if scene.site_model.has_terrain:
            score = score - _terrain_penalty(scene, cand)
        best = int(np.argmax(score))
        if np.isfinite(score[best]):
            return (
                cand[best],
                f"take-off point chosen {scene.plan.distance_m + extra:.0f} m out ({clears[best]:.1f} m clearance)",
            )
    raise PlanningError(
        "no take-off point with a clear column found around the building; give one in the site file (takeoff)"
    )
