"""The target building at one height: level footprints or a slice of the building mesh (sec. 4.2).

Two views are needed at a mission altitude ``a``: the *walls* to photograph (the slice at the
band's height) and the *clearance building* (every part within the vertical clearance above or
below ``a``), which the path must keep away from. Mesh slices are made robust to meshes that are
not watertight by :func:`slice_mesh`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
import trimesh
from shapely.geometry.base import BaseGeometry

from planning.geometry import EMPTY, as_polygons
from planning.scene import Scene

__all__ = [
    "MeshSlice",
    "building_at",
    "clearance_building_at",
    "footprint_all",
    "roof_surfaces",
    "slice_mesh",
]

ROOF_STEP_M = 0.25  # levels whose tops differ by less than this (in a chain) share one roof surface

OPEN_WALL_HALF_WIDTH_M = 0.25  # open (unclosable) section lines become walls this thick
SNAP_DECIMALS = 5  # section end points are rounded to 10 um before they are joined
SLIVER_CLOSE_M = 0.3  # gaps between building parts narrower than twice this are closed
MIN_HOLE_AREA_M2 = 4.0  # holes smaller than this are not courtyards but data slivers
CLOSE_GAP_M = 0.5  # gaps up to twice this are always closed
CLOSE_FRACTION = 0.35  # an open section line is closed when its ends are this close relative to its length


@dataclass(frozen=True)
class MeshSlice:
    """Polygons of a horizontal mesh section, and how many open pieces had to be thickened."""

    polygons: BaseGeometry
    open_pieces: int  # open section lines that could not be closed (kept as thin walls)
    closed_pieces: int = 0  # open section lines closed by joining their ends


def _union_of_near_equal(a: BaseGeometry, b: BaseGeometry) -> BaseGeometry:
    """``a`` united with ``b``, nearly the same shape (a closing and what it closed).

    GEOS's overlay can drop a hole that both carry, a hair apart (a courtyard at some rotations
    came out filled in: 96 m2 of wall left out). When ``a`` covers ``b`` (to 0.1 um) the union is
    ``a``, and a union that came out larger than that is replaced by it.
    """
    union = shapely.union_all([a, b])
    if union.area > a.area + 1e-6 and a.buffer(1e-7).covers(b):
        return a
    return union


def _clean(geom: BaseGeometry) -> BaseGeometry:
    """Valid polygons with slivers between parts and tiny holes closed (morphological closing)."""
    polys = as_polygons(shapely.make_valid(geom))
    if not polys:
        return EMPTY
    merged = shapely.union_all(polys)
    closed = merged.buffer(SLIVER_CLOSE_M, quad_segs=2, join_style="mitre").buffer(
        -SLIVER_CLOSE_M, quad_segs=2, join_style="mitre"
    )
    closed = _union_of_near_equal(closed, merged)
    out = []
    for p in as_polygons(closed):
        holes = [h for h in p.interiors if shapely.Polygon(h).area >= MIN_HOLE_AREA_M2]
        out.append(shapely.Polygon(p.exterior, holes))
    return shapely.union_all(out) if out else EMPTY


def slice_mesh(mesh: trimesh.Trimesh, z: float, *, close_open: bool = True) -> MeshSlice:
    """The section of ``mesh`` at height ``z`` as polygons (even-odd filled closed loops).

    Section lines that do not close (an open wall, a hole in the mesh) cannot be filled; they
    are thickened into thin walls, and with ``close_open`` small gaps are bridged and the
    enclosed area filled, so a wall with a missing face still blocks the way.
    """
    segs = trimesh.intersections.mesh_plane(  # type: ignore[no-untyped-call]  # trimesh ships no hints here
        mesh, plane_normal=[0.0, 0.0, 1.0], plane_origin=[0.0, 0.0, z]
    )
    if len(segs) == 0:
        return MeshSlice(EMPTY, 0, 0)
    # snap the section's end points so shared vertices of neighbouring faces meet exactly
    lines = shapely.linestrings(np.round(np.asarray(segs)[:, :, :2], SNAP_DECIMALS))
    merged = shapely.line_merge(shapely.union_all(lines))
    faces, cuts, dangles, invalid = shapely.polygonize_full([merged])
    face_list = as_polygons(faces)
    filled = EMPTY
    if face_list:
        shells = np.array([shapely.Polygon(f.exterior) for f in face_list], dtype=object)
        reps = np.array([f.representative_point() for f in face_list], dtype=object)
        depth = shapely.contains(shells[:, None], reps[None, :]).sum(axis=0)
        keep = [f for f, d in zip(face_list, depth, strict=True) if d % 2 == 1]
        filled = shapely.union_all(keep) if keep else EMPTY
    open_geoms = [g for g in (cuts, dangles, invalid) if g is not None and not g.is_empty]
    open_lines = [
        part for g in open_geoms for part in shapely.get_parts(shapely.line_merge(shapely.union_all(g)))
    ]
    n_open = len(open_lines)
    n_closed = 0
    if n_open:
        closed_now, walls = [], []
        for line in open_lines:
            coords = np.asarray(line.coords)
            gap = float(np.hypot(*(coords[-1, :2] - coords[0, :2]))) if len(coords) > 2 else np.inf
            if close_open and gap <= max(2.0 * CLOSE_GAP_M, CLOSE_FRACTION * line.length):
                closed_now.append(shapely.make_valid(shapely.Polygon(coords[:, :2])))
            walls.append(line.buffer(OPEN_WALL_HALF_WIDTH_M, quad_segs=2))
        filled = shapely.union_all([filled, *closed_now, *walls])
        n_closed = len(closed_now)
        n_open -= n_closed
    return MeshSlice(_clean(filled), n_open, n_closed)


def footprint_all(scene: Scene) -> BaseGeometry:
    """The building's whole footprint (all levels, or the mesh's section at mid-height and base)."""
    if scene.levels:
        return _clean(shapely.union_all([lv.footprint for lv in scene.levels]))
    assert scene.building_mesh is not None
    lo, hi = scene.building_mesh.bounds[:, 2]
    zs = np.linspace(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo), 5)
    return _clean(shapely.union_all([slice_mesh(scene.building_mesh, float(z)).polygons for z in zs]))


def building_at(scene: Scene, z: float) -> BaseGeometry:
    """The walls to photograph: the building's horizontal section at height ``z``."""
    if scene.levels:
        parts = [lv.footprint for lv in scene.levels if lv.min_height_m <= z <= lv.height_m]
        return _clean(shapely.union_all(parts)) if parts else EMPTY
    assert scene.building_mesh is not None
    return slice_mesh(scene.building_mesh, z).polygons


def clearance_building_at(
    scene: Scene, altitude: float, vertical_clearance: float, below: float | None = None
) -> BaseGeometry:
    """Every part of the building within ``vertical_clearance`` of ``altitude`` (within ``below``
    under it, when given), as one footprint."""
    lo = altitude - (vertical_clearance if below is None else below)
    hi = altitude + vertical_clearance
    if scene.levels:
        parts = [lv.footprint for lv in scene.levels if lv.min_height_m < hi and lv.height_m > lo]
        return _clean(shapely.union_all(parts)) if parts else EMPTY
    assert scene.building_mesh is not None
    bottom, top = scene.building_mesh.bounds[:, 2]
    zs = [z for z in np.linspace(lo, hi, 5) if bottom <= z <= top]
    if not zs:
        return EMPTY
    return _clean(shapely.union_all([slice_mesh(scene.building_mesh, float(z)).polygons for z in zs]))


def roof_surfaces(scene: Scene) -> list[tuple[float, BaseGeometry]]:
    """Every roof surface, highest first: (top, the part of the levels with that top that no higher
    level covers) -- the top roof, set-back terraces and lower wings alike. A building given as a
    mesh has one: its whole footprint at its top."""
    if not scene.levels:
        return [(scene.building_top_m, footprint_all(scene))]
    groups: list[list[float]] = []
    for h in sorted({lv.height_m for lv in scene.levels}, reverse=True):
        if groups and groups[-1][-1] - h <= ROOF_STEP_M:
            groups[-1].append(h)
        else:
            groups.append([h])
    out: list[tuple[float, BaseGeometry]] = []
    for heights in groups:
        top, bottom = heights[0], heights[-1]
        mine = [lv for lv in scene.levels if bottom - 1e-9 <= lv.height_m <= top + 1e-9]
        higher = [lv.footprint for lv in scene.levels if lv.height_m > top + 1e-9]
        exposed = shapely.union_all([lv.footprint for lv in mine])
        if higher:
            exposed = exposed.difference(shapely.union_all(higher))
        exposed = _clean(exposed)
        if not exposed.is_empty and exposed.area > MIN_HOLE_AREA_M2 / 4:
            out.append((max(lv.height_m for lv in mine), exposed))
    return out
