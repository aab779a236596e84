"""Fast Marching Square detours (Alvarez, Gomez, Garrido & Moreno, 2015) with scikit-fmm.

The first wave is the clearance map: the distance of every grid cell to the nearest wall or
obstacle. Saturated and scaled, it is the speed map of the second wave, whose arrival times
(from the goal) are descended from the start. The path so found keeps as far from walls and
obstacles as the space allows, and threads narrow gaps down their middle. Cells closer than the
minimum clearance (plus grid error) are masked and never entered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
import skfmm
from scipy import ndimage
from shapely.geometry.base import BaseGeometry

from planning.geometry import FloatArray

__all__ = [
    "GRID_MAX_CELLS",
    "GRID_RESOLUTION_M",
    "ClearanceGrid",
    "fm2_route",
    "make_grid",
    "nearest_distance",
]

GRID_RESOLUTION_M = 0.4  # preferred grid cell size
GRID_MAX_CELLS = 400_000  # the cell size grows for large sites to keep FMM under ~0.3 s
EXACT_BAND_M = 6.0  # cells with less clearance than this get exact distances (farther: a lower bound)
FORBID_MARGIN_M = 0.05  # cells need min clearance + half a cell + this: legs between cell centres stay clear
MIN_SPEED = 0.02  # speed floor of free cells (FM^2 speed is clearance / saturation)
_NEIGHBOURS = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])


@dataclass(frozen=True)
class ClearanceGrid:
    """A raster of clearance (m) over a rectangle; row = y index, column = x index."""

    x0: float
    y0: float
    res: float
    clearance: FloatArray  # (ny, nx): exact near hazards, 0 within 0.75 cell, a lower bound (edt) farther out

    def cell(self, xy: FloatArray) -> tuple[int, int]:
        """Row and column of the cell containing ``xy`` (clipped to the grid)."""
        ny, nx = self.clearance.shape
        j = int(np.clip(round((xy[0] - self.x0) / self.res), 0, nx - 1))
        i = int(np.clip(round((xy[1] - self.y0) / self.res), 0, ny - 1))
        return i, j

    def mask(self, geom: BaseGeometry) -> np.ndarray:
        """Cells whose centre lies inside ``geom``."""
        ny, nx = self.clearance.shape
        gx = self.x0 + np.arange(nx) * self.res
        gy = self.y0 + np.arange(ny) * self.res
        xx, yy = np.meshgrid(gx, gy)
        shapely.prepare(geom)
        inside: np.ndarray = shapely.contains_xy(geom, xx, yy)
        return inside

    def crop(self, bounds: tuple[float, float, float, float]) -> ClearanceGrid:
        """The part of the grid inside ``bounds`` (xmin, ymin, xmax, ymax), for a local route."""
        ny, nx = self.clearance.shape
        j0 = int(np.clip(math.floor((bounds[0] - self.x0) / self.res), 0, nx - 1))
        j1 = int(np.clip(math.ceil((bounds[2] - self.x0) / self.res), 0, nx - 1))
        i0 = int(np.clip(math.floor((bounds[1] - self.y0) / self.res), 0, ny - 1))
        i1 = int(np.clip(math.ceil((bounds[3] - self.y0) / self.res), 0, ny - 1))
        return ClearanceGrid(
            self.x0 + j0 * self.res,
            self.y0 + i0 * self.res,
            self.res,
            self.clearance[i0 : i1 + 1, j0 : j1 + 1],
        )

    def xy(self, cells: np.ndarray) -> FloatArray:
        """Centres of (row, column) cells."""
        cells = np.atleast_2d(cells)
        return np.column_stack([self.x0 + cells[:, 1] * self.res, self.y0 + cells[:, 0] * self.res])


def nearest_distance(points: FloatArray, geom: BaseGeometry, *, outside: bool = False) -> FloatArray:
    """Exact distances from points (N, 2) to ``geom``, through an STR-tree of its outline's segments.

    A site model's hazards are many parts with long staircase outlines; asking the whole
    geometry for every point's distance costs points x vertices, a tree of the parts still
    costs each near part's every vertex. A point's distance to a polygon is 0 inside it and
    else its distance to the nearest segment of its rings (GEOS computes it so too, segment by
    segment: the values are the same to the bit), so the tree holds single segments: 1.4 x
    faster on a district's crowded neighbourhoods (``benchmarks/bench_district.py``).
    ``outside``: the caller knows no point lies in ``geom``, so the test for inside is skipped.
    """
    parts = shapely.get_parts(geom)
    if len(parts) == 0:
        return np.full(len(points), np.inf)
    polygonal = shapely.get_type_id(parts) == 3
    lines = np.concatenate([shapely.get_rings(parts[polygonal]), parts[~polygonal]])
    coords, owner = shapely.get_coordinates(lines, return_index=True)
    same = owner[1:] == owner[:-1]
    pieces = shapely.linestrings(np.stack([coords[:-1][same], coords[1:][same]], axis=1))
    points_only = parts[shapely.get_num_coordinates(parts) == 1]  # a Point part has no segment
    tree = shapely.STRtree(np.concatenate([pieces, points_only]))
    pts = shapely.points(points)
    (idx_pt, _), dist = tree.query_nearest(pts, return_distance=True, all_matches=False)
    out = np.full(len(points), np.inf)
    out[idx_pt] = dist
    if polygonal.any() and not outside:  # inside (or on) a part: 0, as GEOS says
        inside, _ = shapely.STRtree(parts[polygonal]).query(pts, predicate="intersects")
        out[inside] = 0.0
    return out


def make_grid(hazards: BaseGeometry, bounds: tuple[float, float, float, float]) -> ClearanceGrid:
    """Rasterise the clearance to ``hazards`` over ``bounds`` (xmin, ymin, xmax, ymax)."""
    xmin, ymin, xmax, ymax = bounds
    area = max((xmax - xmin) * (ymax - ymin), 1.0)
    res = max(GRID_RESOLUTION_M, math.sqrt(area / GRID_MAX_CELLS))
    xs = np.arange(xmin, xmax + res, res)
    ys = np.arange(ymin, ymax + res, res)
    gx, gy = np.meshgrid(xs, ys)
    if hazards.is_empty:
        clearance = np.full(gx.shape, 1e6)
    else:
        grown = hazards.buffer(0.75 * res)
        shapely.prepare(grown)
        inside = shapely.contains_xy(grown, gx, gy)
        clearance = ndimage.distance_transform_edt(~inside) * res - 0.75 * res
        clearance[inside] = 0.0
        # near the hazards, where routes squeeze through gaps, the raster gets exact distances;
        # cells within 0.75 cell of a hazard keep 0, a lower bound that every threshold read off
        # the grid (min clearance + half a cell and more) already forbids: about half the band
        near = (clearance < EXACT_BAND_M) & ~inside
        clearance[near] = nearest_distance(np.column_stack([gx[near], gy[near]]), hazards, outside=True)
    return ClearanceGrid(float(xs[0]), float(ys[0]), res, clearance)


def fm2_route(
    grid: ClearanceGrid,
    start: FloatArray,
    goal: FloatArray,
    min_clearance_m: float,
    saturation_m: float,
    keep_out: BaseGeometry | None = None,
) -> FloatArray | None:
    """A maximal-clearance route from ``start`` to ``goal`` (both included), or None if none exists.

    ``keep_out`` masks further cells (say, the band along the far walls, so a detour cannot take
    the way round the other side of the building).
    """
    forbid = grid.clearance < min_clearance_m + 0.5 * grid.res + FORBID_MARGIN_M
    if keep_out is not None and not keep_out.is_empty:
        forbid = forbid | grid.mask(keep_out)
    s_cell, g_cell = grid.cell(start), grid.cell(goal)
    if forbid[s_cell] or forbid[g_cell]:
        return None
    ny, nx = grid.clearance.shape
    ii, jj = np.mgrid[0:ny, 0:nx]
    phi = np.hypot(ii - g_cell[0], jj - g_cell[1]) * grid.res - 0.5 * grid.res
    speed = np.clip(grid.clearance / max(saturation_m, 1e-6), MIN_SPEED, 1.0)
    try:
        times = skfmm.travel_time(np.ma.MaskedArray(phi, forbid), speed, dx=grid.res)
    except ValueError:
        return None
    t = np.ma.filled(times, np.inf).astype(float)
    t[phi < 0] = 0.0
    t[forbid] = np.inf
    if not np.isfinite(t[s_cell]):
        return None
    path = [s_cell]
    cur = s_cell
    for _ in range(ny * nx):
        if t[cur] <= 0.0:
            break
        nb = _NEIGHBOURS + np.array(cur)
        ok = (nb[:, 0] >= 0) & (nb[:, 0] < ny) & (nb[:, 1] >= 0) & (nb[:, 1] < nx)
        nb = nb[ok]
        vals = t[nb[:, 0], nb[:, 1]]
        k = int(np.argmin(vals))
        if not vals[k] < t[cur]:
            return None
        cur = (int(nb[k, 0]), int(nb[k, 1]))
        path.append(cur)
    pts = grid.xy(np.array(path))
    return np.vstack([start, pts[1:-1] if len(pts) > 2 else np.zeros((0, 2)), goal])
