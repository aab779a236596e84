"""The ground truth: the site as solid geometry, and the wall and roof samples completeness is counted on.

Built from the site file alone (``missions.site.read_site``), never from the plan, so a plan
cannot make its own check easier. The scene is the building (level extrusions, or the building
mesh), every obstacle extruded from its footprint, and a ground square reaching
``GROUND_MARGIN_M`` past everything. The reconnaissance mesh is left out: it is a stand-in for
the real site that overlaps the building and the obstacles, and would count their surfaces twice.

Surface samples lie every ``SAMPLE_SPACING_M`` on each level's exterior walls and roof. A sample
on a face that another part of the building covers (a party wall, the floor under a set-back
storey) is dropped: no camera can see it and no reconstruction can reach it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import shapely
import trimesh

from missions.errors import SiteError
from missions.site import SitePart, read_site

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
    level_names: tuple[str, ...]
    samples: SurfaceSamples
    building_bounds: FloatArray  # (2, 3) min and max corner

    @property
    def scene_mesh(self) -> trimesh.Trimesh:
        """Everything a ray or a reconstructed point can meet, as one mesh."""
        return concatenate([self.building, *self.obstacles, self.ground])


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


def _level_samples(parts: tuple[SitePart, ...], spacing_m: float) -> SurfaceSamples:
    """Samples of every level, without those covered by another level."""
    points, levels, roofs = [], [], []
    for index, part in enumerate(parts):
        pts, roof = _part_samples(part, spacing_m)
        keep = np.ones(len(pts), bool)
        for other_index, other in enumerate(parts):
            if other_index != index:
                keep &= ~_hidden_by(pts, other)
        points.append(pts[keep])
        roofs.append(roof[keep])
        levels.append(np.full(int(keep.sum()), index, dtype=np.int64))
    return SurfaceSamples(np.concatenate(points), np.concatenate(levels), np.concatenate(roofs))


def _mesh_samples(mesh: trimesh.Trimesh, spacing_m: float) -> SurfaceSamples:
    """Samples of a building mesh: walls (near-vertical faces) and roofs (upward faces), one level."""
    count = max(1, int(mesh.area / spacing_m**2))
    points, faces = trimesh.sample.sample_surface_even(mesh, count, radius=spacing_m * 0.7, seed=0)
    nz = mesh.face_normals[faces, 2]
    keep = nz > -0.5  # floors and overhang undersides are not surveyed
    return SurfaceSamples(
        np.asarray(points[keep], dtype=float), np.zeros(int(keep.sum()), np.int64), np.asarray(nz[keep] > 0.7)
    )


def _ground(bounds: FloatArray) -> trimesh.Trimesh:
    """A flat ground square at z = 0, facing up, reaching past everything."""
    (x0, y0, _), (x1, y1, _) = bounds
    m = GROUND_MARGIN_M
    corners = np.array([[x0 - m, y0 - m, 0], [x1 + m, y0 - m, 0], [x1 + m, y1 + m, 0], [x0 - m, y1 + m, 0]])
    return trimesh.Trimesh(corners, np.array([[0, 1, 2], [0, 2, 3]]), process=False)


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
    obstacles = tuple(_extrude(p) for p in geo.obstacles)
    everything = concatenate([building, *obstacles])
    return GroundTruth(
        name=geo.name,
        building=building,
        obstacles=obstacles,
        ground=_ground(np.asarray(everything.bounds, dtype=float)),
        level_names=names,
        samples=samples,
        building_bounds=np.asarray(building.bounds, dtype=float),
    )
