"""The one converter from the planner's results (numpy, shapely) to the mission model (pydantic)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from missions.model import (
    GeoPoint,
    ItemKind,
    Mission,
    MissionItem,
    MissionKind,
    MissionStats,
    Polygon2D,
    Survey,
    TakeoffPoint,
)
from planning.geometry import FloatArray, as_polygons, closed_arclength, heading_to_compass, segment_clearance
from planning.legs import FlownItem
from planning.scene import Scene

__all__ = ["GEOFENCE_MARGIN_M", "MissionResult", "build_mission", "build_survey", "polygons2d", "site_solids"]

GEOFENCE_MARGIN_M = 15.0


@dataclass(frozen=True)
class MissionResult:
    """Everything the planner decided for one mission, in planner types."""

    mission_id: str
    kind: MissionKind
    altitude_m: float
    gimbal_pitch_deg: float
    items: tuple[FlownItem, ...]
    patches_seen: tuple[int, ...]  # per item (0 for transits)
    safe_path: FloatArray
    access: FloatArray
    access_s_m: float
    building: BaseGeometry
    obstacles: BaseGeometry
    patch_counts: np.ndarray  # views of each patch by the chosen photos
    patch_seeable: np.ndarray  # views each patch could get from all candidates
    k: int
    deficit_u: float
    lower_bound_u: float | None
    solver: str
    solve_time_s: float
    stage_times_s: dict[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    access_altitude_m: float | None = None  # the access route flown higher (over the roof), else None


def polygons2d(geom: BaseGeometry, label: str = "") -> list[Polygon2D]:
    """Shapely polygons as the model's Polygon2D (rings without the repeated vertex)."""
    out = []
    for p in as_polygons(geom):
        ext = [[float(x), float(y)] for x, y in np.asarray(p.exterior.coords)[:-1, :2]]
        holes = [[[float(x), float(y)] for x, y in np.asarray(h.coords)[:-1, :2]] for h in p.interiors]
        out.append(Polygon2D(exterior=ext, holes=holes, label=label))
    return out


def _min_clear(chains: Sequence[FloatArray], closed_first: bool, geom: BaseGeometry) -> float | None:
    if geom.is_empty:
        return None
    best = math.inf
    for n, pts in enumerate(chains):
        if len(pts) == 0:
            continue
        if len(pts) == 1:
            best = min(best, float(shapely.distance(shapely.Point(pts[0]), geom)))
            continue
        closed = closed_first and n == 0
        a = pts if closed else pts[:-1]
        b = np.roll(pts, -1, axis=0) if closed else pts[1:]
        best = min(best, float(segment_clearance(a, b, geom).min()))
    return round(best, 3)


def _estimated_time(result: MissionResult, scene: Scene) -> float:
    drone = scene.drone
    pts = np.array([it.xy for it in result.items]) if result.items else np.zeros((0, 2))
    legs = float(np.hypot(*np.diff(pts, axis=0).T).sum()) if len(pts) > 1 else 0.0
    head = np.array([it.heading for it in result.items])
    yaw = float(np.abs(np.degrees(np.angle(np.exp(1j * np.diff(head))))).sum()) if len(head) > 1 else 0.0
    photos = sum(1 for it in result.items if it.photo)
    return (
        legs / drone.cruise_speed_m_s
        + yaw / drone.yaw_rate_deg_s
        + photos * (drone.photo_hold_s + drone.gimbal_settle_s)
    )


def _with_tops(polygons: list[Polygon2D], scene: Scene, altitude_m: float) -> list[Polygon2D]:
    """Obstacle cross-sections with ``top_m``: the tallest obstacle of the site file they touch, never
    below the altitude they were cut at. Unknown (None) when a reconnaissance mesh may add height."""
    if scene.site_mesh is not None or not scene.obstacles:
        return polygons
    out = []
    for poly in polygons:
        shape = shapely.Polygon(poly.exterior, poly.holes)
        tops = [o.height_m for o in scene.obstacles if o.footprint.intersects(shape)]
        out.append(poly.model_copy(update={"top_m": round(max([*tops, altitude_m]), 3)}) if tops else poly)
    return out


def _building_tops(polygons: list[Polygon2D], scene: Scene, altitude_m: float) -> list[Polygon2D]:
    """The building cross-section cut into its levels' pieces, each with ``top_m`` = the level's top
    (never below the altitude it was cut at); what no level covers stays whole, top unknown."""
    if not scene.levels:
        return polygons
    out: list[Polygon2D] = []
    for poly in polygons:
        shape = shapely.Polygon(poly.exterior, poly.holes)
        pieces: list[Polygon2D] = []
        covered = []
        for level in scene.levels:
            part = shape.intersection(level.footprint)
            if part.is_empty or part.area < 0.01:
                continue
            covered.append(part)
            top = round(max(level.height_m, altitude_m), 3)
            pieces += [p.model_copy(update={"top_m": top}) for p in polygons2d(part, poly.label)]
        if not pieces or shape.difference(shapely.union_all(covered)).area > 0.01:
            out.append(poly)
        out += pieces
    return out


def build_mission(result: MissionResult, scene: Scene, takeoff_z: float) -> Mission:
    """One Mission: items with WGS84 positions, paths, polygons and statistics."""
    xy = np.array([it.xy for it in result.items]) if result.items else np.zeros((0, 2))
    lat, lon = scene.frame.to_wgs84(xy[:, 0], xy[:, 1]) if len(xy) else (np.zeros(0), np.zeros(0))
    compass = heading_to_compass([it.heading for it in result.items]) if result.items else np.zeros(0)
    items: list[MissionItem] = []
    n_photo = n_transit = 0
    for i, it in enumerate(result.items):
        if it.photo:
            n_photo += 1
            item_id = f"{result.mission_id}-p{n_photo:03d}"
        else:
            n_transit += 1
            item_id = f"{result.mission_id}-t{n_transit:03d}"
        items.append(
            MissionItem(
                id=item_id,
                kind=ItemKind.PHOTO if it.photo else ItemKind.TRANSIT,
                x_m=round(float(it.xy[0]), 4),
                y_m=round(float(it.xy[1]), 4),
                z_m=round(result.altitude_m, 3),
                latitude_deg=float(lat[i]),
                longitude_deg=float(lon[i]),
                relative_altitude_m=round(result.altitude_m - takeoff_z, 3),
                heading_deg=round(float(compass[i]), 3),
                gimbal_pitch_deg=result.gimbal_pitch_deg if it.photo else 0.0,
                hold_time_s=scene.drone.photo_hold_s if it.photo else 0.0,
                path_s_m=round(it.s_m, 4),
                patches_seen=int(result.patches_seen[i]),
            )
        )
    k = result.k
    counts, seeable = result.patch_counts, result.patch_seeable
    total = max(len(counts), 1)
    visible = seeable > 0
    # an access route flown over the roof is proven against the cross-sections at its own altitude
    chains = [result.safe_path] + ([result.access] if result.access_altitude_m is None else [])
    leg_chain = xy
    stats = MissionStats(
        photo_count=n_photo,
        transit_count=n_transit,
        patch_count=len(counts),
        coverage=[round(float((counts >= j).sum()) / total, 5) for j in range(1, k + 1)],
        coverage_of_visible=[
            round(float((counts[visible] >= min(j, k)).sum()) / max(int(visible.sum()), 1), 5)
            for j in range(1, k + 1)
        ],
        deficit_u=result.deficit_u,
        lower_bound_u=result.lower_bound_u,
        min_clearance_wall_m=_min_clear([*chains, leg_chain], True, result.building),
        min_clearance_obstacle_m=_min_clear([*chains, leg_chain], True, result.obstacles),
        path_length_m=round(
            float(closed_arclength(result.safe_path)[-1]) if len(result.safe_path) >= 2 else 0.0, 3
        ),
        estimated_time_s=round(_estimated_time(result, scene), 2),
        solver=result.solver,
        solve_time_s=round(result.solve_time_s, 4),
        stage_times_s={k_: round(v, 4) for k_, v in result.stage_times_s.items()},
        notes=list(result.notes),
    )
    return Mission(
        id=result.mission_id,
        kind=result.kind,
        altitude_m=round(result.altitude_m, 3),
        relative_altitude_m=round(result.altitude_m - takeoff_z, 3),
        items=items,
        safe_path=[[round(float(x), 4), round(float(y), 4)] for x, y in result.safe_path],
        access_route=[[round(float(x), 4), round(float(y), 4)] for x, y in result.access],
        access_s_m=round(result.access_s_m, 4),
        access_altitude_m=None if result.access_altitude_m is None else round(result.access_altitude_m, 3),
        building=_building_tops(polygons2d(result.building, "building"), scene, result.altitude_m),
        obstacles=_with_tops(polygons2d(result.obstacles, "obstacle"), scene, result.altitude_m),
        stats=stats,
    )


def geofence(points: FloatArray, margin_m: float = GEOFENCE_MARGIN_M) -> FloatArray:
    """A convex inclusion polygon around every point with ``margin_m`` to spare."""
    hull = shapely.MultiPoint(points).convex_hull.buffer(margin_m, quad_segs=4)
    return np.asarray(hull.exterior.coords, float)[:-1]


def build_survey(
    scene: Scene, results: Sequence[MissionResult], takeoff_xy: FloatArray, notes: Sequence[str]
) -> Survey:
    """The Survey: take-off point, geofence (local and WGS84), limits and every mission."""
    takeoff_z = round(scene.site_model.standing_ground_at(takeoff_xy), 3)
    missions = [build_mission(r, scene, takeoff_z) for r in results]
    pts = [np.atleast_2d(takeoff_xy)]
    for r in results:
        pts += [r.safe_path, r.access] + ([np.array([it.xy for it in r.items])] if r.items else [])
    fence = geofence(np.vstack(pts))
    f_lat, f_lon = scene.frame.to_wgs84(fence[:, 0], fence[:, 1])
    t_lat, t_lon = scene.frame.to_wgs84(takeoff_xy[0], takeoff_xy[1])
    frame = scene.frame
    return Survey(
        name=scene.name,
        site_file=scene.site_file,
        origin=GeoPoint(
            latitude_deg=frame.latitude_deg,
            longitude_deg=frame.longitude_deg,
            altitude_amsl_m=frame.altitude_amsl_m,
        ),
        takeoff=TakeoffPoint(
            latitude_deg=float(t_lat),
            longitude_deg=float(t_lon),
            altitude_amsl_m=float(frame.amsl(takeoff_z)),
            x_m=round(float(takeoff_xy[0]), 4),
            y_m=round(float(takeoff_xy[1]), 4),
            z_m=takeoff_z,
        ),
        camera=scene.camera,
        drone=scene.drone,
        plan=scene.plan,
        geofence=[[round(float(x), 3), round(float(y), 3)] for x, y in fence],
        geofence_wgs84=[[float(a), float(b)] for a, b in zip(f_lat, f_lon, strict=True)],
        max_altitude_m=scene.drone.max_altitude_m,
        missions=missions,
        solids=site_solids(scene),
        notes=list(notes),
    )


def site_solids(scene: Scene) -> list[Polygon2D]:
    """The site model's solids as the survey carries them (what the safety check measures against)."""
    out: list[Polygon2D] = []
    for solid in scene.site_model.solids:
        for poly in polygons2d(solid.footprint, solid.label):
            out.append(
                poly.model_copy(
                    update={
                        "top_m": round(solid.top_m, 3),
                        "bottom_m": None if solid.bottom_m is None else round(solid.bottom_m, 3),
                        "kind": solid.kind,
                    }
                )
            )
    return out
