"""Viewpoints in free space and tours through it: wall layers that one offset loop cannot serve.

On a crowded site (a neighbour or a tree a few metres from the wall, rising ground, attached
row houses) the offset loop at ``distance_m`` runs through obstacles, and a detour round them
sees the wall behind them through the obstacle, or not at all. Here the layer is planned in the
free space itself:

1. *Free space* is the clearance raster of the layer (``planning.fmm``): a camera may stand
   where it keeps ``min_clearance_m`` from everything (plus half a cell), preferably the GPS
   margin (``2 x gps_error_m``) from obstacles; the margin shrinks towards ``min_clearance_m``
   only where nothing else sees the wall, and the report says where.
2. *Candidates*: the offset loop's samples that are free, and, for every wall patch, the free
   point along its normal nearest ``distance_m`` (closer or farther), each with a fan of headings
   as on the loop.
3. The same strict visibility and pose selection as the loop.
4. *Tours*: the chosen poses, grouped by the connected piece of free space they stand in, are
   flown in wall order, consecutive poses joined by a straight leg where it is clear and by a
   Fast Marching Square route through the free space otherwise. A piece that rings the building
   is flown as a loop; one that does not (the wall between two attached neighbours, a slope
   the terrain closes) as an open stretch, out and back along the same safe way.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage

from planning.fmm import FORBID_MARGIN_M, GRID_RESOLUTION_M, ClearanceGrid, fm2_route, nearest_distance
from planning.geometry import FloatArray, closed_arclength, interpolate_closed
from planning.legs import FlownItem, leg_is_clear
from planning.obstacles import ObstacleMap
from planning.patches import Patches
from planning.safe_path import simplify_safe
from planning.visibility import Candidates, pose_fans

__all__ = [
    "FreeSpace",
    "Tour",
    "free_candidates",
    "free_space",
    "free_view_depths",
    "normal_depths",
    "shrunk_note",
    "tour_through",
    "tours",
]

NORMAL_STEP_M = 0.5  # distances along a patch normal tried, nearest distance_m first
FAR_EXTRA_M = 4.0  # ... up to this much farther than distance_m
LOCAL_ROUTE_PAD_M = 10.0  # a link is first routed in a window this much (plus its length) round its ends
OBLIQUE_DEG = (35.0, -35.0, 60.0, -60.0)  # views past an obstacle in front: off the normal by these
FRONTAL_SLACK_M = 1.0  # a comfortable frontal point this close to distance_m needs no oblique views
MIN_SPACING_M = 0.75  # candidate positions closer than this to one already taken are dropped


@dataclass(frozen=True)
class FreeSpace:
    """Where a camera may stand at one layer."""

    grid: ClearanceGrid  # clearance to everything (building and obstacles)
    free: np.ndarray  # cells keeping min clearance
    comfortable: np.ndarray  # cells also keeping the GPS margin from obstacles
    labels: np.ndarray  # connected pieces of ``free`` (0: not free)


def free_space(
    grid: ClearanceGrid, obstacles_grid: Callable[[], ClearanceGrid], min_clearance_m: float, margin_m: float
) -> FreeSpace:
    """Free and comfortable cells of the layer's clearance raster, and the connected pieces."""
    need = min_clearance_m + 0.5 * grid.res + FORBID_MARGIN_M
    free = grid.clearance >= need
    og = obstacles_grid()
    comfortable = free & (og.clearance >= max(margin_m, need))
    labels, _ = ndimage.label(free, structure=np.ones((3, 3)))
    return FreeSpace(grid, free, comfortable, labels)


def _distances(distance_m: float, min_clearance_m: float) -> FloatArray:
    """Distances from a patch tried for a camera, nearest ``distance_m`` first."""
    near = np.arange(distance_m, min_clearance_m, -NORMAL_STEP_M)
    far = np.arange(distance_m + NORMAL_STEP_M, distance_m + FAR_EXTRA_M + 1e-9, NORMAL_STEP_M)
    return np.array(sorted(np.concatenate([near, far]), key=lambda t: abs(t - distance_m)))


def _ray_points(patches: Patches, ts: FloatArray, angle_rad: float) -> FloatArray:
    """(P, T, 2) points at distances ``ts`` from each patch, ``angle_rad`` off its normal."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    n = patches.normals
    direction = np.column_stack([c * n[:, 0] - s * n[:, 1], s * n[:, 0] + c * n[:, 1]])
    return patches.centres[:, None, :] + ts[None, :, None] * direction[:, None, :]


def _normal_points(patches: Patches, distance_m: float, min_clearance_m: float) -> FloatArray:
    """(P, T, 2) points along each patch's normal, nearest ``distance_m`` first."""
    return _ray_points(patches, _distances(distance_m, min_clearance_m), 0.0)


def _cells(grid: ClearanceGrid, pts: FloatArray) -> tuple[np.ndarray, np.ndarray]:
    ny, nx = grid.clearance.shape
    j = np.clip(np.round((pts[..., 0] - grid.x0) / grid.res).astype(int), 0, nx - 1)
    i = np.clip(np.round((pts[..., 1] - grid.y0) / grid.res).astype(int), 0, ny - 1)
    return i, j


def free_view_depths(
    hazards: shapely.Geometry, patches: Patches, distance_m: float, min_clearance_m: float
) -> FloatArray:
    """Per patch, how far out in front of it (along its normal) the first camera position a
    free-space plan would try keeps min clearance from ``hazards``: frontal first, else the least
    oblique ray; inf where none does. Exact distances at a few hundred points, no raster, so a
    layer can be judged (and its gimbal aimed) before it is planned."""
    depth = np.full(len(patches), np.inf)
    if not len(patches):
        return depth
    ts = _distances(distance_m, min_clearance_m)
    need = min_clearance_m + 0.5 * GRID_RESOLUTION_M + FORBID_MARGIN_M
    for angle in (0.0, *OBLIQUE_DEG):
        todo = ~np.isfinite(depth)
        if not todo.any():
            break
        pts = _ray_points(patches, ts, math.radians(angle))[todo]
        free = (
            nearest_distance(pts.reshape(-1, 2), hazards).reshape(pts.shape[:2]) >= need
            if not hazards.is_empty
            else np.ones(pts.shape[:2], bool)
        )
        first = np.argmax(free, axis=1)
        found = free.any(axis=1)
        idx = np.flatnonzero(todo)
        depth[idx[found]] = ts[first[found]] * math.cos(math.radians(angle))
    return depth


def normal_depths(
    space: FreeSpace, patches: Patches, distance_m: float, min_clearance_m: float
) -> FloatArray:
    """Per patch, how far out along its normal the free point nearest ``distance_m`` lies (inf: none).

    A gap layer (flown because some wall is only seen from close by) photographs the patches whose
    depth is short of the nominal distance.
    """
    pts = _normal_points(patches, distance_m, min_clearance_m)
    pi, pj = _cells(space.grid, pts)
    free = space.free[pi, pj]
    first = np.argmax(free, axis=1)
    depth = np.hypot(*(pts[np.arange(len(patches)), first] - patches.centres).T)
    return np.where(free.any(axis=1), depth, np.inf)


def free_candidates(
    space: FreeSpace,
    loop_points: FloatArray,
    targets: tuple[FloatArray, ...],
    patches: Patches,
    *,
    distance_m: float,
    min_clearance_m: float,
    step_m: float,
    max_view_angle_deg: float,
    max_range_m: float,
) -> tuple[Candidates, np.ndarray]:
    """Candidate poses in free space, and per position whether it had to shrink the GPS margin."""
    grid = space.grid
    total = float(closed_arclength(loop_points)[-1])
    s = np.arange(max(int(total / step_m), 1)) * (total / max(int(total / step_m), 1))
    loop = interpolate_closed(loop_points, s)
    li, lj = _cells(grid, loop)
    chosen = [grid.xy(np.column_stack([li, lj]))[k] for k in np.flatnonzero(space.comfortable[li, lj])]
    shrunk = [False] * len(chosen)
    aims: list[FloatArray] = [np.full(2, np.nan)] * len(chosen)
    ts = _distances(distance_m, min_clearance_m)
    frontal_ok = np.zeros(len(patches), bool)  # a comfortable frontal view near distance_m exists
    for angle in (0.0, *OBLIQUE_DEG):
        pts = _ray_points(patches, ts, math.radians(angle))
        pi, pj = _cells(grid, pts)
        for p in range(len(patches)):
            if angle and frontal_ok[p]:
                continue  # a comfortable view near the nominal distance: no oblique ones needed
            for tier, mask in ((False, space.comfortable), (True, space.free)):
                ok = np.flatnonzero(mask[pi[p], pj[p]])
                if len(ok):
                    chosen.append(grid.xy(np.array([[pi[p, ok[0]], pj[p, ok[0]]]]))[0])
                    shrunk.append(tier)
                    aims.append(patches.centres[p] if angle else np.full(2, np.nan))
                    break
        if not angle:
            comfortable = space.comfortable[pi, pj]
            first = np.argmax(comfortable, axis=1)
            frontal_ok = comfortable.any(axis=1) & (np.abs(ts[first] - distance_m) <= FRONTAL_SLACK_M)
    if not chosen:
        empty = np.zeros((0, 2))
        return Candidates(empty, np.zeros(0), np.zeros(0, np.int64), np.zeros(0)), np.zeros(0, bool)
    pos, flags, aim = _thin(np.array(chosen), np.array(shrunk), np.array(aims))
    arc = _wall_arc(pos, targets)
    order = np.argsort(arc, kind="stable")
    pos, flags, arc, aim = pos[order], flags[order], arc[order], aim[order]
    cands = pose_fans(pos, arc, targets, max_view_angle_deg, patches, max_range_m, aims=aim)
    return cands, flags


def _thin(pos: FloatArray, flags: np.ndarray, aims: FloatArray) -> tuple[FloatArray, np.ndarray, FloatArray]:
    """Drop positions closer than MIN_SPACING_M to one kept earlier (comfortable ones first); an
    oblique view's aim survives only with its own position (frontal ones look at the nearest wall)."""
    order = np.argsort(flags, kind="stable")
    kept: list[int] = []
    tree_pts = np.zeros((0, 2))
    for k in order:
        if not len(tree_pts) or np.min(np.hypot(*(tree_pts - pos[k]).T)) >= MIN_SPACING_M:
            kept.append(int(k))
            tree_pts = np.vstack([tree_pts, pos[k]])
    kept.sort()
    return pos[kept], flags[kept], aims[kept]


def _wall_arc(pos: FloatArray, targets: tuple[FloatArray, ...]) -> FloatArray:
    """Where along the walls (one running arc over every target ring) each position looks."""
    rings = [shapely.LinearRing(t) for t in targets]
    offsets = np.cumsum([0.0] + [r.length for r in rings])
    pts = shapely.points(pos)
    dist = np.array([shapely.distance(pts, r) for r in rings])
    best = np.argmin(dist, axis=0)
    out = np.zeros(len(pos))
    for r, ring in enumerate(rings):
        sel = best == r
        out[sel] = offsets[r] + shapely.line_locate_point(ring, pts[sel])
    return out


@dataclass(frozen=True)
class Tour:
    """One piece of a layer's free space: its poses in flying order and the safe way through them."""

    items: tuple[FlownItem, ...]
    path: FloatArray  # closed (a loop, or an open stretch and its way back)
    closed: bool


def _connect(
    a: FloatArray, b: FloatArray, omap: ObstacleMap, grid: ClearanceGrid, min_clearance_m: float, dil: float
) -> FloatArray | None:
    """The safe way from a to b: straight where it keeps the margins, else FM^2 through free space."""
    if leg_is_clear(a, b, omap, min_clearance_m, dil):
        return np.vstack([a, b])
    span = float(np.hypot(*(b - a)))
    pad = LOCAL_ROUTE_PAD_M + span
    box = (min(a[0], b[0]) - pad, min(a[1], b[1]) - pad, max(a[0], b[0]) + pad, max(a[1], b[1]) + pad)
    route = fm2_route(grid.crop(box), a, b, min_clearance_m, dil + min_clearance_m)
    if route is None:
        route = fm2_route(grid, a, b, min_clearance_m, dil + min_clearance_m)
    if route is not None:
        return simplify_safe(route, omap.hazards, min_clearance_m)
    if leg_is_clear(a, b, omap, min_clearance_m, 0.0):
        return np.vstack([a, b])
    return None


def tours(
    space: FreeSpace,
    positions: FloatArray,
    headings: FloatArray,
    arcs: FloatArray,
    candidates: np.ndarray,
    omap: ObstacleMap,
    *,
    min_clearance_m: float,
    dilation_m: float,
) -> list[Tour]:
    """Tours through the chosen poses, one per connected piece of free space, in wall order."""
    i, j = _cells(space.grid, positions)
    piece = space.labels[i, j]
    out: list[Tour] = []
    for label in sorted(set(piece.tolist())):
        sel = np.flatnonzero(piece == label)
        sel = sel[np.lexsort((headings[sel], arcs[sel]))]
        tour = tour_through(
            space.grid, positions[sel], headings[sel], candidates[sel], omap, min_clearance_m, dilation_m
        )
        if tour is not None:
            out.append(tour)
    return out


def tour_through(
    grid: ClearanceGrid,
    pos: FloatArray,
    head: FloatArray,
    cand: np.ndarray,
    omap: ObstacleMap,
    min_clearance_m: float,
    dil: float,
) -> Tour | None:
    """A tour through poses in the given order: a loop, or an open stretch flown out and back
    (cut at its longest link when that is more than half the loop); None if two cannot be joined."""
    n = len(pos)
    if n == 1:  # a lone pose: a stub of a path to stand on (1 cm, inside its free cell)
        stub = np.vstack([pos[0], pos[0] + [0.01, 0.0]])
        return Tour((FlownItem(True, pos[0], float(head[0]), 0.0, int(cand[0])),), stub, False)
    links: list[FloatArray | None] = [
        _connect(pos[k], pos[(k + 1) % n], omap, grid, min_clearance_m, dil) for k in range(n)
    ]
    lengths = np.array(
        [math.inf if lk is None else float(np.hypot(*np.diff(lk, axis=0).T).sum()) for lk in links]
    )
    cut = int(np.argmax(lengths))
    total = float(lengths[np.isfinite(lengths)].sum())
    closed = bool(np.isfinite(lengths).all() and lengths[cut] <= total / 2.0 and n > 2)
    start = 0 if closed else (cut + 1) % n
    order = [(start + k) % n for k in range(n)]
    links_in = [links[order[k]] for k in range(n - 1)] + ([links[order[-1]]] if closed else [])
    if any(lk is None for lk in links_in):
        return None  # a piece of free space whose poses cannot all be joined: left to the report
    chain: list[FloatArray] = [pos[order[0]][None, :]]
    items: list[FlownItem] = []
    s = 0.0
    items.append(FlownItem(True, pos[order[0]], float(head[order[0]]), 0.0, int(cand[order[0]])))
    for k in range(len(links_in)):
        link = links_in[k]
        assert link is not None
        nxt = order[(k + 1) % n]
        seg = np.hypot(*np.diff(link, axis=0).T)
        for v, ds in zip(link[1:-1], seg[:-1], strict=True):
            s += float(ds)
            items.append(FlownItem(False, v, float(head[nxt]), s))
        s += float(seg[-1]) if len(seg) else 0.0
        chain.append(link[1:])
        if not (closed and k == len(links_in) - 1):
            items.append(FlownItem(True, pos[nxt], float(head[nxt]), s, int(cand[nxt])))
    path = np.vstack(chain)
    if closed:
        path = path[:-1]  # the loop's last vertex is its first
    else:
        path = np.vstack([path, path[-2:0:-1]]) if len(path) > 2 else path
    return Tour(tuple(items), _dedupe(path), closed)


def _dedupe(path: FloatArray) -> FloatArray:
    """Drop consecutive repeated vertices (a closed path's arc positions need distinct ones)."""
    keep = np.ones(len(path), bool)
    keep[1:] = np.hypot(*np.diff(path, axis=0).T) > 1e-6
    return path[keep]


def shrunk_note(flags: np.ndarray, chosen_pos: np.ndarray) -> str | None:
    """A report line when chosen poses stand nearer obstacles than the GPS margin."""
    used = int(flags[chosen_pos].sum()) if len(chosen_pos) else 0
    if not used:
        return None
    return f"{used} photo position(s) closer to obstacles than the GPS margin (never below min clearance)"
