"""The site model: one occupancy geometry of the whole site that every stage reads.

Everything the site's data shows becomes *solids*, prisms from a bottom (None: the ground) to a
top in local z:

* the target's levels and the declared obstacles (exact polygons, standing on the ground under
  them: the lowest ground under the target, as OpenStreetMap's ``height`` counts, the highest
  under an obstacle, which errs on the safe side);
* the reconnaissance mesh, *rasterised* instead of sliced: vertical rays (Embree) at every
  cell's corners and centre give each cell a conservative column top and, where a true 3-D mesh
  leaves a gap of at least ``MIN_GAP_M`` (a bridge, an overhang), an elevated interval. A 2.5D
  DSM (one hit a ray, open at its border, noisy, non-manifold) needs nothing closed, so nothing can
  fail to close. Mesh vertices are binned into their cells too, so a thin pole is not missed;
* the terrain: from a DEM GeoTIFF when the site gives one, else the mesh's lowest surface with
  objects removed by a morphological opening (a DSM's classic ground filter), else flat z = 0.

Raster heights become nested regions on a ``HEIGHT_STEP_M`` ladder (cells above t_k, standing to
t_k + step), so a cross-section at any height is one polygon and every height is rounded *up*.
The planner's obstacle maps, the take-off column, the over-the-roof access and the safety check
(``Survey.solids``) all read these solids: one geometry, not a slice per stage.

The target's own DSM cells are kept (a DSM smears its walls over a cell or two, and a tree crown
may overhang the wall: all of it must be kept clear of); cells within ``SMEAR_M`` of the
footprint only count as the *building* (kept ``min_clearance_m`` from) rather than as an
obstacle (kept the GPS margin from, and occluding the view).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import rasterio.features
import shapely
import trimesh
from affine import Affine
from scipy import ndimage
from shapely.geometry.base import BaseGeometry

from missions.site import DemGrid, SitePart
from planning.geometry import EMPTY, FloatArray

__all__ = [
    "CELL_M",
    "HEIGHT_STEP_M",
    "SMEAR_M",
    "TERRAIN_STEP_M",
    "Raster",
    "SiteModel",
    "Solid",
    "build_site_model",
    "prism",
    "ring_ground",
    "smear_m",
]

CELL_M = 0.5  # raster cell of the mesh and terrain model
HEIGHT_STEP_M = 0.5  # the mesh's object heights are rounded up to this ladder
TERRAIN_STEP_M = 0.2  # ... the ground's to this one (a layer 2 m over it loses no more than this)
TERRAIN_SMOOTH_M = 0.2  # terrain contours are simplified outwards by at most this
OBJECT_MIN_HEIGHT_M = 0.5  # mesh surface this far above the ground is an object, not terrain
MIN_GAP_M = 3.0  # a free gap under an overhang lower than this is filled (nothing flies through it)
MODEL_MARGIN_M = 70.0  # the raster reaches this far beyond the target's footprint
SMEAR_M = 1.5  # the DSM's target walls smear at least this far outside the footprint (see smear_m)
DTM_WINDOW_M = 20.0  # the ground filter removes anything (but the target) not holding a square this wide
DTM_SMOOTH_M = 3.0
MESH_GROUND_COVERAGE = 0.8  # a mesh covering less of the modelled area has no ground surface to read
RING_OUT_M = 0.5  # the ground under a footprint is read this far outside it (the walls' foot)

Kind = Literal["building", "obstacle", "terrain"]


@dataclass(frozen=True)
class Raster:
    """Values on cell centres ``x0 + j res``, ``y0 + i res`` (row i = y index); NaN = no data."""

    x0: float
    y0: float
    res: float
    z: FloatArray  # (ny, nx)

    def centres(self) -> tuple[FloatArray, FloatArray]:
        """Cell-centre coordinates as two (ny, nx) arrays."""
        ny, nx = self.z.shape
        return np.meshgrid(self.x0 + np.arange(nx) * self.res, self.y0 + np.arange(ny) * self.res)

    @functools.cached_property
    def _filled(self) -> FloatArray:
        """The values with no-data cells set to the lowest value (for interpolation)."""
        low = float(np.nanmin(self.z)) if np.isfinite(self.z).any() else 0.0
        return np.where(np.isfinite(self.z), self.z, low)

    def sample(self, xy: FloatArray) -> FloatArray:
        """Bilinear values at points (N, 2); NaN outside the raster."""
        pts = np.atleast_2d(np.asarray(xy, float))
        cols = (pts[:, 0] - self.x0) / self.res
        rows = (pts[:, 1] - self.y0) / self.res
        out: FloatArray = ndimage.map_coordinates(self._filled, [rows, cols], order=1, mode="nearest")
        ny, nx = self.z.shape
        outside = (cols < -0.5) | (rows < -0.5) | (cols > nx - 0.5) | (rows > ny - 0.5)
        out[outside] = np.nan
        return out

    def region(self, mask: np.ndarray) -> BaseGeometry:
        """The union of the cells (full squares) where ``mask`` is set, as polygons."""
        if not mask.any():
            return EMPTY
        # polygonise only the rows and columns that hold a set cell: a ladder's upper rungs are small
        rows = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask.any(axis=0))
        i0, i1, j0, j1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
        window = np.ascontiguousarray(mask[i0:i1, j0:j1])
        x0 = self.x0 + (j0 - 0.5) * self.res
        y0 = self.y0 + (i0 - 0.5) * self.res
        transform = Affine(self.res, 0.0, x0, 0.0, self.res, y0)
        shapes = rasterio.features.shapes(
            window.astype(np.uint8), mask=window, transform=transform, connectivity=4
        )
        polys = [shapely.geometry.shape(geom) for geom, _ in shapes]
        return shapely.union_all(polys)


@dataclass(frozen=True)
class Solid:
    """A prism: ``footprint`` from ``bottom_m`` (None: the ground below) up to ``top_m`` (local z)."""

    footprint: BaseGeometry
    bottom_m: float | None
    top_m: float
    kind: Kind
    label: str = ""
    target: bool = False  # part of the building being surveyed
    declared: bool = False  # from the site file's GeoJSON (not the mesh, not the terrain)
    ground_m: float = 0.0  # the ground it stands on (declared parts)

    def stands_in(self, lo: float, hi: float) -> bool:
        """Whether the prism meets the heights ``(lo, hi)``."""
        return self.top_m > lo and (self.bottom_m is None or self.bottom_m < hi)


@dataclass(frozen=True)
class SiteModel:
    """The solids of the site, its ground, and what they were made from."""

    solids: tuple[Solid, ...]
    ground: Raster | None  # None: flat ground at z = 0
    surface: Raster | None  # the mesh's highest surface per cell (for the report)
    target_zone: BaseGeometry  # footprint grown by SMEAR_M
    building_base_m: float  # the lowest ground round the target
    notes: tuple[str, ...] = field(default=())

    def ground_at(self, xy: FloatArray) -> FloatArray:
        """Ground height (local z) at points (N, 2); 0 without a terrain model or outside it."""
        pts = np.atleast_2d(np.asarray(xy, float))
        if self.ground is None:
            return np.zeros(len(pts))
        z = self.ground.sample(pts)
        return np.where(np.isfinite(z), z, self.building_base_m)

    def standing_ground_at(self, xy: FloatArray) -> float:
        """Where a vehicle put down at ``xy`` stands: the ground, or the mesh's surface when that is
        higher within a cell (a DSM and a DEM seldom agree to the decimetre)."""
        pt = np.atleast_2d(np.asarray(xy, float))[:1]
        ground = float(self.ground_at(pt)[0])
        if self.surface is None:
            return ground
        ring = pt + self.surface.res * np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]], float)
        near = self.surface.sample(ring)
        near = near[np.isfinite(near) & (near < ground + OBJECT_MIN_HEIGHT_M)]
        return max(ground, float(near.max())) if len(near) else ground

    @property
    def has_terrain(self) -> bool:
        """Whether the ground is modelled (else it is flat at z = 0 and not a solid)."""
        return any(s.kind == "terrain" for s in self.solids)

    def standing(self, lo: float, hi: float, kinds: tuple[Kind, ...] | None = None) -> list[Solid]:
        """The solids meeting heights ``(lo, hi)``, of the given kinds.

        Of a height ladder (nested regions of one raster) only the lowest rung standing is
        returned: it contains every higher one.
        """
        out: list[Solid] = []
        lowest: dict[tuple[str, str], Solid] = {}
        for s in self.solids:
            if not s.stands_in(lo, hi) or (kinds is not None and s.kind not in kinds):
                continue
            if s.declared or s.bottom_m is not None:
                out.append(s)
                continue
            key = (s.kind, s.label)
            if key not in lowest or s.top_m < lowest[key].top_m:
                lowest[key] = s
        return out + list(lowest.values())

    def hazards(self, lo: float, hi: float, kinds: tuple[Kind, ...] | None = None) -> BaseGeometry:
        """Everything standing within ``(lo, hi)``, projected: one geometry."""
        parts = [s.footprint for s in self.standing(lo, hi, kinds)]
        return shapely.union_all(parts) if parts else EMPTY

    def column_hazards(self, takeoff_z: float, top_m: float, clearance_m: float) -> BaseGeometry:
        """What a vertical column from the take-off ground to ``top_m`` must keep clear of.

        Terrain counts from ``clearance_m`` above the take-off ground (the column starts on it).
        """
        objects = self.hazards(takeoff_z - clearance_m, top_m + clearance_m, ("building", "obstacle"))
        terrain = self.hazards(takeoff_z + clearance_m, top_m + clearance_m, ("terrain",))
        return shapely.union_all([objects, terrain])

    def summary(self) -> list[str]:
        """What the model holds, for the report."""
        kinds: dict[str, int] = {}
        for s in self.solids:
            kinds[s.kind] = kinds.get(s.kind, 0) + 1
        lines = [
            "site model: " + ", ".join(f"{n} {k} solid(s)" for k, n in sorted(kinds.items())),
            f"building ground (lowest round the footprint): {self.building_base_m:.2f} m",
        ]
        if self.ground is not None and np.isfinite(self.ground.z).any():
            g = self.ground.z[np.isfinite(self.ground.z)]
            lines.append(
                f"ground {float(g.min()):.2f} to {float(g.max()):.2f} m over "
                f"{self.ground.z.shape[1] * self.ground.res:.0f} x "
                f"{self.ground.z.shape[0] * self.ground.res:.0f} m "
                f"({self.ground.res:g} m cells)"
            )
        else:
            lines.append("ground: flat at z = 0 (no DEM, no reconnaissance mesh)")
        tops = [s.top_m for s in self.solids if s.kind == "obstacle"]
        if tops:
            lines.append(f"obstacle tops up to {max(tops):.1f} m")
        return [*lines, *self.notes]


# -- building the model -------------------------------------------------------------------------


@dataclass(frozen=True)
class _Columns:
    """Per cell of the mesh raster: column top (from below), elevated interval (NaN: none), data mask."""

    col_top: FloatArray
    elev_bottom: FloatArray
    elev_top: FloatArray
    lowest: FloatArray  # the lowest surface hit (the ground where the mesh has one)
    has_data: np.ndarray


def _grid_for(bounds: tuple[float, float, float, float]) -> Raster:
    xmin, ymin, xmax, ymax = bounds
    nx = math.ceil((xmax - xmin) / CELL_M) + 1
    ny = math.ceil((ymax - ymin) / CELL_M) + 1
    return Raster(xmin, ymin, CELL_M, np.zeros((ny, nx)))


def _ray_columns(mesh: trimesh.Trimesh, grid: Raster) -> _Columns:
    """Cast vertical rays at the cells' corners and centres and reduce the hits to conservative columns."""
    ny, nx = grid.z.shape
    # the rays: a lattice on the cells' corners (each shared by four cells) and one per centre
    half = 0.5 * grid.res
    cx, cy = np.meshgrid(
        grid.x0 - half + np.arange(nx + 1) * grid.res, grid.y0 - half + np.arange(ny + 1) * grid.res
    )
    xs, ys = grid.centres()
    top_z = float(mesh.bounds[1][2]) + 10.0
    flat_x = np.concatenate([cx.ravel(), xs.ravel()])
    flat_y = np.concatenate([cy.ravel(), ys.ravel()])
    origins = np.column_stack([flat_x, flat_y, np.full(len(flat_x), top_z)])
    directions = np.tile([0.0, 0.0, -1.0], (len(origins), 1))
    locations, index_ray, _ = mesh.ray.intersects_location(origins, directions, multiple_hits=True)
    n_rays = len(origins)
    ii, jj = np.mgrid[0:ny, 0:nx]

    def corner(di: int, dj: int) -> np.ndarray:
        index: np.ndarray = (ii + di) * (nx + 1) + (jj + dj)
        return index

    centre = (nx + 1) * (ny + 1) + ii * nx + jj
    cell_rays = np.stack([corner(0, 0), corner(0, 1), corner(1, 0), corner(1, 1), centre], axis=2)
    z = locations[:, 2] if len(locations) else np.zeros(0)
    order = np.lexsort((z, index_ray))
    z, ray = z[order], index_ray[order]
    count = np.bincount(ray, minlength=n_rays)
    first = np.concatenate([[0], np.cumsum(count)[:-1]])
    has = count > 0
    nth = _nth_lowest(z, first, count, 3)  # (n_rays, 3): the three lowest hits, NaN where fewer
    highest = np.full(n_rays, np.nan)
    highest[has] = z[first[has] + count[has] - 1]
    odd = (count % 2) == 1
    # parity from above: hits pair into occupied intervals; an odd count's lowest hit is the top of
    # the ground (occupied down to -inf). The lowest free gap above the ground column is kept:
    # odd n >= 3: ground a0, gap (a0, a1); even n >= 4: a closed slab (a0, a1), gap (a1, a2);
    # even n == 2: one closed solid and no ground under it in the mesh: a column, no gap.
    gap_lo = np.where(odd, nth[:, 0], nth[:, 1])
    gap_hi = np.where(odd, nth[:, 1], nth[:, 2])
    gap_ok = np.where(odd, count >= 3, count >= 4)
    lowest = np.where(odd | (count == 2), nth[:, 0], nth[:, 1])

    def per_cell(values: FloatArray) -> FloatArray:
        out: FloatArray = values[cell_rays]
        return out

    cell_has = per_cell(has.astype(float)).max(axis=2) > 0
    top = np.nanmax(np.where(per_cell(has.astype(float)) > 0, per_cell(highest), -np.inf), axis=2)
    low = np.nanmin(np.where(per_cell(has.astype(float)) > 0, per_cell(lowest), np.inf), axis=2)
    all_gap = per_cell(gap_ok.astype(float)).min(axis=2) > 0
    g_lo = per_cell(np.where(gap_ok, gap_lo, np.inf)).max(axis=2)
    g_hi = per_cell(np.where(gap_ok, gap_hi, -np.inf)).min(axis=2)
    top = _bin_vertices(mesh, grid, np.where(cell_has, top, -np.inf))
    cell_has |= np.isfinite(top)
    gap = all_gap & (g_hi - np.maximum(g_lo, low - 1e-9) >= MIN_GAP_M) & np.isfinite(g_lo)
    col_top = np.where(gap, g_lo, top)
    return _Columns(
        col_top=np.where(cell_has, col_top, np.nan),
        elev_bottom=np.where(gap, g_hi, np.nan),
        elev_top=np.where(gap, top, np.nan),
        lowest=np.where(cell_has & np.isfinite(low), low, np.nan),
        has_data=cell_has,
    )


def _nth_lowest(z: FloatArray, first: np.ndarray, count: np.ndarray, n: int) -> FloatArray:
    """Per ray, its ``n`` lowest hits (``z`` sorted by ray, then height), NaN where it has fewer."""
    out = np.full((len(count), n), np.nan)
    for k in range(n):
        sel = count > k
        out[sel, k] = z[first[sel] + k]
    return out


def _bin_vertices(mesh: trimesh.Trimesh, grid: Raster, top: FloatArray) -> FloatArray:
    """Raise each cell's top to the highest mesh vertex inside it (poles, spikes between rays)."""
    v = np.asarray(mesh.vertices, float)
    ny, nx = top.shape
    j = np.floor((v[:, 0] - grid.x0) / grid.res + 0.5).astype(int)
    i = np.floor((v[:, 1] - grid.y0) / grid.res + 0.5).astype(int)
    ok = (i >= 0) & (i < ny) & (j >= 0) & (j < nx)
    out = top.copy()
    np.maximum.at(out, (i[ok], j[ok]), v[ok, 2])
    return out


def _ground_from_surface(lowest: FloatArray, hidden: np.ndarray) -> FloatArray:
    """A DSM's ground: the surface with the target's cells (``hidden``: it is larger than any
    window) filled from their nearest neighbour outside, then a grey opening that removes
    anything not holding a ``DTM_WINDOW_M`` square (trees, cars, most buildings), smoothed,
    never above the surface. A building larger than the window stays in the ground: it is
    still a solid (terrain) and kept clear of, only its heights above ground read as zero."""
    known = np.isfinite(lowest) & ~hidden
    if not known.any():
        return np.full(lowest.shape, np.nan)
    _, (ii, jj) = ndimage.distance_transform_edt(~known, return_indices=True)
    filled = lowest[ii, jj]
    size = max(3, round(DTM_WINDOW_M / CELL_M) | 1)
    opened = ndimage.grey_opening(filled, size=(size, size))
    smooth = ndimage.uniform_filter(opened, size=max(3, round(DTM_SMOOTH_M / CELL_M) | 1))
    ground = np.minimum(np.minimum(opened, smooth), filled)
    return np.where(np.isfinite(lowest), ground, np.nan)


def _ladder(
    grid: Raster, values: FloatArray, kind: Kind, label: str, step_m: float, smooth_m: float = 0.0
) -> list[Solid]:
    """Nested regions of cells above each rung, each standing to the next rung (heights rounded up).

    ``smooth_m`` simplifies a region's staircase outline without ever cutting into it (simplify
    the region grown by ``smooth_m`` by at most ``smooth_m``): terrain contours need not be
    exact to the cell, and the survey carries them.
    """
    finite = np.isfinite(values)
    if not finite.any():
        return []
    lo = math.floor(float(values[finite].min()) / step_m) * step_m
    hi = float(values[finite].max())
    out = []
    for k in range(math.ceil((hi - lo) / step_m) + 1):
        rung = lo + (k - 1) * step_m
        region = grid.region(finite & (values > rung))
        if smooth_m > 0 and not region.is_empty:
            region = shapely.simplify(region.buffer(smooth_m, quad_segs=2), smooth_m)
        if not region.is_empty:
            out.append(Solid(region, None, round(rung + step_m, 3), kind, label))
    return out


def _elevated(grid: Raster, cols: _Columns) -> list[Solid]:
    """Overhangs: cells with a free gap below, grouped by (bottom rung, top rung), rounded outwards."""
    has = np.isfinite(cols.elev_bottom)
    if not has.any():
        return []
    b = np.floor(cols.elev_bottom / HEIGHT_STEP_M) * HEIGHT_STEP_M
    t = np.ceil(cols.elev_top / HEIGHT_STEP_M) * HEIGHT_STEP_M
    out = []
    for bottom, top in sorted({(float(x), float(y)) for x, y in zip(b[has], t[has], strict=True)}):
        mask = has & (b == bottom) & (t == top)
        out.append(Solid(grid.region(mask), round(bottom, 3), round(top, 3), "obstacle", "mesh overhang"))
    return out


def _ring_ground(ground: Raster | None, footprint: BaseGeometry, how: str, fallback: float) -> float:
    """The lowest or highest ground at the foot of ``footprint``'s walls (``RING_OUT_M`` out)."""
    if ground is None:
        return 0.0
    rings = [
        p.exterior for p in shapely.get_parts(footprint.buffer(RING_OUT_M)) if isinstance(p, shapely.Polygon)
    ]
    if not rings:
        return fallback
    pts = shapely.get_coordinates(shapely.segmentize(shapely.union_all(rings), ground.res))
    z = ground.sample(pts)
    z = z[np.isfinite(z)]
    if len(z) == 0:
        return fallback
    return float(z.min() if how == "min" else z.max())


def _prism(part: SitePart, base: float, kind: Kind, target: bool) -> Solid:
    bottom = base + part.min_height_m if part.min_height_m > 0 else None
    return Solid(part.footprint, bottom, round(base + part.height_m, 3), kind, part.label, target, True, base)


def build_site_model(
    levels: tuple[SitePart, ...],
    obstacles: tuple[SitePart, ...],
    footprint: BaseGeometry,
    mesh: trimesh.Trimesh | None,
    dem: DemGrid | None,
) -> SiteModel:
    """The site model of a target ``footprint`` with its declared parts, mesh and DEM (all local)."""
    notes: list[str] = []
    bounds = footprint.buffer(MODEL_MARGIN_M).bounds
    grid = _grid_for(bounds)
    cols = _ray_columns(mesh, grid) if mesh is not None else None
    ground = _terrain(grid, cols, dem, footprint, mesh, notes)
    base = _ring_ground(ground, footprint, "min", 0.0) if ground is not None else 0.0
    solids: list[Solid] = [_prism(lv, base, "building", True) for lv in levels]
    for ob in obstacles:
        solids.append(_prism(ob, _ring_ground(ground, ob.footprint, "max", base), "obstacle", False))
    surface = None
    if cols is not None:
        g = (
            np.where(np.isfinite(ground.z), ground.z, base)
            if ground is not None
            else np.zeros(cols.col_top.shape)
        )
        is_object = cols.has_data & (cols.col_top > g + OBJECT_MIN_HEIGHT_M)
        solids += _ladder(grid, np.where(is_object, cols.col_top, np.nan), "obstacle", "mesh", HEIGHT_STEP_M)
        solids += _elevated(grid, cols)
        surface = Raster(grid.x0, grid.y0, grid.res, np.where(cols.has_data, cols.col_top, np.nan))
    if ground is not None:
        terrain_z = ground.z
        if cols is not None:
            terrain_z = np.where(
                cols.has_data & (cols.col_top <= terrain_z + OBJECT_MIN_HEIGHT_M), cols.col_top, terrain_z
            )
        solids += _ladder(ground, terrain_z, "terrain", "ground", TERRAIN_STEP_M, TERRAIN_SMOOTH_M)
    zone = footprint.buffer(smear_m(mesh))
    return SiteModel(tuple(solids), ground, surface, zone, base, tuple(notes))


def smear_m(mesh: trimesh.Trimesh | None) -> float:
    """How far outside the footprint the mesh's view of the target's walls may reach: a DSM smears a
    wall over one of its cells (its median edge), and the raster adds one of its own."""
    if mesh is None or not len(mesh.edges_unique):
        return SMEAR_M
    edge = float(np.median(mesh.edges_unique_length))
    return max(SMEAR_M, 1.5 * edge + CELL_M)


def _terrain(
    grid: Raster,
    cols: _Columns | None,
    dem: DemGrid | None,
    footprint: BaseGeometry,
    mesh: trimesh.Trimesh | None,
    notes: list[str],
) -> Raster | None:
    """The ground: the DEM where given, else the mesh's lowest surface filtered, else None (flat)."""
    xs, ys = grid.centres()
    if dem is not None:
        g = Raster(dem.x0, dem.y0, dem.res, dem.z).sample(np.column_stack([xs.ravel(), ys.ravel()]))
        notes.append(f"ground from the DEM ({dem.res:g} m)")
        return Raster(grid.x0, grid.y0, grid.res, g.reshape(xs.shape))
    if cols is None or mesh is None:
        return None
    (mx0, my0, _), (mx1, my1, _) = mesh.bounds
    inside = (xs >= mx0) & (xs <= mx1) & (ys >= my0) & (ys <= my1)
    covered = float(cols.has_data[inside].mean()) if inside.any() else 0.0
    if covered < MESH_GROUND_COVERAGE:
        notes.append(
            f"the reconnaissance mesh covers {100 * covered:.0f} % of its own extent: no ground surface in "
            "it, flat ground at z = 0 assumed"
        )
        return None
    hidden = shapely.contains_xy(footprint.buffer(smear_m(mesh) + grid.res), xs, ys)
    notes.append(
        f"ground from the mesh's lowest surface (target filled from round it, {DTM_WINDOW_M:.0f} m opening)"
    )
    return Raster(grid.x0, grid.y0, grid.res, _ground_from_surface(cols.lowest, hidden))


# Public names for ``planning.tile``, which stands a tile's buildings on its one model the way
# ``build_site_model`` stands a single site's parts (same rule, not a copy of it).
prism = _prism
ring_ground = _ring_ground
