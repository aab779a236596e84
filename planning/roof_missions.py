"""The roof missions: a nadir lawnmower per roof plan, over every roof surface of every level."""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from missions.model import MissionKind
from planning.altitudes import vertical_clearance_m
from planning.boundary import footprint_all, roof_surfaces
from planning.freespace import tour_through
from planning.geometry import FloatArray, closed_arclength
from planning.layer_context import Timer, lazy_grid
from planning.legs import FlownItem, access_route, leg_is_clear
from planning.obstacles import obstacle_map
from planning.roof import RoofLines, lawnmower
from planning.scene import Scene
from planning.survey_builder import MissionResult

__all__ = ["roof_missions"]

ROOF_REACH = 0.75  # a lower roof is photographed from a higher roof mission when it lies within
# this share of the maximum range below it; else it gets a lawnmower of its own


def _roof_plans(scene: Scene) -> list[tuple[float, float, BaseGeometry, list[BaseGeometry]]]:
    """(altitude, top of the highest roof under it, area, the roof surfaces in it) of every roof
    mission, highest first: each roof surface of every level is flown by the first mission
    within reach above it."""
    plan, limit = scene.plan, scene.drone.max_altitude_m
    plans: list[tuple[float, float, BaseGeometry, list[BaseGeometry]]] = []
    for top, area in roof_surfaces(scene):
        if plans and plans[-1][0] - top <= ROOF_REACH * plan.range_m:
            alt, high, prev, surfaces = plans[-1]
            plans[-1] = (alt, high, shapely.union_all([prev, area]), [*surfaces, area])
            continue
        plans.append((min(top + plan.roof_height_above_m, limit), top, area, [area]))
    return plans


SPOT_OFFSET_M = 0.5  # the K photos over a small roof piece stand this far round its centre


def _roof_spots(surfaces: list[BaseGeometry], lines: RoofLines, k: int, bad: BaseGeometry) -> FloatArray:
    """K nadir photos over every piece of a roof surface smaller than one lawnmower cell (a light
    well seen only from nearly straight above, a sliver between lines), where they may stand."""
    cell = lines.line_spacing_m * lines.photo_spacing_m
    out = []
    for piece in (p for surface in surfaces for p in shapely.get_parts(surface)):
        if piece.area >= cell:
            continue
        centre = np.asarray(piece.representative_point().coords[0])
        angles = np.arange(k) * 2.0 * math.pi / k
        ring = centre + SPOT_OFFSET_M * np.column_stack([np.cos(angles), np.sin(angles)])
        ok = ~shapely.contains_xy(bad, ring[:, 0], ring[:, 1]) if not bad.is_empty else np.ones(k, bool)
        out += list(ring[ok])
    return np.array(out).reshape(-1, 2)


def _frames_reach(scene: Scene, lines: RoofLines, alt: float) -> np.ndarray:
    """Which lawnmower photos frame any of the building: the photo's frame on the building's ground
    (``building_base_m``, where the frustum is widest under the camera) meets its footprint.

    A strip's line runs across its whole extent, so over a building of two wings it crossed the
    open ground between them; a nadir photo there sees neither roof nor wall and matches nothing
    (on Lasipalatsi 53 of the roof mission's 363 photos, most a model of its own in the predicted view
    graph). One whose ground frame misses the footprint can see no part of the building at any
    height, so dropping it loses no view; the drone still flies the line, only without the photo."""
    across, along = scene.camera.footprint_m(max(alt - scene.site_model.building_base_m, 1.0))
    corners = np.array([[-along, -across], [along, -across], [along, across], [-along, across]]) / 2.0
    c, s = np.cos(lines.headings), np.sin(lines.headings)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (N, 2, 2): the line's direction
    frames = shapely.polygons(lines.positions[:, None, :] + np.einsum("nij,kj->nki", rot, corners))
    target = footprint_all(scene)
    shapely.prepare(target)
    return np.asarray(shapely.intersects(frames, target))


def roof_missions(scene: Scene, takeoff: FloatArray) -> tuple[list[MissionResult], list[str]]:
    """One lawnmower mission per roof plan (``_roof_plans``): "roof", then "roof-2", ..."""
    results: list[MissionResult] = []
    notes: list[str] = []
    plans = _roof_plans(scene)
    for n, (alt, top, area, surfaces) in enumerate(plans):
        mid = "roof" if n == 0 else f"roof-{n + 1}"
        res, more = _roof_mission(scene, takeoff, mid, area, alt, top, surfaces)
        notes += more
        if res is not None:
            results.append(res)
    return results, notes


def _skipped(mid: str, notes: list[str], why: str) -> list[str]:
    """A skipped roof's notes go to the survey's, where no mission names them: so they carry its id
    (a flown mission's notes get it from the report)."""
    return [*(f"{mid}: {n}" for n in notes), f"{mid} skipped: {why}"]


def _roof_mission(
    scene: Scene,
    takeoff: FloatArray,
    mid: str,
    area: BaseGeometry,
    alt: float,
    top: float,
    surfaces: list[BaseGeometry] | None = None,
) -> tuple[MissionResult | None, list[str]]:
    """A nadir lawnmower over ``area`` at ``alt``: lines in order where every leg is clear, else a
    tour through the free space at that altitude joining the photo positions in lawnmower order."""
    plan, drone = scene.plan, scene.drone
    notes: list[str] = []
    if top + plan.roof_height_above_m > drone.max_altitude_m:
        notes.append(f"altitude clamped from {top + plan.roof_height_above_m:.1f} m to the limit")
    if alt - top < vertical_clearance_m(scene) + 1.0:
        return None, _skipped(mid, notes, "the altitude limit leaves no safe height above the roof")
    t = Timer()
    omap = obstacle_map(scene, alt, vertical_clearance_m(scene))
    lines = lawnmower(area, scene.camera, plan, alt - top)
    dil = 2.0 * plan.gps_error_m
    bad = shapely.union_all([omap.dilated_obstacles, omap.building.buffer(dil)])
    keep = (
        ~shapely.contains_xy(bad, lines.positions[:, 0], lines.positions[:, 1])
        if not bad.is_empty
        else np.ones(len(lines.positions), bool)
    )
    if not keep.all():
        notes.append(f"{int((~keep).sum())} photo positions dropped near obstacles")
    framing = _frames_reach(scene, lines, alt)
    if not framing.all():
        left = int((keep & ~framing).sum())
        notes.append(f"{left} photos over open ground between roof parts left out (they frame no building)")
        keep &= framing
    pos, head = lines.positions[keep], lines.headings[keep]
    spots = _roof_spots(surfaces if surfaces is not None else [area], lines, plan.k, bad)
    if len(spots):
        pos = np.vstack([pos, spots])
        head = np.concatenate([head, np.full(len(spots), head[-1] if len(head) else 0.0)])
        notes.append(
            f"{len(spots)} photos over roof pieces smaller than a lawnmower cell (light wells, slivers)"
        )
    _, uniq = np.unique(np.round(pos, 6), axis=0, return_index=True)
    order = np.sort(uniq)
    pos, head = pos[order], head[order]
    if len(pos) < 2:
        return None, _skipped(mid, notes, "no safe photo positions")
    grid = lazy_grid(omap.hazards, shapely.MultiPoint(np.vstack([pos, takeoff[None]])).envelope)
    loop_ok = all(
        leg_is_clear(pos[i], pos[(i + 1) % len(pos)], omap, plan.min_clearance_m, dil)
        for i in range(len(pos))
    )
    if loop_ok:
        path = pos.copy()
        cum = closed_arclength(path)[:-1]
        items = tuple(
            FlownItem(True, p, float(h), float(s), i)
            for i, (p, h, s) in enumerate(zip(path, head, cum, strict=True))
        )
    else:
        tour = tour_through(grid(), pos, head, np.arange(len(pos)), omap, plan.min_clearance_m, dil)
        if tour is None:
            return None, _skipped(mid, notes, "its photo positions cannot be joined safely")
        path, items = tour.path, tour.items
        notes.append("lawnmower legs routed round obstacles")
    access = access_route(
        takeoff,
        path,
        omap,
        grid,
        min_clearance_m=plan.min_clearance_m,
        dilation_m=dil,
        saturation_m=dil + plan.min_clearance_m,
    )
    if access is None:
        return None, _skipped(mid, notes, "no safe route from the take-off point")
    route, _ = access
    # the access route must end at a vertex: join at the first photo
    route = (
        np.vstack([route[:-1], path[:1]])
        if leg_is_clear(route[-2], path[0], omap, plan.min_clearance_m, dil)
        else route
    )
    access_s = 0.0 if np.allclose(route[-1], path[0]) else float(access[1])
    t.lap("roof")
    empty = np.zeros(0, int)
    return MissionResult(
        mission_id=mid,
        kind=MissionKind.ROOF,
        altitude_m=alt,
        gimbal_pitch_deg=-90.0,
        items=items,
        patches_seen=tuple(0 for _ in items),
        safe_path=path,
        access=route,
        access_s_m=access_s,
        building=omap.building,
        obstacles=omap.obstacles,
        patch_counts=empty,
        patch_seeable=empty,
        k=plan.k,
        deficit_u=0.0,
        lower_bound_u=None,
        solver="lawnmower",
        solve_time_s=0.0,
        stage_times_s=dict(t.times),
        notes=(
            *notes,
            f"lawnmower over {area.area:.0f} m2 of roof (top {top:.1f} m): line spacing "
            f"{lines.line_spacing_m:.1f} m, photo spacing {lines.photo_spacing_m:.1f} m",
        ),
    ), []
