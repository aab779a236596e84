"""Waypoint order, transit waypoints and the access route (Sharma et al. 2019, sec. 4.6).

Poses are flown in arc order along the safe path from where the access route joins it. Each
straight leg between consecutive poses is checked against the dilated obstacles and the
building; a leg that cuts them is replaced by the safe path between the two poses, simplified by
Ramer-Douglas-Peucker (0.5 m) under the clearance constraint, whose inner vertices become transit
waypoints. Poses (and the access point) are inserted into the safe path as vertices, so the path
keeps its shape and every item sits on it at its arc position.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import shapely

from planning.fmm import ClearanceGrid, fm2_route
from planning.geometry import FloatArray, closed_arclength, interpolate_closed, segment_clearance
from planning.obstacles import ObstacleMap
from planning.safe_path import CLEARANCE_MARGIN_M, simplify_safe

__all__ = ["FlownItem", "Legs", "access_route", "insert_vertices", "leg_is_clear", "order_and_legs"]


@dataclass(frozen=True)
class FlownItem:
    """A pose in flying order: photo (with its candidate index) or transit."""

    photo: bool
    xy: FloatArray
    heading: float  # math radians
    s_m: float
    candidate: int = -1


@dataclass(frozen=True)
class Legs:
    """The mission's items in flying order and its safe path with their vertices inserted."""

    items: tuple[FlownItem, ...]
    path: FloatArray


def leg_is_clear(
    a: FloatArray, b: FloatArray, omap: ObstacleMap, min_clearance_m: float, dilation_m: float
) -> bool:
    """A straight leg keeps min clearance from the building and the dilation from obstacles."""
    need_b = min_clearance_m + CLEARANCE_MARGIN_M
    need_o = max(min_clearance_m + CLEARANCE_MARGIN_M, dilation_m)
    ok_b = omap.building.is_empty or segment_clearance(a, b, omap.building)[0] >= need_b
    ok_o = omap.obstacles.is_empty or segment_clearance(a, b, omap.obstacles)[0] >= need_o
    return bool(ok_b and ok_o)


def insert_vertices(path: FloatArray, s_new: FloatArray) -> FloatArray:
    """The closed path with extra vertices at arc positions ``s_new`` (shape and length unchanged)."""
    cum = closed_arclength(path)
    total = cum[-1]
    s_all = np.unique(np.round(np.concatenate([cum[:-1], np.mod(s_new, total)]), 6))
    s_all = s_all[s_all < total - 1e-6]
    return interpolate_closed(path, s_all)


def _between(path: FloatArray, s_a: float, s_b: float) -> tuple[FloatArray, FloatArray]:
    """Vertices of the closed path strictly between arc positions s_a and s_b (going forward), and
    their arc positions."""
    cum = closed_arclength(path)[:-1]
    total = closed_arclength(path)[-1]
    span = (s_b - s_a) % total
    rel = (cum - s_a) % total
    inside = (rel > 1e-6) & (rel < span - 1e-6)
    order = np.argsort(rel[inside])
    return path[inside][order], cum[inside][order]


def order_and_legs(
    path: FloatArray,
    access_s: float,
    pose_s: FloatArray,
    pose_heading: FloatArray,
    pose_candidate: np.ndarray,
    omap: ObstacleMap,
    *,
    min_clearance_m: float,
    dilation_m: float,
) -> Legs:
    """Order poses from ``access_s`` along the path and insert transits where legs are unsafe."""
    total = float(closed_arclength(path)[-1])
    full = insert_vertices(path, np.concatenate([pose_s, [access_s]]))
    pose_xy = interpolate_closed(full, pose_s)
    rel = (pose_s - access_s) % total
    order = np.lexsort((pose_heading, rel))
    hazard = omap.hazards
    items: list[FlownItem] = []
    prev: int | None = None
    for i in order:
        if prev is not None and not leg_is_clear(
            pose_xy[prev], pose_xy[i], omap, min_clearance_m, dilation_m
        ):
            mid, mid_s = _between(full, float(pose_s[prev]), float(pose_s[i]))
            chain = np.vstack([pose_xy[prev], mid, pose_xy[i]])
            simple = simplify_safe(chain, hazard, min_clearance_m)
            keep = {tuple(np.round(p, 6)) for p in simple[1:-1]}
            for p, s in zip(mid, mid_s, strict=True):
                if tuple(np.round(p, 6)) in keep:
                    items.append(FlownItem(False, p, float(pose_heading[i]), float(s)))
        items.append(
            FlownItem(True, pose_xy[i], float(pose_heading[i]), float(pose_s[i]), int(pose_candidate[i]))
        )
        prev = i
    return Legs(tuple(items), full)


def access_route(
    takeoff: FloatArray,
    path: FloatArray,
    omap: ObstacleMap,
    grid: Callable[[], ClearanceGrid],
    *,
    min_clearance_m: float,
    dilation_m: float,
    saturation_m: float,
) -> tuple[FloatArray, float] | None:
    """A safe route at this altitude from the take-off point to the path, and where it joins it."""
    total = float(closed_arclength(path)[-1])
    s = np.linspace(0.0, total, max(int(total), 8), endpoint=False)
    pts = interpolate_closed(path, s)
    dist = np.hypot(*(pts - takeoff).T)
    for k in np.argsort(dist, kind="stable")[:8]:
        if leg_is_clear(takeoff, pts[k], omap, min_clearance_m, dilation_m):
            return np.vstack([takeoff, pts[k]]), float(s[k])
    g = grid()
    clear_ok = np.array([g.clearance[g.cell(p)] >= min_clearance_m + 2 * g.res for p in pts])
    for k in np.argsort(np.where(clear_ok, dist, np.inf), kind="stable")[:3]:
        if not clear_ok[k]:
            break
        route = fm2_route(g, takeoff, pts[k], min_clearance_m, saturation_m)
        if route is not None:
            simple = simplify_safe(route, omap.hazards, min_clearance_m)
            if shapely.LineString(simple).length > 0:
                return simple, float(s[k])
    return None
