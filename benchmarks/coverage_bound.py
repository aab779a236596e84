"""Coverage of the truth by a plan's photos, and an independent bound on what any plan could see (issue 18).

Everything here is computed from the ground truth alone (``reconstruction.truth.load_truth``: the
building, obstacles, reconnaissance mesh / DSM and ground as one scene, its wall and roof samples)
and the site file's camera, drone and plan settings; nothing comes from ``planning/``, so a plan
cannot make its own yardstick easier.

**Seen** (``plan_views``): a photo sees a sample when the sample is inside the photo's frustum
(the site camera's hfov / vfov about the pose's heading and gimbal pitch, the same camera frame as
the renderer's, ``reconstruction.render.cam_from_world``), the photo is in front of the surface
within ``MAX_INCIDENCE_DEG`` of the sample's normal, no farther than the site's useful range
(``plan.range_m``, see ``site_settings``), and the line of sight from the sample (started
``RAY_OFFSET_M`` off the surface) to the photo meets nothing of the truth scene.

**The bound** (``bound_views``): the number of *different* camera positions that could see a
sample under the same rules and keep ``plan.min_clearance_m`` in 3-D from every surface of the
truth scene, at least that over the ground and no higher than ``drone.max_altitude_m``. From each
sample a fan of directions (``fan``: every direction within ``MAX_INCIDENCE_DEG`` of the normal,
on rings ``FAN_STEP_DEG`` apart, so any two are at least ``MIN_SEPARATION_DEG`` apart) is cast
once into the scene; along each unoccluded stretch the points every ``DISTANCE_STEP_M`` from
``min_clearance_m`` out to the range are tried and the direction counts when one of them is
clear (``is_clear``). A sample is seeable by >= 3 when three fan directions count: three cameras
whose view directions are pairwise >= ``MIN_SEPARATION_DEG`` apart, really different cameras.

What the bound leaves out, all of which can only make it larger than what a flyable plan gets
(an upper bound): flight time and batteries, the path between photos (a camera point counts even
in a pocket no flight could reach), the gimbal's pitch limits and the frustum (a camera anywhere
may aim at the sample), GNSS error margins, and the clearance test's tolerance (a point up to
``ScanScene.tolerance_m`` inside the clearance may pass, ``is_clear``). What can make it smaller
than a plan's figure: the fan and the distances are sampled (a plan photo seeing a sample
through a gap narrower than the fan's step, or from a distance between two tried ones, may have
no fan witness), and the bound asks for three separated directions where a plan's >= 3 counts
photos (three photos from nearly one point count three). The tests check on real sites that no
plan beats the bound.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import trimesh
from scipy.spatial import cKDTree

from missions.model import Camera
from missions.site import read_site
from reconstruction.render import PhotoPose, cam_from_world
from reconstruction.truth import GroundTruth, concatenate, load_truth

__all__ = [
    "DISTANCE_STEP_M",
    "FAN_STEP_DEG",
    "MAX_INCIDENCE_DEG",
    "MIN_SEPARATION_DEG",
    "RAY_OFFSET_M",
    "SUBSAMPLE_M",
    "BoundSamples",
    "ScanScene",
    "SiteSettings",
    "bound_samples",
    "bound_views",
    "coverage_shares",
    "fan",
    "is_clear",
    "plan_views",
    "scan_scene",
    "site_coverage",
    "site_settings",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]

# Beyond 70 deg from the normal a facade is foreshortened to cos 70 = 0.34 of its size, a pixel
# smeared over ~3x its footprint along the slope: SIFT's matching across viewpoints gives out about
# there (Lowe 2004 and the affine-invariance benchmarks: reliable to ~50-60 deg of tilt), so a photo
# that oblique adds no usable view. 70 is also the site format's default max_incidence_deg and the
# outside judge's (tests/acceptance/crowded_checks.py); fixed here so a site cannot loosen its check.
MAX_INCIDENCE_DEG = 70.0
RAY_OFFSET_M = 0.05  # rays start 5 cm off the surface: clear of the sample's own face, short of a neighbour
SUBSAMPLE_M = 0.5  # one sample per 0.5 m cube of the truth's 0.25 m samples: 1/4 of a wall's, same shares
FAN_STEP_DEG = 7.0  # the fan's rings and the spacing on each ring
MIN_SEPARATION_DEG = 5.0  # two cameras closer in direction than this are one view, not two
DISTANCE_STEP_M = 1.0  # camera points tried along a fan direction, from min clearance out to the range
SURFACE_STEP_M = 0.3  # the clearance test's surface points: any point of a face within 0.3 / sqrt(3) m of one
FAN_CHUNK = 24  # fan directions cast per round of the bound (the first chunk: the normal and two rings)
RAY_BATCH = 1_000_000  # rays per embree call (memory: ~100 MB of float64 per batch)


@dataclass(frozen=True)
class SiteSettings:
    """The site file's rules for a usable, flyable camera."""

    clearance_m: float  # plan.min_clearance_m: from every surface, and over the ground
    range_m: float  # plan.range_m: the farthest useful camera-to-surface range
    ceiling_m: float  # drone.max_altitude_m over the take-off ground (the local frame's z = 0)


@dataclass(frozen=True)
class BoundSamples:
    """The truth's samples used for coverage and the bound, with their outward normals."""

    points: FloatArray  # (N, 3)
    normals: FloatArray  # (N, 3) unit
    is_roof: BoolArray  # (N,)


@dataclass(frozen=True)
class ScanScene:
    """The truth scene ready for ray casting (embree) and for the sampled clearance test."""

    rays: Any  # trimesh's ray intersector over the whole truth scene (embree when embreex is installed)
    triangles: FloatArray  # (F, 3, 3) the scene's triangles, for the hit distance
    face_normals: FloatArray  # (F, 3)
    surface: cKDTree  # points on every face but the flat ground, at most SURFACE_STEP_M apart
    ground_z: float  # the flat ground square's height (under the DSM where there is one)
    settings: SiteSettings
    closed: tuple[trimesh.Trimesh, ...]  # the building's and obstacles' solids, for insideness
    open_surfaces: tuple[trimesh.Trimesh, ...]  # the reconnaissance mesh / DSM / DEM: solid below

    @property
    def tolerance_m(self) -> float:
        """How much closer than the clearance a point may be and still pass ``is_clear``."""
        return SURFACE_STEP_M / math.sqrt(3.0)


# ----------------------------------------------------------------------------- the site
def site_settings(site: str | Path) -> SiteSettings:
    """Clearance, range and altitude limit of the site file.

    The range rule: a photo is usable up to ``plan.range_m`` (the site's ``max_range_m``, by default
    3 x ``distance_m``): a ground sample distance up to 3x the one the site asks for at
    ``distance_m``. 3x and not 2x because the site's own roof grid flies ``roof_height_above_m``
    (15 m) over the roof, and its 45 deg orbits see the walls' feet from 1.4-2.5x ``distance_m``:
    a 2x rule would call the site's own mapping photos unusable. It is the same range for every plan
    and for the bound.
    """
    geo = read_site(site)
    plan = geo.site.plan
    return SiteSettings(plan.min_clearance_m, plan.range_m, geo.site.drone.max_altitude_m)


def _voxel_pick(points: FloatArray, cell_m: float) -> IntArray:
    """The index of the first point in every ``cell_m`` cube: an even subsample."""
    keys = np.floor(points / cell_m).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first).astype(np.int64)


def bound_samples(truth: GroundTruth, cell_m: float = SUBSAMPLE_M) -> BoundSamples:
    """The truth's wall and roof samples, one per ``cell_m`` cube of each kind, with outward normals.

    Normals are the building mesh's face normal nearest to each sample (the samples lie on its
    faces); a roof sample of a level building gets straight up, as its roof is flat.
    """
    s = truth.samples
    picks = []
    for roof in (False, True):
        idx = np.flatnonzero(s.is_roof == roof)
        picks.append(idx[_voxel_pick(s.points[idx], cell_m)] if len(idx) else idx)
    keep = np.sort(np.concatenate(picks))
    points, is_roof = s.points[keep], s.is_roof[keep]
    _, _, tri = trimesh.proximity.closest_point(truth.building, points)  # type: ignore[no-untyped-call]
    normals = np.asarray(truth.building.face_normals[tri], dtype=float)
    off_roof = np.abs(normals[:, 2]) < 0.7  # a level roof sample by its edge may find the wall face first
    normals[is_roof & off_roof] = (0.0, 0.0, 1.0)
    return BoundSamples(np.asarray(points, dtype=float), normals, np.asarray(is_roof, dtype=bool))


def _subdivide(triangles: FloatArray, step_m: float) -> FloatArray:
    """Points on every triangle on a barycentric grid whose edges are at most ``step_m``."""
    edges = np.linalg.norm(triangles - np.roll(triangles, 1, axis=1), axis=2).max(axis=1)
    splits = np.maximum(1, np.ceil(edges / step_m).astype(np.int64))
    out = []
    for n in np.unique(splits):
        tri = triangles[splits == n]
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        ok = (i + j) <= n
        a, b = i[ok] / n, j[ok] / n  # (P,)
        e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        pts = tri[:, None, 0] + a[None, :, None] * e1[:, None] + b[None, :, None] * e2[:, None]
        out.append(pts.reshape(-1, 3))
    return np.concatenate(out) if out else np.zeros((0, 3))


def scan_scene(truth: GroundTruth, settings: SiteSettings) -> ScanScene:
    """The truth scene for rays, and its surfaces (all but the flat ground) as points for clearance.

    Clearance is a sampled check, not ``trimesh.proximity``: the distance to the nearest of points
    spread at most ``SURFACE_STEP_M`` apart on every face, within reach of any camera that can see
    the building. A k-d tree answers millions of points in seconds where trimesh's closest-point
    query on a 50 000-face DSM takes minutes; its distance is never below the true one and at most
    ``tolerance_m`` above it, so a truly clear point always passes (the bound stays an upper bound).
    The flat ground square is handled exactly (height over it). Insideness is tested on the rays'
    starts only (``buried``): a camera point is only ever reached by an unoccluded ray from a start
    outside every solid, so it is outside too.
    """
    mesh = truth.scene_mesh
    rays = mesh.ray
    reach = settings.range_m + settings.clearance_m + 1.0
    lo, hi = truth.building_bounds[0] - reach, truth.building_bounds[1] + reach
    solid = concatenate([truth.building, *truth.obstacles, *truth.surroundings])
    tri = np.asarray(solid.triangles, dtype=float)
    near = np.all(tri.max(axis=1) >= lo, axis=1) & np.all(tri.min(axis=1) <= hi, axis=1)
    surface = cKDTree(_subdivide(tri[near], SURFACE_STEP_M))
    return ScanScene(
        rays=rays,
        triangles=np.asarray(mesh.triangles, dtype=float),
        face_normals=np.asarray(mesh.face_normals, dtype=float),
        surface=surface,
        ground_z=float(truth.ground.vertices[:, 2].max()),
        settings=settings,
        closed=(truth.building, *truth.obstacles),
        open_surfaces=truth.surroundings,
    )


def buried(scene: ScanScene, points: FloatArray) -> BoolArray:
    """Points inside the building or an obstacle, or under the reconnaissance mesh (solid below it).

    A sample on a wall an attached neighbour stands against has its ray start inside the
    neighbour: no camera sees it, but the stretch of the neighbour's inside its ray crosses is
    metres from any face and would pass the clearance test.
    """
    inside = np.zeros(len(points), bool)
    up = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    for mesh in scene.closed:
        if mesh.is_watertight:
            inside |= np.asarray(mesh.contains(points), dtype=bool)
        else:  # a level's prisms joined or a building mesh with gaps: inside when a face is above
            inside |= np.asarray(mesh.ray.intersects_any(points, up), dtype=bool)
    for mesh in scene.open_surfaces:
        inside |= np.asarray(mesh.ray.intersects_any(points, up), dtype=bool)
    return inside


# ----------------------------------------------------------------------------- rays and clearance
def first_hit_m(scene: ScanScene, origins: FloatArray, directions: FloatArray) -> FloatArray:
    """Distance along each (unit) ray to the first surface it meets, inf for none; embree in batches."""
    out = np.full(len(origins), np.inf)
    for start in range(0, len(origins), RAY_BATCH):
        o, d = origins[start : start + RAY_BATCH], directions[start : start + RAY_BATCH]
        tri = np.asarray(scene.rays.intersects_first(o, d), dtype=np.int64)
        hit = np.flatnonzero(tri >= 0)
        n = scene.face_normals[tri[hit]]
        denom = np.einsum("ij,ij->i", d[hit], n)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.einsum("ij,ij->i", scene.triangles[tri[hit], 0] - o[hit], n) / denom
        out[start + hit] = np.where(np.isfinite(t), np.maximum(t, 0.0), 0.0)  # degenerate face: blocked
    return out


def is_clear(scene: ScanScene, points: FloatArray) -> BoolArray:
    """Which points keep the site's min clearance from every surface and the ground, under the ceiling."""
    s = scene.settings
    if not len(points):
        return np.zeros(0, bool)
    distance, _ = scene.surface.query(points, k=1, distance_upper_bound=s.clearance_m)
    return np.asarray(
        np.isinf(distance)
        & (points[:, 2] - scene.ground_z >= s.clearance_m)
        & (points[:, 2] <= s.ceiling_m),
        dtype=bool,
    )


# ----------------------------------------------------------------------------- plan coverage
def _in_view(pose: PhotoPose, camera: Camera, samples: BoundSamples, range_m: float) -> IntArray:
    """Samples inside the photo's frustum, in range and within the incidence limit (no occlusion yet)."""
    r, t = cam_from_world(pose)
    cam = samples.points @ r.T + t  # x right, y down, z forward (COLMAP's frame, as rendered)
    z = cam[:, 2]
    tx, ty = math.tan(math.radians(camera.hfov_deg) / 2), math.tan(math.radians(camera.vfov_deg) / 2)
    to_cam = np.asarray(pose.position, dtype=float) - samples.points
    dist = np.linalg.norm(to_cam, axis=1)
    cos_inc = math.cos(math.radians(MAX_INCIDENCE_DEG))
    ok = (z > 1e-6) & (np.abs(cam[:, 0]) <= tx * z) & (np.abs(cam[:, 1]) <= ty * z)
    ok &= (dist <= range_m) & (np.einsum("ij,ij->i", to_cam, samples.normals) >= cos_inc * dist)
    return np.flatnonzero(ok).astype(np.int64)


def plan_views(
    scene: ScanScene, samples: BoundSamples, poses: Sequence[PhotoPose], camera: Camera
) -> IntArray:
    """How many of ``poses`` see each sample (frustum, incidence, range, line of sight)."""
    owners, targets = [], []
    for pose in poses:
        idx = _in_view(pose, camera, samples, scene.settings.range_m)
        owners.append(idx)
        targets.append(np.broadcast_to(np.asarray(pose.position, dtype=float), (len(idx), 3)))
    count = np.zeros(len(samples.points), np.int64)
    if not owners:
        return count
    owner = np.concatenate(owners)
    if not len(owner):
        return count
    origin = samples.points[owner] + RAY_OFFSET_M * samples.normals[owner]
    to = np.concatenate(targets) - origin
    length = np.linalg.norm(to, axis=1)
    free = first_hit_m(scene, origin, to / length[:, None]) >= length
    free &= ~buried(scene, samples.points + RAY_OFFSET_M * samples.normals)[owner]
    np.add.at(count, owner[free], 1)
    return count


# ----------------------------------------------------------------------------- the bound
def fan(step_deg: float = FAN_STEP_DEG, max_incidence_deg: float = MAX_INCIDENCE_DEG) -> FloatArray:
    """Unit directions about +z within ``max_incidence_deg``: rings ``step_deg`` apart in tilt, each
    ring's directions at least ``step_deg`` apart along it (so every pair is >= ~``step_deg`` apart)."""
    out = [np.array([[0.0, 0.0, 1.0]])]
    for tilt in np.radians(np.arange(step_deg, max_incidence_deg + 1e-9, step_deg)):
        n = max(1, int(2 * math.pi * math.sin(tilt) / math.radians(step_deg)))
        az = 2 * math.pi * (np.arange(n) + 0.5 * (len(out) % 2)) / n  # rings staggered
        s = math.sin(tilt)
        out.append(np.column_stack([s * np.cos(az), s * np.sin(az), np.full(n, math.cos(tilt))]))
    return np.concatenate(out)


def _basis(normals: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors completing each normal to a right-handed frame."""
    helper = np.where(np.abs(normals[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = np.cross(helper, normals)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(normals, e1)


def bound_views(
    scene: ScanScene, samples: BoundSamples, step_deg: float = FAN_STEP_DEG, enough: int = 3
) -> IntArray:
    """How many fan directions of each sample hold a clear camera point with a free line of sight
    (counted until ``enough``: a sample with that many is done).

    The fan is taken ring by ring from the normal outwards, ``FAN_CHUNK`` directions at a time, on
    the samples still short of ``enough``: an open wall is done after the first chunk. Per chunk, one
    ray per (sample, direction) gives the free stretch; points every ``DISTANCE_STEP_M`` from min
    clearance to the range are tried in rounds, only on directions not yet witnessed.
    """
    local = fan(step_deg)
    e1, e2 = _basis(samples.normals)
    n = samples.normals
    start = samples.points + RAY_OFFSET_M * n
    count = np.zeros(len(samples.points), np.int64)
    open_start = np.flatnonzero(~buried(scene, start))
    for c0 in range(0, len(local), FAN_CHUNK):
        active = open_start[count[open_start] < enough]
        if not len(active):
            break
        chunk = local[c0 : c0 + FAN_CHUNK]
        dirs = (
            chunk[None, :, 0:1] * e1[active, None]
            + chunk[None, :, 1:2] * e2[active, None]
            + chunk[None, :, 2:3] * n[active, None]
        ).reshape(-1, 3)
        owner = np.repeat(active, len(chunk))
        found = _witnessed(scene, start[owner], dirs)
        count += np.bincount(owner[found], minlength=len(count))
    return count


def _witnessed(scene: ScanScene, origin: FloatArray, dirs: FloatArray) -> BoolArray:
    """Which rays reach, unoccluded, a clear camera point between min clearance and the range."""
    s = scene.settings
    free_m = first_hit_m(scene, origin, dirs)
    found = np.zeros(len(dirs), bool)
    for d in np.arange(s.clearance_m, s.range_m + 1e-9, DISTANCE_STEP_M):
        todo = np.flatnonzero(~found & (free_m > d))
        if not len(todo):
            continue
        found[todo[is_clear(scene, origin[todo] + d * dirs[todo])]] = True
    return found


# ----------------------------------------------------------------------------- figures
def coverage_shares(views: IntArray, samples: BoundSamples) -> dict[str, float | None]:
    """Shares of wall and roof samples seen by >= 1 and >= 3 (None where the site has none)."""
    out: dict[str, float | None] = {}
    for kind, mask in (("wall", ~samples.is_roof), ("roof", samples.is_roof)):
        for k in (1, 3):
            out[f"{kind}_ge{k}"] = round(float((views[mask] >= k).mean()), 4) if mask.any() else None
    return out


def site_coverage(
    site: str | Path,
    plans: Mapping[str, Sequence[PhotoPose]],
    camera: Camera,
    truth: GroundTruth | None = None,
) -> dict[str, Any]:
    """The site's bound and every plan's coverage: ``{"coverage_bound": ..., "coverage": {plan: ...}}``."""
    t0 = time.perf_counter()
    truth = truth if truth is not None else load_truth(site)
    settings = site_settings(site)
    samples = bound_samples(truth)
    scene = scan_scene(truth, settings)
    bound = coverage_shares(bound_views(scene, samples), samples)
    inside = buried(scene, samples.points + RAY_OFFSET_M * samples.normals)
    t1 = time.perf_counter()
    coverage = {
        name: coverage_shares(plan_views(scene, samples, poses, camera), samples)
        for name, poses in plans.items()
    }
    bound |= {
        "samples_wall": int((~samples.is_roof).sum()),
        "samples_roof": int(samples.is_roof.sum()),
        "wall_buried": round(float(inside[~samples.is_roof].mean()), 4) if (~samples.is_roof).any() else None,
        "subsample_m": SUBSAMPLE_M,
        "clearance_m": settings.clearance_m,
        "range_m": settings.range_m,
        "crowded": bool(truth.surroundings),
        "seconds": round(t1 - t0, 1),
        "plans_seconds": round(time.perf_counter() - t1, 1),
    }
    return {"coverage_bound": bound, "coverage": coverage}
