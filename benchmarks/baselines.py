"""Independent baseline surveys for the reconstruction benchmark, built from the site file alone.

The planner's old baseline (``planning.evaluate.baseline_photos``) reused the planner's own
altitudes, gimbal angles and roof grid, so it differed from archcapture's plan only in how the
photos were spaced along a ring. The surveys here borrow nothing from ``planning/``: they read
the site (``missions.site.read_site``) and fly what practitioners fly with Pix4D's circular
missions or QGroundControl's Structure Scan:

* ``uniform``: orbit layers on the loop ``distance_m`` out from the footprint, heights evenly
  spaced so that neighbouring layers share ``vertical_overlap`` of the image height, a photo
  every ``ORBIT_STEP_DEG`` of turn or at ``FRONT_OVERLAP`` frontal overlap (whichever is
  denser), gimbal level, facing the nearest wall; one oblique orbit at 45 deg over the roof edge
  (``distance_m`` above the top, on the same loop, looking at the footprint's centre); and a
  nadir grid over the roof at ``NADIR_FRONT`` / ``NADIR_SIDE`` overlap, ``roof_height_above_m``
  over the top;
* ``nadir``: the mapping flight alone, the same nadir grid over the footprint grown by
  ``distance_m``.

A survey must be flyable: every photo standing inside, or closer than ``min_clearance_m`` to,
anything the site declares (building levels, obstacles, the reconnaissance mesh, the building
mesh, the ground or DEM), or above ``drone.max_altitude_m``, is dropped and counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import shapely
import trimesh

from missions.model import Camera, DroneLimits
from missions.site import SiteGeometry, SitePart
from reconstruction.render import PhotoPose

__all__ = [
    "FRONT_OVERLAP",
    "NADIR_FRONT",
    "NADIR_SIDE",
    "ORBIT_STEP_DEG",
    "Baseline",
    "flight_time_s",
    "nadir_survey",
    "uniform_survey",
]

FloatArray = npt.NDArray[np.float64]

ORBIT_STEP_DEG = 10.0  # Pix4D: one photo every 5-10 deg of orbit
FRONT_OVERLAP = 0.75  # Pix4D: >= 75 % frontal overlap for facades
OBLIQUE_PITCH_DEG = -45.0  # Pix4D's first orbit: 45 deg camera angle
NADIR_FRONT, NADIR_SIDE = 0.75, 0.60  # the usual mapping-flight overlaps


@dataclass(frozen=True)
class Baseline:
    """A baseline survey's photos in flying order, and how many were dropped as unflyable."""

    poses: list[PhotoPose]
    dropped: int


def _footprint(geo: SiteGeometry) -> shapely.Geometry:
    """The target's outline in plan: its levels, else its mesh's shadow."""
    if geo.building:
        return shapely.union_all([p.footprint for p in geo.building])
    assert geo.building_mesh is not None
    tris = geo.building_mesh.vertices[geo.building_mesh.faces][:, :, :2]
    polys = [shapely.Polygon(t) for t in tris if shapely.Polygon(t).area > 1e-6]
    return shapely.union_all(polys).buffer(0.01).buffer(-0.01)


def _top_m(geo: SiteGeometry) -> float:
    if geo.building:
        return max(p.height_m for p in geo.building)
    assert geo.building_mesh is not None
    return float(geo.building_mesh.bounds[1][2])


def _base_m(geo: SiteGeometry) -> float:
    if geo.building:
        return min(p.min_height_m for p in geo.building)
    assert geo.building_mesh is not None
    return float(geo.building_mesh.bounds[0][2])


def _loops(footprint: shapely.Geometry, distance_m: float) -> list[shapely.LinearRing]:
    """The closed loops ``distance_m`` out from the footprint (courtyards are not orbited)."""
    grown = footprint.buffer(distance_m, quad_segs=8)
    return [shapely.LinearRing(p.exterior.coords) for p in getattr(grown, "geoms", [grown])]


def _compass(dx: FloatArray, dy: FloatArray) -> FloatArray:
    """Compass heading (0 north, clockwise) of the direction (dx, dy) in the ENU frame."""
    return np.asarray(np.degrees(np.arctan2(dx, dy)) % 360.0, dtype=float)


def _ring_points(loop: shapely.LinearRing, step_m: float) -> FloatArray:
    n = max(3, math.ceil(loop.length / step_m))
    return shapely.get_coordinates(shapely.line_interpolate_point(loop, np.arange(n) * loop.length / n))


def _orbit_step_m(loop: shapely.LinearRing, image_width_m: float) -> float:
    """The denser of ORBIT_STEP_DEG of turn (on the loop's equal-length circle) and FRONT_OVERLAP."""
    radius = loop.length / (2 * math.pi)
    return min(radius * math.radians(ORBIT_STEP_DEG), image_width_m * (1 - FRONT_OVERLAP))


def layer_heights(
    base_m: float, top_m: float, camera: Camera, distance_m: float, overlap: float
) -> FloatArray:
    """Level-camera layer heights: the first sees the wall's foot, the last its top, neighbours
    share ``overlap`` of the image height on the wall."""
    image_h = camera.footprint_m(distance_m)[1]
    wall = top_m - base_m
    if wall <= image_h:
        return np.array([base_m + wall / 2])
    n = math.ceil((wall - image_h) / (image_h * (1 - overlap))) + 1
    return np.linspace(base_m + image_h / 2, top_m - image_h / 2, n)


def _wall_orbits(geo: SiteGeometry, camera: Camera, start: int) -> list[PhotoPose]:
    plan = geo.site.plan
    footprint = _footprint(geo)
    outline = footprint.boundary
    lowest = _base_m(geo) + plan.min_clearance_m + plan.gps_error_m  # no layer skims the ground
    heights = layer_heights(_base_m(geo), _top_m(geo), camera, plan.distance_m, plan.vertical_overlap)
    poses: list[PhotoPose] = []
    width = camera.footprint_m(plan.distance_m)[0]
    for z in np.maximum(heights, lowest):
        for loop in _loops(footprint, plan.distance_m):
            xy = _ring_points(loop, _orbit_step_m(loop, width))
            near = shapely.get_coordinates(shapely.shortest_line(shapely.points(xy), outline))[1::2]
            heading = _compass(near[:, 0] - xy[:, 0], near[:, 1] - xy[:, 1])
            for p, h in zip(xy, heading, strict=True):
                poses.append(
                    PhotoPose(f"b{start + len(poses):04d}.jpg", np.array([p[0], p[1], z]), float(h), 0.0)
                )
    return poses


def _oblique_orbit(geo: SiteGeometry, camera: Camera, start: int) -> list[PhotoPose]:
    """A 45 deg orbit over the roof edge: ``distance_m`` out and ``distance_m`` above the top."""
    plan = geo.site.plan
    footprint = _footprint(geo)
    centre = footprint.centroid
    z = _top_m(geo) + plan.distance_m
    width = camera.footprint_m(plan.distance_m * math.sqrt(2))[0]
    poses: list[PhotoPose] = []
    for loop in _loops(footprint, plan.distance_m):
        xy = _ring_points(loop, _orbit_step_m(loop, width))
        heading = _compass(centre.x - xy[:, 0], centre.y - xy[:, 1])
        for p, h in zip(xy, heading, strict=True):
            pose = PhotoPose(
                f"b{start + len(poses):04d}.jpg", np.array([p[0], p[1], z]), float(h), OBLIQUE_PITCH_DEG
            )
            poses.append(pose)
    return poses


def _nadir_grid(
    area: shapely.Geometry, z: float, above_m: float, camera: Camera, start: int
) -> list[PhotoPose]:
    """A lawnmower over ``area``'s minimum rotated rectangle, lines along its long side."""
    across = camera.footprint_m(above_m)[0] * (1 - NADIR_SIDE)  # the image's long side across the lines
    along = camera.footprint_m(above_m)[1] * (1 - NADIR_FRONT)
    rect = np.asarray(shapely.minimum_rotated_rectangle(area).exterior.coords)[:4]
    e1, e2 = rect[1] - rect[0], rect[3] - rect[0]
    if np.linalg.norm(e1) < np.linalg.norm(e2):
        e1, e2 = e2, e1
    l1, l2 = float(np.linalg.norm(e1)), float(np.linalg.norm(e2))
    u, v = e1 / l1, e2 / l2
    heading = float(_compass(np.array([u[0]]), np.array([u[1]]))[0])
    poses: list[PhotoPose] = []
    lines = max(1, math.ceil(l2 / across) + 1)
    for i, b in enumerate(np.linspace(0.0, l2, lines)):
        stops = np.linspace(0.0, l1, max(1, math.ceil(l1 / along) + 1))
        for a in stops if i % 2 == 0 else stops[::-1]:
            xy = rect[0] + a * u + b * v
            h = heading if i % 2 == 0 else (heading + 180.0) % 360.0
            poses.append(PhotoPose(f"b{start + len(poses):04d}.jpg", np.array([xy[0], xy[1], z]), h, -90.0))
    return poses


# ----------------------------------------------------------------------------- flyability
def _prism_distance(part: SitePart, p: FloatArray) -> FloatArray:
    """3-D distance of points from a declared prism (0 inside)."""
    dh = shapely.distance(part.footprint, shapely.points(p[:, :2]))
    dz = np.maximum(np.maximum(part.min_height_m - p[:, 2], p[:, 2] - part.height_m), 0.0)
    return np.asarray(np.hypot(dh, dz), dtype=float)


def _mesh_distance(mesh: trimesh.Trimesh, p: FloatArray) -> FloatArray:
    """Distance of points from a mesh's surface; 0 for points under it (a DSM is solid below)."""
    _, distance, _ = trimesh.proximity.closest_point(mesh, p)  # type: ignore[no-untyped-call]
    under = mesh.ray.intersects_any(p, np.tile([0.0, 0.0, 1.0], (len(p), 1)))
    return np.where(under, 0.0, np.asarray(distance, dtype=float))


def _ground_z(geo: SiteGeometry, p: FloatArray) -> FloatArray:
    """The ground under each point: the DEM's where the site has one, else the origin's height (0)."""
    dem = geo.dem
    if dem is None:
        return np.zeros(len(p))
    col = np.clip(((p[:, 0] - dem.x0) / dem.res).astype(int), 0, dem.z.shape[1] - 1)
    row = np.clip(((p[:, 1] - dem.y0) / dem.res).astype(int), 0, dem.z.shape[0] - 1)
    return np.nan_to_num(dem.z[row, col], nan=0.0)


def flyable(geo: SiteGeometry, poses: list[PhotoPose]) -> npt.NDArray[np.bool_]:
    """Which photos stand clear of everything the site declares, under the altitude limit."""
    if not poses:
        return np.zeros(0, bool)
    p = np.array([pose.position for pose in poses], dtype=float)
    clearance = geo.site.plan.min_clearance_m
    nearest = p[:, 2] - _ground_z(geo, p)
    for part in (*geo.building, *geo.obstacles):
        nearest = np.minimum(nearest, _prism_distance(part, p))
    for mesh in (geo.site_mesh, geo.building_mesh):
        if mesh is not None:
            nearest = np.minimum(nearest, _mesh_distance(mesh, p))
    return np.asarray((nearest >= clearance) & (p[:, 2] <= geo.site.drone.max_altitude_m), dtype=bool)


def _keep_flyable(geo: SiteGeometry, poses: list[PhotoPose]) -> Baseline:
    ok = flyable(geo, poses)
    kept = [p for p, good in zip(poses, ok, strict=True) if good]
    return Baseline(
        [PhotoPose(f"b{i:04d}.jpg", p.position, p.heading_deg, p.pitch_deg) for i, p in enumerate(kept)],
        int((~ok).sum()),
    )


# ----------------------------------------------------------------------------- the surveys
def uniform_survey(geo: SiteGeometry) -> Baseline:
    """Wall orbits, a 45 deg orbit over the roof edge and a nadir roof grid, from the site alone."""
    camera = geo.site.camera.to_camera()
    plan = geo.site.plan
    walls = _wall_orbits(geo, camera, 0)
    oblique = _oblique_orbit(geo, camera, len(walls))
    top = _top_m(geo)
    roof = _nadir_grid(
        _footprint(geo),
        top + plan.roof_height_above_m,
        plan.roof_height_above_m,
        camera,
        len(walls) + len(oblique),
    )
    return _keep_flyable(geo, walls + oblique + roof)


def nadir_survey(geo: SiteGeometry) -> Baseline:
    """The mapping flight alone: a nadir grid over the footprint grown by ``distance_m``."""
    camera = geo.site.camera.to_camera()
    plan = geo.site.plan
    area = _footprint(geo).buffer(plan.distance_m)
    z = _top_m(geo) + plan.roof_height_above_m
    return _keep_flyable(geo, _nadir_grid(area, z, plan.roof_height_above_m, camera, 0))


def flight_time_s(poses: list[PhotoPose], drone: DroneLimits) -> float:
    """Legs between photos at cruise speed plus a stop and hold per photo: one estimator for every plan."""
    path = np.array([p.position for p in poses], dtype=float)
    legs = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if len(path) > 1 else 0.0
    return legs / drone.cruise_speed_m_s + len(poses) * (drone.photo_hold_s + drone.waypoint_overhead_s)
