"""An independent 3-D check of a survey's wall coverage, and the evenly spaced baseline.

Independent of ``planning.visibility`` on purpose: it knows nothing of slices, candidates or
the 2-D occlusion test. The building (level extrusions, or the building mesh) and the site model
round it (declared obstacles, the reconnaissance mesh's cells with the target taken out, the
terrain: the solids every stage reads) become one trimesh scene; wall patches of about
1 m x 1 m are laid on every exterior wall; a photo sees a patch when the patch centre is inside
its frustum (from heading, gimbal pitch and both fields of view), within range (3 d), at most
70 degrees from the patch normal, and the ray from the camera to the patch hits nothing first.
Walls that face another part of the building or a neighbour closer than 0.6 m (party walls, slivers
between building parts) are not wall and are left out. A wall whose space in front, at the flight
clearance (min clearance + GPS error), is not flyable (closer than min clearance to a solid: a
light well, a notch between parts, a slot) is *unobservable*: no safe camera stands in front of
it. Fractions are given over the observable wall area, and the observable share of all wall area
is reported beside them.

The baseline is QGroundControl Structure Scan style: at every layer altitude, the paper's N
photos evenly spaced along the plain offset loop, each facing the nearest wall.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np
import numpy.typing as npt
import shapely
import trimesh
from shapely.geometry.polygon import orient

from missions.model import ItemKind, MissionKind, Survey
from planning.altitudes import plan_layers
from planning.boundary import building_at
from planning.geometry import (
    FloatArray,
    as_polygons,
    closed_arclength,
    heading_to_compass,
    interpolate_closed,
)
from planning.offset import offset_loops
from planning.scene import Scene
from planning.solvers import paper_photo_count

__all__ = [
    "CheckScene",
    "Evaluation",
    "Photo",
    "baseline_photos",
    "check_scene",
    "count_views",
    "evaluate_photos",
    "evaluate_roof",
    "evaluate_survey",
    "observable",
    "roof_patches_3d",
    "survey_photos",
    "wall_patches_3d",
]

PATCH_SIZE_M = 1.0
MAX_INCIDENCE_DEG = 70.0
RANGE_FACTOR = 3.0  # maximum range = 3 x flight distance
RAY_EPS_M = 0.05
OBSERVE_ANGLES_DEG = (0.0, 30.0, -30.0, 60.0, -60.0)  # directions probed for flyable space in front
INTERNAL_PROBE_M = (
    0.6  # a patch whose outside, this far out, is inside another solid is a party wall or sliver
)


@dataclass(frozen=True)
class Photo:
    """A camera pose: position (local m), compass heading and gimbal pitch (degrees)."""

    x: float
    y: float
    z: float
    heading_deg: float
    pitch_deg: float


@dataclass(frozen=True)
class Evaluation:
    """Per-patch view counts and the area fractions seen by >= 1..K photos."""

    photo_count: int
    patch_count: int
    wall_area_m2: float  # observable wall area
    views: npt.NDArray[np.int64]
    areas: npt.NDArray[np.float64]
    area_fraction: tuple[float, ...]  # index k-1: fraction of observable wall area seen by >= k photos
    observable_fraction: float = 1.0  # observable share of all wall area
    centres: FloatArray | None = None  # (N, 3) the patches counted, for pictures and the 3-D view
    normals: FloatArray | None = None  # (N, 3)
    hidden_centres: FloatArray | None = None  # (M, 3) unobservable patches, not counted (the 3-D view)
    hidden_normals: FloatArray | None = None  # (M, 3)

    def fraction(self, k: int) -> float:
        """Wall area fraction seen by at least ``k`` photos."""
        return float(self.areas[self.views >= k].sum() / max(self.areas.sum(), 1e-9))


def _level_patches(
    scene: Scene, solids: Sequence[tuple[shapely.Geometry, float, float]] | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    centres, normals, areas = [], [], []
    for level in scene.levels:
        for poly in as_polygons(level.footprint):
            poly = orient(poly, 1.0)
            for ring in (poly.exterior, *poly.interiors):
                xy = np.asarray(ring.coords, float)[:, :2]
                a, b = xy[:-1], xy[1:]
                for p, q in zip(a, b, strict=True):
                    length = float(np.hypot(*(q - p)))
                    if length < 1e-6:
                        continue
                    nx_ = max(1, round(length / PATCH_SIZE_M))
                    height = level.height_m - level.min_height_m
                    nz = max(1, round(height / PATCH_SIZE_M))
                    t = (np.arange(nx_) + 0.5) / nx_
                    z = level.min_height_m + (np.arange(nz) + 0.5) * height / nz
                    pts = p + (q - p) * t[:, None]
                    n = np.array([q[1] - p[1], -(q[0] - p[0])]) / length
                    grid = np.array([[x, y, zz] for x, y in pts for zz in z])
                    centres.append(grid)
                    normals.append(np.tile([n[0], n[1], 0.0], (len(grid), 1)))
                    areas.append(np.full(len(grid), length / nx_ * height / nz))
    c, n, a = np.vstack(centres), np.vstack(normals), np.concatenate(areas)
    probe = c + INTERNAL_PROBE_M * n
    inside = np.zeros(len(c), bool)
    # internal walls, party walls against a neighbour, wall below the ground of a slope
    for footprint, lo, hi in solids if solids is not None else _solids(scene):
        in_z = (probe[:, 2] >= lo) & (probe[:, 2] <= hi)
        inside |= in_z & shapely.contains_xy(footprint, probe[:, 0], probe[:, 1])
    return c[~inside], n[~inside], a[~inside]


def _reach(scene: Scene) -> tuple[float, float, float, float]:
    """The box every line of sight of a check lies in: the target grown by the longest range a
    wall or roof photo is counted at (a site model's terrain spans far more, at no use here)."""
    top = scene.building_top_m - scene.base_m + scene.plan.roof_height_above_m
    margin = RANGE_FACTOR * max(scene.plan.distance_m, top) + 1.0
    if scene.levels:
        x0, y0, x1, y1 = shapely.union_all([lv.footprint for lv in scene.levels]).bounds
    else:
        assert scene.building_mesh is not None
        (x0, y0, _), (x1, y1, _) = scene.building_mesh.bounds
    return x0 - margin, y0 - margin, x1 + margin, y1 + margin


def _solids(scene: Scene) -> list[tuple[shapely.Geometry, float, float]]:
    """Every solid of the site as (footprint, bottom, top): the target's levels and what the site
    model stands round them (declared obstacles, the reconnaissance mesh's cells with the target
    taken out, the terrain). The one geometry the planner reads; the raw mesh would hide the
    target's walls behind its own smeared DSM copy of them."""
    model = scene.site_model
    floor = (float(np.nanmin(model.ground.z)) if model.ground is not None else 0.0) - 1.0
    out = [(lv.footprint, lv.min_height_m, lv.height_m) for lv in scene.levels]
    x0, y0, x1, y1 = _reach(scene)
    for sd in model.solids:
        if sd.target or sd.footprint.is_empty:
            continue
        footprint = shapely.clip_by_rect(sd.footprint, x0, y0, x1, y1)
        if footprint.is_empty:
            continue
        if sd.kind == "obstacle" and not sd.declared:
            # the mesh's cells by the walls are the DSM's smear of the target (the planner keeps
            # clear of them as building): not something standing in front of its walls
            footprint = footprint.difference(model.target_zone)
            if footprint.is_empty:
                continue
        out.append(
            (footprint, sd.bottom_m if sd.bottom_m is not None else min(floor, sd.top_m - 0.05), sd.top_m)
        )
    return out


def _mesh_patches(mesh: trimesh.Trimesh, seed: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    wall = np.abs(mesh.face_normals[:, 2]) < 0.3
    sub = cast(trimesh.Trimesh, mesh.submesh([np.flatnonzero(wall)], append=True))  # append: one mesh
    count = max(int(sub.area / PATCH_SIZE_M**2), 1)
    pts, face = trimesh.sample.sample_surface(sub, count, seed=seed)
    return np.asarray(pts), np.asarray(sub.face_normals[face]), np.full(count, sub.area / count)


def wall_patches_3d(
    scene: Scene, solids: Sequence[tuple[shapely.Geometry, float, float]] | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Centres (N, 3), outward normals (N, 3) and areas (N,) of the exterior wall patches."""
    if scene.levels:
        return _level_patches(scene, solids)
    assert scene.building_mesh is not None
    return _mesh_patches(scene.building_mesh, scene.plan.seed)


def observable(
    scene: Scene,
    centres: FloatArray,
    normals: FloatArray,
    solids: Sequence[tuple[shapely.Geometry, float, float]] | None = None,
) -> npt.NDArray[np.bool_]:
    """Patches with flyable space in front: some point at min clearance + GPS error, or at d,
    within 60 degrees of the normal, in plain sight of the patch, keeps min clearance from every
    solid at its height. Walls deep in a light well, a notch between parts or a slot fail it."""
    plan = scene.plan
    solids = solids if solids is not None else _solids(scene)
    ok = np.zeros(len(centres), bool)
    rows_z = np.round(centres[:, 2], 2)
    turns = [
        (d, a) for d in (plan.min_clearance_m + plan.gps_error_m, plan.distance_m) for a in OBSERVE_ANGLES_DEG
    ]
    for z in np.unique(rows_z):
        rows = np.flatnonzero(rows_z == z)
        here = np.array(
            [part for footprint, lo, hi in solids if lo <= z <= hi for part in shapely.get_parts(footprint)]
        )
        if not len(here):
            ok[rows] = True
            continue
        probes, sights = [], []
        for dist, ang_deg in turns:
            c, s_ = math.cos(math.radians(ang_deg)), math.sin(math.radians(ang_deg))
            probe = centres[rows, :2] + dist * (normals[rows, :2] @ np.array([[c, s_], [-s_, c]]))
            start = centres[rows, :2] + RAY_EPS_M * normals[rows, :2]
            probes.append(probe)
            sights.append(np.stack([start, probe], axis=1))
        # the many probes go in the tree and the solids' parts ask it (each part prepared once)
        blocked = np.zeros(len(turns) * len(rows), bool)
        _, near = shapely.STRtree(shapely.points(np.vstack(probes))).query(
            here, predicate="dwithin", distance=plan.min_clearance_m - 1e-6
        )
        _, hit = shapely.STRtree(shapely.linestrings(np.concatenate(sights))).query(
            here, predicate="intersects"
        )
        blocked[near] = True
        blocked[hit] = True
        ok[rows] |= (~blocked.reshape(len(turns), len(rows))).any(axis=0)
    return ok


def _prism(poly: shapely.Polygon, lo: float, hi: float) -> tuple[FloatArray, np.ndarray]:
    """Vertices and faces of ``poly`` stood from ``lo`` to ``hi`` (caps triangulated, sides as quads)."""
    hi = max(hi, lo + 0.05)
    cap_v, cap_f = trimesh.creation.triangulate_polygon(poly)
    cap_v = np.asarray(cap_v, float)
    n = len(cap_v)
    vertices = [np.column_stack([cap_v, np.full(n, lo)]), np.column_stack([cap_v, np.full(n, hi)])]
    faces = [np.asarray(cap_f)[:, ::-1], np.asarray(cap_f) + n]
    base = 2 * n
    for ring in (poly.exterior, *poly.interiors):
        xy = np.asarray(ring.coords, float)[:-1, :2]
        m = len(xy)
        if m < 2:
            continue
        vertices += [np.column_stack([xy, np.full(m, lo)]), np.column_stack([xy, np.full(m, hi)])]
        i = np.arange(m)
        j = (i + 1) % m
        a, b, c, d = base + i, base + j, base + m + j, base + m + i
        faces += [np.column_stack([a, b, c]), np.column_stack([a, c, d])]
        base += 2 * m
    return np.vstack(vertices), np.vstack(faces)


def _extrude(geom: shapely.Geometry, lo: float, hi: float) -> list[tuple[FloatArray, np.ndarray]]:
    """Prisms of ``geom``'s polygons: a site model has thousands of parts, and the ray caster needs
    only triangles (orientation and merged vertices do not matter to a hit test)."""
    return [_prism(poly, lo, hi) for poly in as_polygons(geom)]


def scene_mesh(
    scene: Scene, solids: Sequence[tuple[shapely.Geometry, float, float]] | None = None
) -> trimesh.Trimesh:
    """The target and every solid of the site model (``_solids``) as one triangle soup for ray casting."""
    parts: list[tuple[FloatArray, np.ndarray]] = []
    if scene.building_mesh is not None and not scene.levels:
        parts.append((np.asarray(scene.building_mesh.vertices, float), np.asarray(scene.building_mesh.faces)))
    for footprint, lo, hi in solids if solids is not None else _solids(scene):
        parts += _extrude(footprint, lo, hi)
    if not parts:
        return trimesh.Trimesh()
    offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
    vertices = np.vstack([v for v, _ in parts])
    faces = np.vstack([f + o for (_, f), o in zip(parts, offsets, strict=True)])
    return trimesh.Trimesh(vertices, faces, process=False)


@dataclass(frozen=True)
class CheckScene:
    """What every 3-D check of one site shares: the ray-casting mesh and the observable wall patches.

    Building the Embree scene and finding the observable wall cost more than checking a few
    hundred photos, so the plan's check and the baseline's (and the 3-D view) use one of these.
    """

    mesh: trimesh.Trimesh
    centres: FloatArray  # (N, 3) observable wall patch centres
    normals: FloatArray  # (N, 3) their outward normals
    areas: FloatArray  # (N,) their areas (m2)
    all_area_m2: float  # all wall area, observable or not
    hidden_centres: FloatArray | None = None  # (M, 3) the unobservable patches (no safe place sees them)
    hidden_normals: FloatArray | None = None  # (M, 3), for the 3-D view's marks


def check_scene(scene: Scene, *, mesh: trimesh.Trimesh | None = None) -> CheckScene:
    """The shared part of every check of ``scene`` (the mesh is built unless given)."""
    solids = _solids(scene)  # clipped and cut once: the patches, the observable test and the mesh share them
    centres, normals, areas = wall_patches_3d(scene, solids)
    seeable = observable(scene, centres, normals, solids)
    return CheckScene(
        mesh if mesh is not None else scene_mesh(scene, solids),
        centres[seeable],
        normals[seeable],
        areas[seeable],
        float(areas.sum()),
        centres[~seeable],
        normals[~seeable],
    )


def _in_frustum(
    scene: Scene, ph: Photo, centres: FloatArray, normals: FloatArray, max_range: float
) -> npt.NDArray[np.intp]:
    """Indices of the patches inside the photo's frustum, in range and not too oblique."""
    cam = scene.camera
    tan_h, tan_v = math.tan(math.radians(cam.hfov_deg) / 2), math.tan(math.radians(cam.vfov_deg) / 2)
    cos_inc = math.cos(math.radians(MAX_INCIDENCE_DEG))
    psi, th = math.radians(ph.heading_deg), math.radians(ph.pitch_deg)
    f = np.array([math.cos(th) * math.sin(psi), math.cos(th) * math.cos(psi), math.sin(th)])
    r = np.array([math.cos(psi), -math.sin(psi), 0.0])
    u = np.cross(r, f)
    v = centres - np.array([ph.x, ph.y, ph.z])
    dist = np.linalg.norm(v, axis=1)
    zc = v @ f
    ok = (zc > 1e-6) & (dist <= max_range)
    ok &= np.abs(v @ r) <= tan_h * zc
    ok &= np.abs(v @ u) <= tan_v * zc
    ok &= -(np.einsum("ij,ij->i", v, normals)) >= cos_inc * dist
    return np.flatnonzero(ok)


def sightings(
    scene: Scene,
    photos: Sequence[Photo],
    mesh: trimesh.Trimesh,
    centres: FloatArray,
    normals: FloatArray,
    max_range_m: float | Sequence[float],
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Every (photo, patch) pair where the photo sees the patch: inside the frustum, within the
    photo's range, and the ray to it hits nothing first.

    Every photo's rays go to Embree in one call (one call per photo cost more than the casting);
    the first hit along a ray decides, which is the same as "any hit before the patch".
    """
    ranges = np.broadcast_to(np.asarray(max_range_m, float), (len(photos),))
    origins, targets, patch, owner = [], [], [], []
    for i, ph in enumerate(photos):
        idx = _in_frustum(scene, ph, centres, normals, float(ranges[i]))
        if len(idx):
            origins.append(np.tile([ph.x, ph.y, ph.z], (len(idx), 1)))
            targets.append(centres[idx] + RAY_EPS_M * normals[idx])
            patch.append(idx)
            owner.append(np.full(len(idx), i, np.int64))
    if not patch:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    origin, target, idx = np.vstack(origins), np.vstack(targets), np.concatenate(patch)
    dirs = target - origin
    tdist = np.linalg.norm(dirs, axis=1)
    dirs = dirs / tdist[:, None]
    locs, ray_idx, _ = mesh.ray.intersects_location(origin, dirs, multiple_hits=False)
    blocked = np.zeros(len(idx), bool)
    if len(ray_idx):
        hit_d = np.linalg.norm(locs - origin[ray_idx], axis=1)
        blocked[ray_idx[hit_d < tdist[ray_idx] - RAY_EPS_M]] = True
    return np.concatenate(owner)[~blocked], idx[~blocked].astype(np.int64)


def count_views(
    scene: Scene,
    photos: Sequence[Photo],
    mesh: trimesh.Trimesh,
    centres: FloatArray,
    normals: FloatArray,
    *,
    max_range_m: float | None = None,
) -> npt.NDArray[np.int64]:
    """For every patch, how many photos see it (``sightings``)."""
    max_range = RANGE_FACTOR * scene.plan.distance_m if max_range_m is None else max_range_m
    _, idx = sightings(scene, photos, mesh, centres, normals, max_range)
    return np.bincount(idx, minlength=len(centres)).astype(np.int64)


def evaluate_photos(
    scene: Scene,
    photos: Sequence[Photo],
    *,
    mesh: trimesh.Trimesh | None = None,
    check: CheckScene | None = None,
) -> Evaluation:
    """Count, for every wall patch, the photos that see it (strict 3-D model)."""
    check = check if check is not None else check_scene(scene, mesh=mesh)
    centres, normals, areas = check.centres, check.normals, check.areas
    views = count_views(scene, photos, check.mesh, centres, normals)
    k = scene.plan.k
    total = max(float(areas.sum()), 1e-9)
    fractions = tuple(float(areas[views >= j].sum() / total) for j in range(1, k + 1))
    return Evaluation(
        len(photos),
        len(centres),
        float(areas.sum()),
        views,
        areas,
        fractions,
        float(areas.sum()) / max(check.all_area_m2, 1e-9),
        centres,
        normals,
        check.hidden_centres,
        check.hidden_normals,
    )


def roof_patches_3d(scene: Scene) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Centres (N, 3), upward normals and areas of the roof patches: each level's top where nothing
    stands on it (a grid of ``PATCH_SIZE_M``), or the building mesh's upward faces."""
    if not scene.levels:
        if scene.building_mesh is None:
            return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
        mesh = scene.building_mesh
        up = mesh.face_normals[:, 2] > 0.7
        if not up.any():
            return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
        sub = cast(trimesh.Trimesh, mesh.submesh([np.flatnonzero(up)], append=True))  # append: one mesh
        count = max(int(sub.area / PATCH_SIZE_M**2), 1)
        pts, face = trimesh.sample.sample_surface(sub, count, seed=scene.plan.seed)
        return np.asarray(pts), np.asarray(sub.face_normals[face]), np.full(count, sub.area / count)
    centres = []
    for level in scene.levels:
        above = [
            other.footprint
            for other in scene.levels
            if other is not level and other.min_height_m <= level.height_m + 1e-6 < other.height_m
        ]
        top = shapely.difference(level.footprint, shapely.union_all(above)) if above else level.footprint
        if top.is_empty:
            continue
        x0, y0, x1, y1 = top.bounds
        xs = np.arange(x0 + PATCH_SIZE_M / 2, x1, PATCH_SIZE_M)
        ys = np.arange(y0 + PATCH_SIZE_M / 2, y1, PATCH_SIZE_M)
        gx, gy = (g.ravel() for g in np.meshgrid(xs, ys))
        inside = shapely.contains_xy(top, gx, gy)
        centres.append(np.column_stack([gx[inside], gy[inside], np.full(int(inside.sum()), level.height_m)]))
    c = np.vstack(centres) if centres else np.zeros((0, 3))
    return c, np.tile([0.0, 0.0, 1.0], (len(c), 1)), np.full(len(c), PATCH_SIZE_M**2)


def evaluate_roof(survey: Survey, scene: Scene, *, mesh: trimesh.Trimesh | None = None) -> Evaluation:
    """The roof mission's nadir photos against the roof patches (same frustum and ray test as the walls;
    range: the roof flight's height above the lowest roof, times ``RANGE_FACTOR``).

    The rays go through the target's levels and the site model round them, not the raw
    reconnaissance mesh: that holds the building's own roof too (LoD2 ridges above LoD1 blocks),
    which would hide the roof from itself.
    """
    mesh = mesh if mesh is not None else scene_mesh(scene)
    centres, normals, areas = roof_patches_3d(scene)
    photos = [
        Photo(it.x_m, it.y_m, it.z_m, it.heading_deg, it.gimbal_pitch_deg)
        for m in survey.missions
        if m.kind is MissionKind.ROOF
        for it in m.items
        if it.kind is ItemKind.PHOTO
    ]
    lowest = float(centres[:, 2].min()) if len(centres) else 0.0
    top = max((p.z for p in photos), default=lowest)
    reach = RANGE_FACTOR * max(top - lowest, 1.0)
    views = count_views(scene, photos, mesh, centres, normals, max_range_m=reach)
    k = scene.plan.k
    total = max(float(areas.sum()), 1e-9)
    fractions = tuple(float(areas[views >= j].sum() / total) for j in range(1, k + 1))
    area = float(areas.sum())
    return Evaluation(len(photos), len(centres), area, views, areas, fractions, 1.0, centres, normals)


def survey_photos(survey: Survey, *, walls_only: bool = True) -> list[Photo]:
    """The photo poses of a survey (wall missions only by default)."""
    out = []
    for m in survey.missions:
        if walls_only and m.kind is not MissionKind.WALL:
            continue
        for it in m.items:
            if it.kind is ItemKind.PHOTO:
                out.append(Photo(it.x_m, it.y_m, it.z_m, it.heading_deg, it.gimbal_pitch_deg))
    return out


def evaluate_survey(survey: Survey, scene: Scene, *, check: CheckScene | None = None) -> Evaluation:
    """The independent check of a planned survey's wall photos."""
    return evaluate_photos(scene, survey_photos(survey), check=check)


def baseline_photos(scene: Scene) -> list[Photo]:
    """Structure-Scan-style layers: the paper's N per layer, evenly spaced, facing the wall."""
    plan = scene.plan
    width = scene.camera.footprint_m(plan.distance_m)[0]
    photos = []
    for layer in plan_layers(scene):
        walls = building_at(scene, layer.slice_z_m)
        loops, _ = offset_loops(walls, plan.distance_m)
        for loop in loops:
            if loop.courtyard:
                continue
            length = float(closed_arclength(loop.points)[-1])
            n = paper_photo_count(length, width, plan.k, 10_000)
            pos = interpolate_closed(loop.points, np.arange(n) * length / n)
            ring = shapely.union_all([shapely.LinearRing(t) for t in loop.targets])
            near = shapely.get_coordinates(shapely.shortest_line(shapely.points(pos), ring))[1::2]
            heading = heading_to_compass(np.arctan2(near[:, 1] - pos[:, 1], near[:, 0] - pos[:, 0]))
            photos += [
                Photo(float(p[0]), float(p[1]), layer.altitude_m, float(h), layer.gimbal_pitch_deg)
                for p, h in zip(pos, heading, strict=True)
            ]
    return photos
