"""The ground truth: the site as solid geometry, and the wall and roof samples completeness is counted on.

Built from the site file alone (``missions.site.read_site``), never from the plan, so a plan
cannot make its own check easier. The scene is the building (level extrusions, or the building
mesh), every obstacle extruded from its footprint, the site's surroundings where it has them, and
a ground square reaching ``GROUND_MARGIN_M`` past everything.

The surroundings (trees, neighbours, terrain: what occludes and clutters real photos) are the
reconnaissance mesh or DSM, and the DEM as a height field. A DSM also holds the target itself,
smeared a cell or more outside its walls; its faces over the target's zone (the footprint grown by
``planning.sitemodel.smear_m``, the zone the planner treats as the target's own) are dropped, and
the ring between the walls and the zone's edge is closed by flat ground at the lowest height the
mesh has round the zone, so the walls stand free and nothing hangs in front of them.

Surface samples lie every ``SAMPLE_SPACING_M`` on each level's exterior walls and roof. A sample
on a face that another part of the building or a declared obstacle covers (the floor under a
set-back storey, the party wall a terraced neighbour is built against) is dropped: no camera can
see it and no reconstruction can reach it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import shapely
import trimesh
from shapely.geometry.base import BaseGeometry

from missions.errors import SiteError
from missions.site import DemGrid, SiteGeometry, SitePart, read_site
from planning.sitemodel import smear_m

__all__ = [
    "GROUND_MARGIN_M",
    "SAMPLE_SPACING_M",
    "GroundTruth",
    "SurfaceSamples",
    "concatenate",
    "load_truth",
]

FloatArray = npt.NDArray[np.float64]

SAMPLE_SPACING_M = 0.25  # the surface sample spacing for completeness
GROUND_MARGIN_M = 40.0  # the ground reaches this far past the building and obstacles
COVERED_TOLERANCE_M = 0.02  # a sample this close inside another part's solid is hidden by it


@dataclass(frozen=True)
class SurfaceSamples:
    """Points on the building's visible walls and roofs; ``level`` indexes ``GroundTruth.level_names``."""

    points: FloatArray  # (N, 3) local metres
    level: npt.NDArray[np.int64]  # (N,)
    is_roof: npt.NDArray[np.bool_]  # (N,)


@dataclass(frozen=True)
class GroundTruth:
    """The site as meshes in the local ENU frame, and the samples that completeness is counted on."""

    name: str
    building: trimesh.Trimesh
    obstacles: tuple[trimesh.Trimesh, ...]
    ground: trimesh.Trimesh
    surroundings: tuple[trimesh.Trimesh, ...]  # the reconnaissance mesh (target zone cut out), the DEM
    level_names: tuple[str, ...]
    samples: SurfaceSamples
    building_bounds: FloatArray  # (2, 3) min and max corner

    @property
    def scene_mesh(self) -> trimesh.Trimesh:
        """Everything a ray or a reconstructed point can meet, as one mesh."""
        return concatenate([self.building, *self.obstacles, *self.surroundings, self.ground])


def concatenate(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """One mesh of several (trimesh's own is typed loosely)."""
    joined = trimesh.util.concatenate(meshes)
    assert isinstance(joined, trimesh.Trimesh)
    return joined


def _extrude(part: SitePart) -> trimesh.Trimesh:
    """One level or obstacle as a closed prism between its min and max height."""
    polygons = list(getattr(part.footprint, "geoms", [part.footprint]))
    meshes = []
    for polygon in polygons:
        prism = trimesh.creation.extrude_polygon(polygon, part.height_m - part.min_height_m)
        prism.apply_translation((0.0, 0.0, part.min_height_m))
        meshes.append(prism)
    return concatenate(meshes)


def _ring_samples(ring: FloatArray, spacing_m: float) -> FloatArray:
    """Points every ``spacing_m`` along a closed ring, each in the middle of its step."""
    segments = np.diff(ring, axis=0)
    lengths = np.hypot(segments[:, 0], segments[:, 1])
    cumulative = np.concatenate([[0.0], np.cumsum(lengths)])
    along = np.arange(spacing_m / 2, cumulative[-1], spacing_m)
    return np.column_stack([np.interp(along, cumulative, ring[:, i]) for i in range(2)])


def _part_samples(part: SitePart, spacing_m: float) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Wall points (every ring, holes too) and roof points (a grid inside the footprint) of one part."""
    walls: list[FloatArray] = []
    heights = np.arange(part.min_height_m + spacing_m / 2, part.height_m, spacing_m)
    for polygon in getattr(part.footprint, "geoms", [part.footprint]):
        for ring in [polygon.exterior, *polygon.interiors]:
            xy = _ring_samples(np.asarray(ring.coords, dtype=float), spacing_m)
            grid = np.repeat(xy, len(heights), axis=0)
            walls.append(np.column_stack([grid, np.tile(heights, len(xy))]))
    x0, y0, x1, y1 = part.footprint.bounds
    gx, gy = np.meshgrid(
        np.arange(x0 + spacing_m / 2, x1, spacing_m), np.arange(y0 + spacing_m / 2, y1, spacing_m)
    )
    inside = shapely.contains_xy(part.footprint, gx.ravel(), gy.ravel())
    roof = np.column_stack(
        [gx.ravel()[inside], gy.ravel()[inside], np.full(int(inside.sum()), part.height_m)]
    )
    wall = np.concatenate(walls) if walls else np.zeros((0, 3))
    points = np.concatenate([wall, roof])
    return points, np.concatenate([np.zeros(len(wall), bool), np.ones(len(roof), bool)])


def _hidden_by(points: FloatArray, part: SitePart) -> npt.NDArray[np.bool_]:
    """Samples on or inside another part's solid (within the tolerance): covered faces."""
    grown = part.footprint.buffer(COVERED_TOLERANCE_M)
    inside = shapely.contains_xy(grown, points[:, 0], points[:, 1])
    tol = COVERED_TOLERANCE_M
    return np.asarray(
        inside & (points[:, 2] >= part.min_height_m - tol) & (points[:, 2] <= part.height_m + tol), dtype=bool
    )


def _covered(points: FloatArray, parts: tuple[SitePart, ...]) -> npt.NDArray[np.bool_]:
    """Samples on or inside any of ``parts``' solids: faces no camera can see."""
    covered = np.zeros(len(points), bool)
    for part in parts:
        covered |= _hidden_by(points, part)
    return covered


def _level_samples(parts: tuple[SitePart, ...], spacing_m: float) -> SurfaceSamples:
    """Samples of every level, without those covered by another level."""
    points, levels, roofs = [], [], []
    for index, part in enumerate(parts):
        pts, roof = _part_samples(part, spacing_m)
        keep = ~_covered(pts, parts[:index] + parts[index + 1 :])
        points.append(pts[keep])
        roofs.append(roof[keep])
        levels.append(np.full(int(keep.sum()), index, dtype=np.int64))
    return SurfaceSamples(np.concatenate(points), np.concatenate(levels), np.concatenate(roofs))


def _uncovered(samples: SurfaceSamples, obstacles: tuple[SitePart, ...]) -> SurfaceSamples:
    """``samples`` without those an obstacle's solid covers: the party wall a terraced neighbour is
    built against, which no camera can see and no reconstruction can reach.

    Kept, they made 71 % of the Den Haag row's wall samples (2976 of 4192), so that no plan could
    reach more than 29 % of its walls and the wall figures there said nothing about a plan."""
    keep = ~_covered(samples.points, obstacles)
    return SurfaceSamples(samples.points[keep], samples.level[keep], samples.is_roof[keep])


def _mesh_samples(mesh: trimesh.Trimesh, spacing_m: float) -> SurfaceSamples:
    """Samples of a building mesh: walls (near-vertical faces) and roofs (upward faces), one level."""
    count = max(1, int(mesh.area / spacing_m**2))
    points, faces = trimesh.sample.sample_surface_even(mesh, count, radius=spacing_m * 0.7, seed=0)
    nz = mesh.face_normals[faces, 2]
    keep = nz > -0.5  # floors and overhang undersides are not surveyed
    return SurfaceSamples(
        np.asarray(points[keep], dtype=float), np.zeros(int(keep.sum()), np.int64), np.asarray(nz[keep] > 0.7)
    )


def _ground(bounds: FloatArray, z: float = 0.0) -> trimesh.Trimesh:
    """A flat ground square at height ``z``, facing up, reaching past everything."""
    (x0, y0, _), (x1, y1, _) = bounds
    m = GROUND_MARGIN_M
    corners = np.array([[x0 - m, y0 - m, z], [x1 + m, y0 - m, z], [x1 + m, y1 + m, z], [x0 - m, y1 + m, z]])
    return trimesh.Trimesh(corners, np.array([[0, 1, 2], [0, 2, 3]]), process=False)


def _flat(region: BaseGeometry, z: float) -> trimesh.Trimesh | None:
    """``region`` (polygons, holes kept) triangulated at height ``z``, facing up; None when empty."""
    meshes = []
    for polygon in getattr(region, "geoms", [region]):
        if polygon.is_empty or polygon.area < 1e-6:
            continue
        vertices, faces = trimesh.creation.triangulate_polygon(polygon)
        meshes.append(trimesh.Trimesh(np.column_stack([vertices, np.full(len(vertices), z)]), faces))
    return concatenate(meshes) if meshes else None


def _without_target(mesh: trimesh.Trimesh, footprint: BaseGeometry) -> list[trimesh.Trimesh]:
    """The reconnaissance mesh less its faces over the target's zone, and flat ground filling the zone."""
    zone = footprint.buffer(smear_m(mesh))
    centres = mesh.triangles_center
    inside = shapely.contains_xy(zone, centres[:, 0], centres[:, 1])
    kept = mesh.submesh([np.flatnonzero(~inside)], append=True) if (~inside).any() else None
    ring = zone.buffer(2.0).difference(zone)
    verts = mesh.vertices
    near = shapely.contains_xy(ring, verts[:, 0], verts[:, 1])
    base = float(verts[near, 2].min()) if near.any() else float(verts[:, 2].min())
    out = [m for m in (kept, _flat(zone.difference(footprint.buffer(-0.01)), base)) if m is not None]
    return [m for m in out if isinstance(m, trimesh.Trimesh) and len(m.faces)]


def _dem_mesh(dem: DemGrid) -> trimesh.Trimesh | None:
    """The DEM's valid cells as a height field (two triangles per square of four valid centres)."""
    z = np.asarray(dem.z, dtype=float)
    ny, nx = z.shape
    if ny < 2 or nx < 2:
        return None
    gx, gy = np.meshgrid(dem.x0 + dem.res * np.arange(nx), dem.y0 + dem.res * np.arange(ny))
    vertices = np.column_stack([gx.ravel(), gy.ravel(), np.nan_to_num(z).ravel()])
    idx = np.arange(ny * nx).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    valid = np.isfinite(z)
    ok = (valid[:-1, :-1] & valid[:-1, 1:] & valid[1:, 1:] & valid[1:, :-1]).ravel()
    faces = np.vstack(
        [
            np.column_stack([a.ravel(), b.ravel(), c.ravel()])[ok],
            np.column_stack([a.ravel(), c.ravel(), d.ravel()])[ok],
        ]
    )
    return trimesh.Trimesh(vertices, faces, process=True) if len(faces) else None


def _surroundings(geo: SiteGeometry, footprint: BaseGeometry) -> tuple[trimesh.Trimesh, ...]:
    """What stands round the target beyond the declared obstacles: reconnaissance mesh, DEM."""
    out: list[trimesh.Trimesh] = []
    if geo.site_mesh is not None:
        out += _without_target(geo.site_mesh, footprint)
    if geo.dem is not None:
        terrain = _dem_mesh(geo.dem)
        if terrain is not None:
            out.append(terrain)
    return tuple(out)


def _footprint(building: trimesh.Trimesh, parts: tuple[SitePart, ...]) -> BaseGeometry:
    """The target's footprint: its levels' union, or the building mesh's outline from above."""
    if parts:
        return shapely.union_all([p.footprint for p in parts])
    hull = building.vertices[:, :2]
    return shapely.MultiPoint([tuple(v) for v in hull]).convex_hull


def load_truth(site_path: str | Path, *, spacing_m: float = SAMPLE_SPACING_M) -> GroundTruth:
    """The ground truth of the site file at ``site_path`` (SiteError for a bad site)."""
    geo = read_site(site_path)
    if geo.building:
        building = concatenate([_extrude(p) for p in geo.building])
        samples = _level_samples(geo.building, spacing_m)
        names = tuple(p.label or f"level {i + 1}" for i, p in enumerate(geo.building))
    elif geo.building_mesh is not None:
        building = geo.building_mesh
        samples = _mesh_samples(building, spacing_m)
        names = ("building",)
    else:  # read_site refuses a site without either
        raise SiteError("the site has no building", source=str(site_path))
    samples = _uncovered(samples, geo.obstacles)
    obstacles = tuple(_extrude(p) for p in geo.obstacles)
    surroundings = _surroundings(geo, _footprint(building, geo.building))
    everything = concatenate([building, *obstacles, *surroundings])
    # under the surroundings' terrain where they have one (no two grounds fighting in one place)
    floor = min(0.0, float(everything.bounds[0][2]) - 0.05) if surroundings else 0.0
    return GroundTruth(
        name=geo.name,
        building=building,
        obstacles=obstacles,
        ground=_ground(np.asarray(everything.bounds, dtype=float), floor),
        surroundings=surroundings,
        level_names=names,
        samples=samples,
        building_bounds=np.asarray(building.bounds, dtype=float),
    )
