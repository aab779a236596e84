"""Small planar-geometry helpers shared by the planner's stages (polylines, rings, clearance).

Everything here works on numpy arrays of shape (N, 2) in local metres; shapely is used only
where an exact distance to a polygon set is needed.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry.base import BaseGeometry

__all__ = [
    "EMPTY",
    "FloatArray",
    "as_polygons",
    "closed_arclength",
    "closed_line",
    "heading_to_compass",
    "interpolate_closed",
    "ring_arrays",
    "segment_clearance",
    "segments_intersect_any",
]

FloatArray = npt.NDArray[np.float64]
EMPTY: BaseGeometry = shapely.Polygon()


def as_polygons(geom: BaseGeometry | None) -> list[shapely.Polygon]:
    """The non-empty polygons of any geometry (collections flattened, lines and points dropped)."""
    if geom is None or geom.is_empty:
        return []
    parts = shapely.get_parts(geom)
    out: list[shapely.Polygon] = []
    for part in parts:
        if isinstance(part, shapely.Polygon) and not part.is_empty and part.area > 1e-9:
            out.append(part)
        elif isinstance(part, shapely.MultiPolygon | shapely.GeometryCollection):
            out.extend(as_polygons(part))
    return out


def ring_arrays(geom: BaseGeometry | None) -> list[FloatArray]:
    """Every ring (exteriors and holes) as an (N, 2) array without the repeated closing vertex."""
    rings: list[FloatArray] = []
    for poly in as_polygons(geom):
        for ring in (poly.exterior, *poly.interiors):
            xy = np.asarray(ring.coords, float)[:-1, :2]
            if len(xy) >= 3:
                rings.append(xy)
    return rings


def closed_arclength(points: FloatArray) -> FloatArray:
    """Arc position of every vertex of a closed loop, plus the total length as the last entry."""
    seg = np.linalg.norm(np.diff(np.vstack([points, points[:1]]), axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def closed_line(points: FloatArray) -> shapely.LineString:
    """A closed polyline through ``points`` (back to the first), for any number of points >= 1."""
    pts = np.asarray(points, float).reshape(-1, 2)
    return shapely.LineString(np.vstack([pts, pts[:1]])) if len(pts) > 1 else shapely.LineString([pts[0], pts[0]])


def interpolate_closed(points: FloatArray, s: npt.ArrayLike) -> FloatArray:
    """Positions at arc positions ``s`` (wrapped) along the closed loop ``points``; a loop of no
    length (a tour of one pose) is its first point at every position.

    >>> interpolate_closed(np.array([[2.0, 3.0]]), [0.0, 1.5]).tolist()
    [[2.0, 3.0], [2.0, 3.0]]
    """
    cum = closed_arclength(points)
    total = cum[-1]
    if not total > 0.0:
        return np.repeat(np.asarray(points, float)[:1], np.size(s), axis=0)
    s_arr = np.mod(np.asarray(s, float), total)
    loop = np.vstack([points, points[:1]])
    idx = np.clip(np.searchsorted(cum, s_arr, side="right") - 1, 0, len(points) - 1)
    seg_len = cum[idx + 1] - cum[idx]
    t = np.where(seg_len > 0, (s_arr - cum[idx]) / np.where(seg_len > 0, seg_len, 1.0), 0.0)
    out: FloatArray = loop[idx] + (loop[idx + 1] - loop[idx]) * t[:, None]
    return out


def segment_clearance(a: FloatArray, b: FloatArray, hazard: BaseGeometry) -> FloatArray:
    """Distance of each segment a[i]-b[i] to ``hazard`` (inf when there is no hazard)."""
    a = np.atleast_2d(a)
    b = np.atleast_2d(b)
    if hazard is None or hazard.is_empty:
        return np.full(len(a), math.inf)
    lines = shapely.linestrings(np.stack([a, b], axis=1))
    same = np.all(np.isclose(a, b), axis=1)
    if same.any():
        pts = shapely.points(a[same])
        lines[same] = pts
    return np.asarray(shapely.distance(lines, hazard), float)


def segments_intersect_any(
    p: FloatArray, q: FloatArray, edges_a: FloatArray, edges_b: FloatArray, chunk: int = 2048
) -> npt.NDArray[np.bool_]:
    """For each segment p[i]-q[i], whether it crosses or touches any edge edges_a[k]-edges_b[k].

    Vectorised orientation tests, chunked so memory stays at chunk x edges.
    """
    n = len(p)
    hit = np.zeros(n, bool)
    if n == 0 or len(edges_a) == 0:
        return hit
    ea = edges_a[None, :, :]
    eb = edges_b[None, :, :]
    e = eb - ea
    for start in range(0, n, chunk):
        pp = p[start : start + chunk, None, :]
        qq = q[start : start + chunk, None, :]
        r = qq - pp
        d1 = e[..., 0] * (pp[..., 1] - ea[..., 1]) - e[..., 1] * (pp[..., 0] - ea[..., 0])
        d2 = e[..., 0] * (qq[..., 1] - ea[..., 1]) - e[..., 1] * (qq[..., 0] - ea[..., 0])
        d3 = r[..., 0] * (ea[..., 1] - pp[..., 1]) - r[..., 1] * (ea[..., 0] - pp[..., 0])
        d4 = r[..., 0] * (eb[..., 1] - pp[..., 1]) - r[..., 1] * (eb[..., 0] - pp[..., 0])
        cross = (d1 * d2 <= 0.0) & (d3 * d4 <= 0.0) & ~((d1 == 0) & (d2 == 0))
        hit[start : start + chunk] = cross.any(axis=1)
    return hit


def heading_to_compass(theta_rad: npt.ArrayLike) -> FloatArray:
    """Compass degrees (0 north, clockwise) of math angles (0 east, counter-clockwise)."""
    out: FloatArray = np.mod(90.0 - np.degrees(np.asarray(theta_rad, float)), 360.0)
    return out


def edges_of(geom: BaseGeometry | None) -> tuple[FloatArray, FloatArray]:
    """All ring edges of a polygon set as (start points, end points)."""
    rings = ring_arrays(geom)
    if not rings:
        return np.zeros((0, 2)), np.zeros((0, 2))
    a = np.vstack(rings)
    b = np.vstack([np.roll(r, -1, axis=0) for r in rings])
    return a, b
