"""``plan_survey``: the planning pipeline of Sharma, Arora & Sagar (GI 2019, sec. 4), made strict.

altitudes -> (per layer) walls at the layer -> obstacle map -> offset loops -> safe path (FM^2
detours) -> candidates and visibility -> pose selection -> order and legs -> access route;
then the roof lawnmower, the take-off point and the survey model. Pure and deterministic:
the same scene (and ``scene.plan.seed``) gives the same survey.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry
from tqdm import tqdm

from missions.errors import PlanningError
from missions.model import MissionKind, Survey
from planning.altitudes import (
    Layer,
    band_layers,
    climb_layer,
    height_bands,
    over_roof_layer,
    terrain_layers,
    vertical_clearance_m,
)
from planning.boundary import building_at, roof_surfaces
from planning.fmm import ClearanceGrid, make_grid
from planning.freespace import (
    free_candidates,
    free_space,
    free_view_depths,
    normal_depths,
    shrunk_note,
    tour_through,
    tours,
)
from planning.geometry import FloatArray, closed_arclength, closed_line, interpolate_closed
from planning.legs import FlownItem, Legs, access_route, leg_is_clear, order_and_legs
from planning.obstacles import ObstacleMap, obstacle_map
from planning.offset import OffsetLoop, offset_loops
from planning.patches import Patches, wall_patches
from planning.roof import RoofLines, lawnmower
from planning.safe_path import CLEARANCE_MARGIN_M, SafePath, find_bays, safe_loop
from planning.scene import Scene
from planning.solvers import Selection, paper_photo_count, solve
from planning.survey_builder import MissionResult, build_survey
from planning.takeoff import choose_takeoff, column_hazards
from planning.visibility import Candidates, HeightOccluder, candidates, visibility_matrix

__all__ = ["GRID_MARGIN_M", "PlanDetails", "WallPlan", "plan_details", "plan_survey"]

GRID_MARGIN_M = 25.0  # the FMM grid reaches this far beyond the offset loops (room to route around)
ITEMS_PER_PHOTO = 3
GROUND_PROBE_M = 0.5  # the ground at a wall patch is read this far out along its normal
GROUND_ROW_M = 0.25  # rows closer than this to the ground are not asked for
TERRAIN_BLOCK_MARGIN_M = 0.3  # a layer lower than the ground + min clearance + this cannot serve a patch
GAP_DEPTH_QUANTILE = 0.1  # gap layers are spaced for the walls seen from this close (a robust minimum)
GAP_VERTICAL_OVERLAP = 0.2  # gap layers: every row is still seen K times, so less layer overlap is needed
CLIMB_STEPS = 4  # walls a terrain layer leaves short of K views get up to this many higher layers
FOCUS_TOLERANCE_M = 0.3  # a climb layer's patches: those this close to the short ones of the layer below
DECLARED_CELL_M = 0.5  # the declared obstacles' tops are rastered at this for a layer looking down
ROOF_RIM_M = 1.0  # the roof round a courtyard: the levels this close to its walls
FOCUS_REACH_M = 6.0  # a climb layer's raster reaches this much farther than distance_m round its walls
NEAR_WALL_FACTOR = 0.9  # patches short of K views this close (x d) to the path get extra gap layers  # waypoint + gimbal + capture: what one photo costs of the item limit


@dataclass(frozen=True)
class WallPlan:
    """The internals of one wall mission (for tests, the report and the benchmark)."""

    layer: Layer
    loop: OffsetLoop
    omap: ObstacleMap
    safe: SafePath
    cands: Candidates
    patches: Patches
    visibility: np.ndarray
    selection: Selection
    legs: Legs
    patch_depths: FloatArray | None = None  # free-space plans: how far out free space starts per patch


@dataclass(frozen=True)
class PlanDetails:
    """The survey and what it was made from."""

    survey: Survey
    walls: dict[str, WallPlan] = field(default_factory=dict)
    takeoff_xy: FloatArray | None = None


def plan_survey(scene: Scene, *, progress: bool = False) -> Survey:
    """Plan every wall layer and the roof of ``scene``; the result is the mission model."""
    return plan_details(scene, progress=progress).survey


class _Timer:
    def __init__(self) -> None:
        self.times: dict[str, float] = {}
        self._t = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.times[name] = self.times.get(name, 0.0) + now - self._t
        self._t = now


def _lazy_grid(hazards: BaseGeometry, region: BaseGeometry) -> Callable[[], ClearanceGrid]:
    cache: list[ClearanceGrid] = []

    def get() -> ClearanceGrid:
        if not cache:
            cache.append(make_grid(hazards, region.buffer(GRID_MARGIN_M).bounds))
        return cache[0]

    return get


def _safe_for_loop(
    scene: Scene, loop: OffsetLoop, omap: ObstacleMap, grid: Callable[[], ClearanceGrid], walls: BaseGeometry
) -> tuple[SafePath | None, list[str]]:
    plan = scene.plan
    dil = 2.0 * plan.gps_error_m
    kwargs = {
        "min_clearance_m": plan.min_clearance_m,
        "building_dilation_m": max(plan.min_clearance_m, min(dil, plan.distance_m - 1.0)),
        "saturation_m": dil + plan.min_clearance_m,
        "walls": walls,
        "distance_m": plan.distance_m,
        "bays": ()
        if loop.courtyard
        else tuple(
            find_bays(
                shapely.union_all([shapely.Polygon(t) for t in loop.targets]),
                loop.points,
                plan.distance_m,
                plan.min_clearance_m,
            )
        ),
    }
    safe = safe_loop(loop.points, omap, grid, **kwargs)
    return safe, []


def _photo_count(scene: Scene, path_length: float) -> int:
    plan = scene.plan
    cap = max(1, (scene.drone.max_mission_items - 8) // ITEMS_PER_PHOTO)
    if plan.photos_per_mission is not None:
        return plan.photos_per_mission
    width = scene.camera.footprint_m(plan.distance_m)[0]
    return paper_photo_count(path_length, width, plan.k, cap)


@dataclass(frozen=True)
class _LayerContext:
    """What every mission of one layer shares."""

    scene: Scene
    layer: Layer
    walls: BaseGeometry
    omap: ObstacleMap
    grid: Callable[[], ClearanceGrid]
    obstacles_grid: Callable[[], ClearanceGrid]
    takeoff: FloatArray
    timer: _Timer
    below_alt_m: float | None = None  # the band's layer below this one (None: the lowest)
    ground_window_m: tuple[float, float] | None = None  # a terrain layer: the ground its patches stand on
    focus: BaseGeometry | None = None  # a climb layer: only the patches at these points


def _layer_patches(
    ctx: _LayerContext, loop: OffsetLoop, near_to: FloatArray | None, near_only_m: float | None
) -> Patches:
    """The loop's wall patches, less those under the ground (sloped sites) and, for a gap layer,
    those farther than ``near_only_m`` from ``near_to``."""
    plan = ctx.scene.plan
    patches = wall_patches(loop.targets, plan.patch_size_m)
    keep = np.ones(len(patches), bool)
    if ctx.scene.site_model.has_terrain and len(patches):
        ground = ctx.scene.site_model.ground_at(patches.centres + GROUND_PROBE_M * patches.normals)
        keep &= ground < ctx.layer.resp_hi_m - GROUND_ROW_M
        if ctx.ground_window_m is not None:
            keep &= (ground >= ctx.ground_window_m[0]) & (ground < ctx.ground_window_m[1])
    if ctx.focus is not None and len(patches):
        keep &= shapely.distance(shapely.points(patches.centres), ctx.focus) < FOCUS_TOLERANCE_M
    if near_only_m is not None and near_to is not None and len(patches):
        keep &= shapely.distance(shapely.points(patches.centres), closed_line(near_to)) < near_only_m
    return Patches(patches.centres[keep], patches.normals[keep], patches.widths[keep])


def _rows_down(ctx: _LayerContext, patches: Patches) -> float | FloatArray:
    """How far below the flight altitude each patch's lowest row lies that this layer answers for
    (negative: above it).

    On flat ground the layer's own range. On modelled terrain no row lies under the ground, and
    where the layer below cannot fly in front of a patch (the ground rises there), this layer
    answers for that patch's rows from the ground up.
    """
    layer, model = ctx.layer, ctx.scene.site_model
    if not model.has_terrain or not len(patches):
        return layer.dz_down_m
    ground = model.ground_at(patches.centres + GROUND_PROBE_M * patches.normals) + GROUND_ROW_M
    lo = np.full(len(patches), layer.resp_lo_m)
    if ctx.below_alt_m is not None:
        blocked = ctx.below_alt_m < ground + ctx.scene.plan.min_clearance_m + TERRAIN_BLOCK_MARGIN_M
        lo = np.where(blocked, layer.band_lo_m, lo)
    lo = np.maximum(lo, ground)
    rows: FloatArray = layer.altitude_m - lo
    return rows


def _visibility(ctx: _LayerContext, cands: Candidates, patches: Patches) -> np.ndarray:
    plan, layer = ctx.scene.plan, ctx.layer
    down = _rows_down(ctx, patches)
    heights = _height_occluder(ctx, patches, down)
    occluders = ctx.omap.obstacles if heights is None else ctx.omap.declared_obstacles
    # a layer looking down on all its rows stands over roofs: the building's levels occlude by
    # their height (a target given as a mesh only keeps its outline: conservative)
    by_height = heights is not None and _looks_down(layer) and bool(ctx.scene.levels)
    walls = shapely.Polygon() if by_height else ctx.walls
    return visibility_matrix(
        cands,
        patches,
        shapely.union_all([walls, occluders]),
        hfov_deg=ctx.scene.camera.hfov_deg,
        model=plan.visibility_model,
        max_range_m=plan.range_m,
        max_incidence_deg=plan.max_incidence_deg,
        vfov_deg=ctx.scene.camera.vfov_deg,
        pitch_deg=layer.gimbal_pitch_deg,
        dz_down_m=down,
        dz_up_m=layer.dz_up_m,
        heights=heights,
    )


def _height_occluder(ctx: _LayerContext, patches: Patches, down: float | FloatArray) -> HeightOccluder | None:
    """The reconnaissance mesh's surface as a 2.5-D occluder for this layer (None without a mesh):
    the target's own cells (its smeared walls) left out, its walls occlude in plan view."""
    model = ctx.scene.site_model
    surface = model.surface
    layer = ctx.layer
    if surface is None:
        if not _looks_down(layer) or not len(patches):
            return None
        return _declared_heights(ctx, patches, down)
    xs, ys = surface.centres()
    z = np.where(shapely.contains_xy(model.target_zone, xs, ys), -np.inf, surface.z)
    z = np.where(np.isfinite(z), z, -np.inf)
    if _looks_down(layer):
        z = _with_target_tops(ctx, xs, ys, z)
    lo = layer.altitude_m - np.broadcast_to(np.asarray(down, float), (len(patches),))
    rows = np.column_stack([lo, np.full(len(patches), layer.resp_hi_m)])
    return HeightOccluder(surface.x0, surface.y0, surface.res, z, layer.altitude_m, rows)


def _looks_down(layer: Layer) -> bool:
    """The layer flies above every row it answers for (an over-roof layer)."""
    return layer.resp_hi_m < layer.altitude_m and layer.note == "over-roof layer"


def _with_target_tops(ctx: _LayerContext, xs: FloatArray, ys: FloatArray, z: FloatArray) -> FloatArray:
    """``z`` raised to the target's level tops: seen from over the roof, a wing hides the courtyard
    wall behind it by its height, not by its outline."""
    for level in ctx.scene.levels:
        z = np.where(shapely.contains_xy(level.footprint, xs, ys), np.maximum(z, level.height_m), z)
    return z


def _declared_heights(ctx: _LayerContext, patches: Patches, down: float | FloatArray) -> HeightOccluder:
    """The declared obstacles' tops as a 2.5-D occluder, for a layer that looks down on all its
    rows (over a roof into a courtyard) on a site without a mesh: a tree below the camera hides
    what lies behind it from above too, which the obstacles standing at the altitude do not say."""
    plan, model, layer = ctx.scene.plan, ctx.scene.site_model, ctx.layer
    x0, y0 = patches.centres.min(axis=0) - plan.range_m
    x1, y1 = patches.centres.max(axis=0) + plan.range_m
    xs = np.arange(x0, x1 + DECLARED_CELL_M, DECLARED_CELL_M)
    ys = np.arange(y0, y1 + DECLARED_CELL_M, DECLARED_CELL_M)
    gx, gy = np.meshgrid(xs, ys)
    z = np.full(gx.shape, -np.inf)
    for solid in model.solids:
        if solid.declared and not solid.target:
            z = np.where(shapely.contains_xy(solid.footprint, gx, gy), np.maximum(z, solid.top_m), z)
    z = _with_target_tops(ctx, gx, gy, z)
    lo = layer.altitude_m - np.broadcast_to(np.asarray(down, float), (len(patches),))
    rows = np.column_stack([lo, np.full(len(patches), layer.resp_hi_m)])
    return HeightOccluder(float(xs[0]), float(ys[0]), DECLARED_CELL_M, z, layer.altitude_m, rows)


def _select(ctx: _LayerContext, cands: Candidates, vis: np.ndarray, path_length_m: float) -> Selection:
    plan = ctx.scene.plan
    n_head = len(cands.headings) // max(len(cands.positions), 1)
    return solve(
        plan.solver,
        vis,
        plan.k,
        n=_photo_count(ctx.scene, path_length_m),
        s_m=cands.s_m,
        pos_index=cands.pos_index,
        n_headings=n_head,
        seed=plan.seed,
        time_limit_s=plan.time_limit_s,
    )


def _served(vis: np.ndarray, k: int) -> int:
    """How many views the candidates can give the patches, counted up to K each."""
    return int(np.minimum(vis.sum(axis=0), k).sum()) if vis.size else 0


def _access(ctx: _LayerContext, path: FloatArray) -> tuple[FloatArray, float, float | None, list[str]] | None:
    """The access route to ``path``: at the layer's altitude, else over the roof."""
    plan = ctx.scene.plan
    dil = 2.0 * plan.gps_error_m
    access = access_route(
        ctx.takeoff,
        path,
        ctx.omap,
        ctx.grid,
        min_clearance_m=plan.min_clearance_m,
        dilation_m=dil,
        saturation_m=dil + plan.min_clearance_m,
    )
    if access is not None:
        return access[0], access[1], None, []
    over = access_over_roof(ctx.scene, ctx.takeoff, path, ctx.layer.altitude_m)
    if over is None:
        return None
    route, s_over, z = over
    return route, s_over, z, [f"entered over the roof at {z:.1f} m (mission at {ctx.layer.altitude_m:.1f} m)"]


def _result(
    ctx: _LayerContext,
    mid: str,
    items: tuple[FlownItem, ...],
    path: FloatArray,
    access: tuple[FloatArray, float, float | None, list[str]],
    vis: np.ndarray,
    sel: Selection,
    notes: list[str],
) -> MissionResult:
    chosen = np.array([it.candidate for it in items if it.photo], dtype=np.int64)
    mine = vis[chosen].any(axis=0) if len(chosen) else np.zeros(vis.shape[1], bool)
    counts = vis[sel.chosen].sum(axis=0)[mine]
    seen = tuple(int(vis[it.candidate].sum()) if it.photo else 0 for it in items)
    route, access_s, access_z, _ = access
    layer = ctx.layer
    return MissionResult(
        mission_id=mid,
        kind=MissionKind.WALL,
        altitude_m=layer.altitude_m,
        gimbal_pitch_deg=layer.gimbal_pitch_deg,
        items=items,
        patches_seen=seen,
        safe_path=path,
        access=route,
        access_s_m=access_s,
        building=ctx.omap.building,
        obstacles=ctx.omap.obstacles,
        patch_counts=counts,
        patch_seeable=vis.sum(axis=0)[mine],
        k=ctx.scene.plan.k,
        deficit_u=sel.deficit_u,
        lower_bound_u=sel.lower_bound_u,
        solver=sel.solver,
        solve_time_s=sel.time_s,
        stage_times_s=dict(ctx.timer.times),
        notes=tuple([layer.note] if layer.note else []) + tuple(notes),
        access_altitude_m=access_z,
    )


def _wall_mission(
    ctx: _LayerContext, mid: str, loop: OffsetLoop, near_only_m: float | None = None
) -> tuple[list[tuple[MissionResult, WallPlan]], list[str]]:
    """The missions of one offset loop: the loop itself where it is flyable and serves the walls as
    well as free space can, else tours through the layer's free space (``planning.freespace``)."""
    scene, layer, timer = ctx.scene, ctx.layer, ctx.timer
    plan = scene.plan
    if ctx.focus is not None:  # a climb layer: a few walls, flown from free space only
        patches = _layer_patches(ctx, loop, None, None)
        if not len(patches):
            return [], []
        free = _free_plan(ctx, mid, loop, patches, [])
        return (free[0], free[1]) if free is not None else ([], [])
    safe, notes = _safe_for_loop(scene, loop, ctx.omap, ctx.grid, ctx.walls)
    timer.lap("safe_path")
    patches = _layer_patches(ctx, loop, safe.points if safe is not None else None, near_only_m)
    if not len(patches):
        return [], []
    loop_vis: np.ndarray | None = None
    if safe is not None:
        notes += list(safe.notes)
        cands = candidates(
            safe.points, loop.targets, plan.path_sampling_m, plan.max_view_angle_deg, patches, plan.range_m
        )
        loop_vis = _visibility(ctx, cands, patches)
        timer.lap("visibility")
        if _served(loop_vis, plan.k) < plan.k * len(patches):
            free = _free_plan(ctx, mid, loop, patches, notes)
            if free is not None and free[2] > _served(loop_vis, plan.k):
                return free[0], free[1]
        return _loop_plan(ctx, mid, loop, safe, cands, patches, loop_vis, notes)
    free = _free_plan(ctx, mid, loop, patches, notes, near_only_m)
    if free is None:
        return [], [
            f"{mid} ({loop.label}) at {layer.altitude_m:.1f} m skipped: no free space in front of its walls"
        ]
    return free[0], free[1]


def _loop_plan(
    ctx: _LayerContext,
    mid: str,
    loop: OffsetLoop,
    safe: SafePath,
    cands: Candidates,
    patches: Patches,
    vis: np.ndarray,
    notes: list[str],
) -> tuple[list[tuple[MissionResult, WallPlan]], list[str]]:
    """The paper's plan: poses on the safe loop, flown in arc order from the access point."""
    plan, layer, timer = ctx.scene.plan, ctx.layer, ctx.timer
    dil = 2.0 * plan.gps_error_m
    sel = _select(ctx, cands, vis, safe.length_m)
    notes = notes + list(sel.notes)
    timer.lap("optimisation")
    access = _access(ctx, safe.points)
    if access is None:
        timer.lap("legs")
        return [], [
            f"{mid} ({loop.label}) at {layer.altitude_m:.1f} m skipped: no safe route from the take-off point",
            *notes,
        ]
    entered = [f"{loop.label}: {n}" for n in access[3]]
    chosen = sel.chosen
    legs = order_and_legs(
        safe.points,
        access[1],
        cands.s_m[cands.pos_index[chosen]],
        cands.headings[chosen],
        chosen,
        ctx.omap,
        min_clearance_m=plan.min_clearance_m,
        dilation_m=dil,
    )
    timer.lap("legs")
    result = _result(ctx, mid, legs.items, legs.path, access, vis, sel, notes + entered)
    wp = WallPlan(layer, loop, ctx.omap, safe, cands, patches, vis, sel, legs)
    return [(result, wp)], entered


def _free_plan(
    ctx: _LayerContext,
    mid: str,
    loop: OffsetLoop,
    patches: Patches,
    notes: list[str],
    near_only_m: float | None = None,
) -> tuple[list[tuple[MissionResult, WallPlan]], list[str], int] | None:
    """Poses anywhere in free space, toured piece by piece; None when no camera can stand anywhere.
    A gap layer (``near_only_m``) keeps the patches free space sees only from nearer than that."""
    plan, layer, timer = ctx.scene.plan, ctx.layer, ctx.timer
    dil = 2.0 * plan.gps_error_m
    space = free_space(ctx.grid(), ctx.obstacles_grid, plan.min_clearance_m, dil)
    if near_only_m is not None:
        near = normal_depths(space, patches, plan.distance_m, plan.min_clearance_m) < near_only_m
        patches = Patches(patches.centres[near], patches.normals[near], patches.widths[near])
        if not len(patches):
            return None
    cands, shrunk = free_candidates(
        space,
        loop.points,
        loop.targets,
        patches,
        distance_m=plan.distance_m,
        min_clearance_m=plan.min_clearance_m,
        step_m=plan.path_sampling_m,
        max_view_angle_deg=plan.max_view_angle_deg,
        max_range_m=plan.range_m,
    )
    if not len(cands):
        return None
    vis = _visibility(ctx, cands, patches)
    timer.lap("visibility")
    sel = _select(ctx, cands, vis, float(shapely.LinearRing(loop.points).length))
    timer.lap("optimisation")
    chosen = sel.chosen
    pos_of = cands.pos_index[chosen]
    found = tours(
        space,
        cands.positions[pos_of],
        cands.headings[chosen],
        cands.s_m[pos_of],
        chosen,
        ctx.omap,
        min_clearance_m=plan.min_clearance_m,
        dilation_m=dil,
    )
    extra = [
        f"{mid} ({loop.label}) at {layer.altitude_m:.1f} m: the offset loop is blocked or sees too little; "
        f"{len(found)} tour(s) through free space"
    ]
    note = shrunk_note(shrunk, np.unique(pos_of))
    if note:
        extra.append(f"{mid}: {note}")
    out: list[tuple[MissionResult, WallPlan]] = []
    skipped = 0
    for n, tour in enumerate(found):
        access = _access(ctx, tour.path)
        if access is None:
            skipped += 1
            continue
        tid = mid + (f"-{chr(97 + n)}" if len(found) > 1 else "")
        kind = "loop" if tour.closed else "out and back"
        tnotes = [*notes, *sel.notes, f"{kind} through free space ({len(tour.items)} items)", *access[3]]
        result = _result(ctx, tid, tour.items, tour.path, access, vis, sel, tnotes)
        safe = SafePath(tour.path, loop.points, 0, 0.0, ())
        legs = Legs(tour.items, tour.path)
        depths = normal_depths(space, patches, plan.distance_m, plan.min_clearance_m)
        out.append((result, WallPlan(layer, loop, ctx.omap, safe, cands, patches, vis, sel, legs, depths)))
    timer.lap("legs")
    if skipped:
        extra.append(f"{mid}: {skipped} piece(s) of free space unreachable from the take-off point")
    flown = [it.candidate for r, _ in out for it in r.items if it.photo]
    served = _served(vis[np.array(flown, dtype=np.int64)], plan.k) if flown else 0
    return out, extra, served


OVER_ROOF_CANDIDATES = 16  # entry points tried, nearest the take-off point first


def _top_near(scene: Scene, area: BaseGeometry) -> float:
    """The highest top of any solid of the site model (building, obstacles, mesh, terrain) in ``area``."""
    shapely.prepare(area)
    tops = [scene.base_m]
    tops += [s.top_m for s in scene.site_model.solids if area.intersects(s.footprint)]
    return max(tops)


def access_over_roof(
    scene: Scene, takeoff: FloatArray, path: FloatArray, altitude_m: float
) -> tuple[FloatArray, float, float] | None:
    """A straight access route flown higher than the mission (over the roof, into a courtyard).

    For entry points on ``path`` (nearest the take-off point first) the route's altitude is the
    lowest z >= the top of every building level and obstacle near the straight line
    + min_clearance_m + gps_error_m (rounded up to 0.1 m), not above the altitude limit; the
    line must keep the GPS margin from the obstacle map at that altitude, and the vertical
    columns at the entry point and the take-off point min clearance from every solid of the site
    model over their height ranges. Returns (route, arc position of the entry point, altitude) or None; None for a target
    given only as a mesh (no levels whose tops the route could be proven over).
    """
    if not scene.levels:
        return None
    plan = scene.plan
    dil = 2.0 * plan.gps_error_m
    need = max(plan.min_clearance_m + CLEARANCE_MARGIN_M, dil)
    # the climb and descent columns keep min clearance: the entry point lies on a tour whose
    # margin already shrank towards it where a gap needed (a tree beside the wall), and the
    # column rises from there
    column_need = plan.min_clearance_m + CLEARANCE_MARGIN_M
    vc = vertical_clearance_m(scene)
    total = float(closed_arclength(path)[-1])
    s = np.linspace(0.0, total, max(int(total), 8), endpoint=False)
    pts = interpolate_closed(path, s)
    dist = np.hypot(*(pts - takeoff).T)
    maps: dict[float, ObstacleMap] = {}
    columns: dict[float, tuple[BaseGeometry, BaseGeometry]] = {}  # (take-off climb, entry descent)
    takeoff_ground = float(scene.site_model.ground_at(takeoff[None, :])[0])
    for k in np.argsort(dist, kind="stable")[:OVER_ROOF_CANDIDATES]:
        line = shapely.LineString([takeoff, pts[k]])
        z = math.ceil((_top_near(scene, line.buffer(need)) + vc) * 10.0 - 1e-9) / 10.0
        if z <= altitude_m or z > scene.drone.max_altitude_m:
            continue
        if z not in maps:
            maps[z] = obstacle_map(scene, z, vc)
            columns[z] = (column_hazards(scene, z, takeoff_ground), column_hazards(scene, z, altitude_m))
        if not leg_is_clear(takeoff, pts[k], maps[z], plan.min_clearance_m, dil):
            continue
        # each column against its own hazards: the take-off climb starts on the take-off ground
        # (rising terrain beside the entry point far uphill is no hazard of it), the descent at
        # the entry point ends at the mission's altitude
        climb, descent = columns[z]
        gaps = [
            shapely.distance(shapely.Point(takeoff), climb) if not climb.is_empty else math.inf,
            shapely.distance(shapely.Point(pts[k]), descent) if not descent.is_empty else math.inf,
        ]
        if min(gaps) >= column_need:
            return np.vstack([takeoff, pts[k]]), float(s[k]), z
    return None


ROOF_REACH = 0.75  # a lower roof is photographed from a higher roof mission when it lies within
# this share of the maximum range below it; else it gets a lawnmower of its own


def _roof_plans(scene: Scene) -> list[tuple[float, float, BaseGeometry, list[BaseGeometry]]]:
    """(altitude, top of the highest roof under it, area, the roof surfaces in it) of every roof
    mission, highest first: each roof surface of every level is flown by the first mission
    within reach above it."""
    plan, limit = scene.plan, scene.drone.max_altitude_m
    plans: list[tuple[float, float, BaseGeometry, list[BaseGeometry]]] = []
    for top, area in roof_surfaces(scene):
        if plans and plans[-1][0] - top <= ROOF_REACH * plan.range_m:
            alt, high, prev, surfaces = plans[-1]
            plans[-1] = (alt, high, shapely.union_all([prev, area]), [*surfaces, area])
            continue
        plans.append((min(top + plan.roof_height_above_m, limit), top, area, [area]))
    return plans


SPOT_OFFSET_M = 0.5  # the K photos over a small roof piece stand this far round its centre


def _roof_spots(surfaces: list[BaseGeometry], lines: RoofLines, k: int, bad: BaseGeometry) -> FloatArray:
    """K nadir photos over every piece of a roof surface smaller than one lawnmower cell (a light
    well seen only from nearly straight above, a sliver between lines), where they may stand."""
    cell = lines.line_spacing_m * lines.photo_spacing_m
    out = []
    for piece in (p for surface in surfaces for p in shapely.get_parts(surface)):
        if piece.area >= cell:
            continue
        centre = np.asarray(piece.representative_point().coords[0])
        angles = np.arange(k) * 2.0 * math.pi / k
        ring = centre + SPOT_OFFSET_M * np.column_stack([np.cos(angles), np.sin(angles)])
        ok = ~shapely.contains_xy(bad, ring[:, 0], ring[:, 1]) if not bad.is_empty else np.ones(k, bool)
        out += list(ring[ok])
    return np.array(out).reshape(-1, 2)


def _roof_missions(scene: Scene, takeoff: FloatArray) -> tuple[list[MissionResult], list[str]]:
    """One lawnmower mission per roof plan (``_roof_plans``): "roof", then "roof-2", ..."""
    results: list[MissionResult] = []
    notes: list[str] = []
    plans = _roof_plans(scene)
    for n, (alt, top, area, surfaces) in enumerate(plans):
        mid = "roof" if n == 0 else f"roof-{n + 1}"
        res, more = _roof_mission(scene, takeoff, mid, area, alt, top, surfaces)
        notes += more
        if res is not None:
            results.append(res)
    return results, notes


def _roof_mission(
    scene: Scene,
    takeoff: FloatArray,
    mid: str,
    area: BaseGeometry,
    alt: float,
    top: float,
    surfaces: list[BaseGeometry] | None = None,
) -> tuple[MissionResult | None, list[str]]:
    """A nadir lawnmower over ``area`` at ``alt``: lines in order where every leg is clear, else a
    tour through the free space at that altitude joining the photo positions in lawnmower order."""
    plan, drone = scene.plan, scene.drone
    notes: list[str] = []
    if top + plan.roof_height_above_m > drone.max_altitude_m:
        notes.append(f"{mid}: altitude clamped from {top + plan.roof_height_above_m:.1f} m to the limit")
    if alt - top < vertical_clearance_m(scene) + 1.0:
        return None, [*notes, f"{mid} skipped: the altitude limit leaves no safe height above the roof"]
    t = _Timer()
    omap = obstacle_map(scene, alt, vertical_clearance_m(scene))
    lines = lawnmower(area, scene.camera, plan, alt - top)
    dil = 2.0 * plan.gps_error_m
    bad = shapely.union_all([omap.dilated_obstacles, omap.building.buffer(dil)])
    keep = (
        ~shapely.contains_xy(bad, lines.positions[:, 0], lines.positions[:, 1])
        if not bad.is_empty
        else np.ones(len(lines.positions), bool)
    )
    if not keep.all():
        notes.append(f"{mid}: {int((~keep).sum())} photo positions dropped near obstacles")
    pos, head = lines.positions[keep], lines.headings[keep]
    spots = _roof_spots(surfaces if surfaces is not None else [area], lines, plan.k, bad)
    if len(spots):
        pos = np.vstack([pos, spots])
        head = np.concatenate([head, np.full(len(spots), head[-1] if len(head) else 0.0)])
        notes.append(
            f"{mid}: {len(spots)} photos over roof pieces smaller than a lawnmower cell (light wells, slivers)"
        )
    _, uniq = np.unique(np.round(pos, 6), axis=0, return_index=True)
    order = np.sort(uniq)
    pos, head = pos[order], head[order]
    if len(pos) < 2:
        return None, [*notes, f"{mid} skipped: no safe photo positions"]
    grid = _lazy_grid(omap.hazards, shapely.MultiPoint(np.vstack([pos, takeoff[None]])).envelope)
    loop_ok = all(
        leg_is_clear(pos[i], pos[(i + 1) % len(pos)], omap, plan.min_clearance_m, dil)
        for i in range(len(pos))
    )
    if loop_ok:
        path = pos.copy()
        cum = closed_arclength(path)[:-1]
        items = tuple(
            FlownItem(True, p, float(h), float(s), i)
            for i, (p, h, s) in enumerate(zip(path, head, cum, strict=True))
        )
    else:
        tour = tour_through(grid(), pos, head, np.arange(len(pos)), omap, plan.min_clearance_m, dil)
        if tour is None:
            return None, [*notes, f"{mid} skipped: its photo positions cannot be joined safely"]
        path, items = tour.path, tour.items
        notes.append(f"{mid}: lawnmower legs routed round obstacles")
    access = access_route(
        takeoff,
        path,
        omap,
        grid,
        min_clearance_m=plan.min_clearance_m,
        dilation_m=dil,
        saturation_m=dil + plan.min_clearance_m,
    )
    if access is None:
        return None, [*notes, f"{mid} skipped: no safe route from the take-off point"]
    route, _ = access
    # the access route must end at a vertex: join at the first photo
    route = (
        np.vstack([route[:-1], path[:1]])
        if leg_is_clear(route[-2], path[0], omap, plan.min_clearance_m, dil)
        else route
    )
    access_s = 0.0 if np.allclose(route[-1], path[0]) else float(access[1])
    t.lap("roof")
    empty = np.zeros(0, int)
    return MissionResult(
        mission_id=mid,
        kind=MissionKind.ROOF,
        altitude_m=alt,
        gimbal_pitch_deg=-90.0,
        items=items,
        patches_seen=tuple(0 for _ in items),
        safe_path=path,
        access=route,
        access_s_m=access_s,
        building=omap.building,
        obstacles=omap.obstacles,
        patch_counts=empty,
        patch_seeable=empty,
        k=plan.k,
        deficit_u=0.0,
        lower_bound_u=None,
        solver="lawnmower",
        solve_time_s=0.0,
        stage_times_s=dict(t.times),
        notes=(
            *notes,
            f"lawnmower over {area.area:.0f} m2 of roof (top {top:.1f} m): line spacing "
            f"{lines.line_spacing_m:.1f} m, photo spacing {lines.photo_spacing_m:.1f} m",
        ),
    ), []


def _plan_layer(
    scene: Scene,
    number: int,
    layer: Layer,
    takeoff: FloatArray,
    near_only_m: float | None = None,
    below_alt_m: float | None = None,
    ground_window_m: tuple[float, float] | None = None,
    focus: BaseGeometry | None = None,
) -> tuple[list[tuple[MissionResult, WallPlan]], list[str], float]:
    """Every mission (one per offset loop) at one layer; also the closest path-to-wall distance."""
    plan = scene.plan
    timer = _Timer()
    walls = building_at(scene, layer.slice_z_m)
    if walls.is_empty:
        return [], [], math.inf
    omap = obstacle_map(scene, layer.altitude_m, vertical_clearance_m(scene))
    notes = list(omap.notes)
    loops, loop_notes = offset_loops(walls, plan.distance_m, vertical_clearance_m(scene))
    notes += [f"layer at {layer.altitude_m:.1f} m: {n}" for n in loop_notes]
    timer.lap("obstacle_map")
    region = (
        shapely.union_all([shapely.Polygon(lp.points) for lp in loops] + [shapely.Point(takeoff)])
        if focus is None
        else shapely.union_all([focus.buffer(plan.distance_m + FOCUS_REACH_M), shapely.Point(takeoff)])
    )
    grid = _lazy_grid(omap.hazards, region)
    out: list[tuple[MissionResult, WallPlan]] = []
    closest = math.inf  # closest approach of a path to its wall where some patch lacks views
    obstacles_grid = _lazy_grid(omap.obstacles, region)
    ctx = _LayerContext(
        scene, layer, walls, omap, grid, obstacles_grid, takeoff, timer, below_alt_m, ground_window_m, focus
    )
    for oi, loop in enumerate(loops):
        mid = f"wall-{number:02d}" + (f"-{chr(97 + oi)}" if len(loops) > 1 else "")
        got, skip = _wall_mission(ctx, mid, loop, near_only_m)
        notes += skip
        for res, wp in got:
            out.append((res, wp))
            short = wp.visibility.sum(axis=0) < plan.k
            if short.any():
                if wp.patch_depths is not None:  # free space: how close the camera can stand
                    dist = wp.patch_depths[short]
                    dist = dist[np.isfinite(dist)]
                else:
                    dist = shapely.distance(
                        shapely.points(wp.patches.centres[short]), closed_line(wp.safe.points)
                    )
                if len(dist):
                    closest = min(closest, float(np.quantile(dist, GAP_DEPTH_QUANTILE)))
    return out, notes, closest


def _short_patches(got: list[tuple[MissionResult, WallPlan]], k: int) -> Patches | None:
    """The patches that a layer's missions leave short of K views (None: none)."""
    parts = [wp.visibility.sum(axis=0) < k for _, wp in got]
    sel = [(wp.patches, m) for (_, wp), m in zip(got, parts, strict=True) if len(wp.patches) and m.any()]
    if not sel:
        return None
    return Patches(
        np.vstack([p.centres[m] for p, m in sel]),
        np.vstack([p.normals[m] for p, m in sel]),
        np.concatenate([p.widths[m] for p, m in sel]),
    )


def _uphill(scene: Scene, layer: Layer, short: Patches | None) -> Patches | None:
    """Of the patches a terrain layer leaves short, those with no camera position in front of them
    at its altitude (the ground rises there): the others lack views for other reasons (a tree in
    front, a narrow gap), which flying higher over rising ground does not mend."""
    if short is None:
        return None
    plan, model = scene.plan, scene.site_model
    hazards = obstacle_map(scene, layer.altitude_m, vertical_clearance_m(scene)).hazards
    blocked = ~np.isfinite(free_view_depths(hazards, short, plan.distance_m, plan.min_clearance_m))
    foot = model.ground_at(short.centres + GROUND_PROBE_M * short.normals)
    ahead = model.ground_at(short.centres + plan.distance_m * short.normals)
    blocked &= ahead - foot >= plan.min_clearance_m  # the ground rises in front (else a climb over
    # trees and hedges costs a layer's planning for few views: left to the free space at their height)
    if not blocked.any():
        return None
    return Patches(short.centres[blocked], short.normals[blocked], short.widths[blocked])


def _climb(
    scene: Scene,
    layer: Layer,
    window: tuple[float, float],
    got: list[tuple[MissionResult, WallPlan]],
    takeoff: FloatArray,
) -> tuple[list[tuple[float, int, MissionResult, WallPlan]], list[str]]:
    """Higher layers for the walls a terrain layer leaves short (``planning.altitudes.climb_layer``):
    each flies only those walls, half a frame step higher, until none is short or ``CLIMB_STEPS``.
    A step where no camera position in front of them keeps clearance is passed over unplanned; the
    others aim the gimbal from where the first such positions stand."""
    plan = scene.plan
    out: list[tuple[float, int, MissionResult, WallPlan]] = []
    notes: list[str] = []
    short = _uphill(scene, layer, _short_patches(got, plan.k))
    for steps in range(1, CLIMB_STEPS + 1):
        if short is None:
            break
        high = climb_layer(scene, layer, steps)
        if high is None:
            break
        hazards = obstacle_map(scene, high.altitude_m, vertical_clearance_m(scene)).hazards
        depths = free_view_depths(hazards, short, plan.distance_m, plan.min_clearance_m)
        if not np.isfinite(depths).any():
            continue
        high = climb_layer(scene, layer, steps, float(np.median(depths[np.isfinite(depths)])))
        assert high is not None
        focus = shapely.MultiPoint(short.centres)
        found, layer_notes, _ = _plan_layer(scene, 0, high, takeoff, ground_window_m=window, focus=focus)
        out += [(high.altitude_m, i, res, wp) for i, (res, wp) in enumerate(found)]
        notes += layer_notes
        left = _short_patches(found, plan.k) if found else short
        n_left = 0 if left is None else len(left)
        notes.append(
            f"terrain layer at {layer.altitude_m:.1f} m: {len(short)} wall patch(es) short of K views, with no "
            f"camera position in front of them at that height, get a climb layer at {high.altitude_m:.1f} m looking down "
            f"({high.gimbal_pitch_deg:.0f} deg, {len(found)} mission(s), {len(short) - n_left} served)"
        )
        short = left
    return out, notes


def _courtyard_short(
    scene: Scene, layer: Layer, got: list[tuple[MissionResult, WallPlan]]
) -> list[tuple[Patches, float]]:
    """Per courtyard at ``layer``: its wall patches that the layer's missions leave short of K views
    (all of them where its mission was skipped: no free space in front), and the top of the roof
    round it."""
    plan = scene.plan
    walls = building_at(scene, layer.slice_z_m)
    if walls.is_empty:
        return []
    loops, _ = offset_loops(walls, plan.distance_m, vertical_clearance_m(scene))
    seen: dict[tuple[int, int], int] = {}
    for _, wp in got:
        chosen = [it.candidate for it in wp.legs.items if it.photo]
        counts = wp.visibility[np.asarray(chosen, dtype=np.int64)].sum(axis=0) if chosen else None
        for i, c in enumerate(wp.patches.centres):
            key = (round(float(c[0]) * 100), round(float(c[1]) * 100))
            seen[key] = seen.get(key, 0) + (int(counts[i]) if counts is not None else 0)
    out: list[tuple[Patches, float]] = []
    for loop in (lp for lp in loops if lp.courtyard):
        patches = wall_patches(loop.targets, plan.patch_size_m)
        if scene.site_model.has_terrain and len(patches):
            ground = scene.site_model.ground_at(patches.centres + GROUND_PROBE_M * patches.normals)
            keep = ground < layer.resp_hi_m - GROUND_ROW_M
            patches = Patches(patches.centres[keep], patches.normals[keep], patches.widths[keep])
        short = np.array(
            [
                seen.get((round(float(c[0]) * 100), round(float(c[1]) * 100)), 0) < plan.k
                for c in patches.centres
            ],
            dtype=bool,
        )
        if not short.any():
            continue
        court = shapely.Polygon(loop.targets[0]).buffer(ROOF_RIM_M)
        roof = max(
            (lv.height_m for lv in scene.levels if lv.footprint.intersects(court)),
            default=scene.building_top_m,
        )
        out.append((Patches(patches.centres[short], patches.normals[short], patches.widths[short]), roof))
    return out


def _over_roof(
    scene: Scene, layer: Layer, got: list[tuple[MissionResult, WallPlan]], takeoff: FloatArray
) -> tuple[list[tuple[float, int, MissionResult, WallPlan]], list[str]]:
    """Over-roof layers (``planning.altitudes.over_roof_layer``) for the courtyard walls ``layer``
    leaves short: each flies only those walls, from the free space over the courtyard."""
    out: list[tuple[float, int, MissionResult, WallPlan]] = []
    notes: list[str] = []
    for short, roof in _courtyard_short(scene, layer, got):
        high = over_roof_layer(scene, layer, roof)
        if high is None:
            notes.append(
                f"layer at {layer.altitude_m:.1f} m: courtyard walls short of K views; "
                "above the roof is over the altitude limit"
            )
            continue
        focus = shapely.MultiPoint(short.centres)
        found, layer_notes, _ = _plan_layer(scene, 0, high, takeoff, focus=focus)
        out += [(high.altitude_m, i, res, wp) for i, (res, wp) in enumerate(found)]
        notes += layer_notes
        left = _short_patches(found, scene.plan.k) if found else short
        n_left = 0 if left is None else len(left)
        notes.append(
            f"layer at {layer.altitude_m:.1f} m: {len(short)} courtyard wall patch(es) short of K views get an "
            f"over-roof layer at {high.altitude_m:.1f} m looking down ({high.gimbal_pitch_deg:.0f} deg, "
            f"{len(found)} mission(s), {len(short) - n_left} served)"
        )
    return out, notes


def _with_photos(
    planned: list[tuple[float, int, MissionResult, WallPlan]],
) -> tuple[list[tuple[float, int, MissionResult, WallPlan]], int]:
    """The wall missions that take a photo, and how many did not: a layer whose walls no free
    position sees (a climb step too low) plans a mission with nothing to fly for."""
    kept = [t for t in planned if any(it.photo for it in t[2].items)]
    return kept, len(planned) - len(kept)


def _suffix(i: int) -> str:
    """a, b, ..., z, aa, ab, ...: the missions sharing one altitude."""
    return chr(97 + i) if i < 26 else _suffix(i // 26 - 1) + chr(97 + i % 26)


def plan_details(scene: Scene, *, progress: bool = False) -> PlanDetails:
    """The survey with the per-mission internals."""
    plan = scene.plan
    if plan.distance_m <= plan.min_clearance_m:
        raise PlanningError(
            f"plan.distance_m {plan.distance_m} must exceed plan.min_clearance_m {plan.min_clearance_m}"
        )
    bands = height_bands(scene)
    if not bands:
        raise PlanningError(f"{scene.name}: the building has no wall to photograph (no height bands)")
    first_layers = {band: band_layers(scene, *band) for band in bands}
    roof_alt = (
        min(scene.building_top_m + plan.roof_height_above_m, scene.drone.max_altitude_m) if plan.roof else 0.0
    )
    top = max([lay.altitude_m for layers in first_layers.values() for lay in layers] + [roof_alt])
    takeoff, take_note = choose_takeoff(scene, top)
    notes: list[str] = [take_note]
    results: list[MissionResult] = []
    walls_out: dict[str, WallPlan] = {}
    planned: list[tuple[float, int, MissionResult, WallPlan]] = []
    bar = tqdm(
        total=sum(len(v) for v in first_layers.values()),
        desc="planning layers",
        unit="layer",
        disable=not progress,
        file=sys.stderr,
    )
    for band in bands:
        closest = math.inf
        for li, layer in enumerate(first_layers[band]):
            below = first_layers[band][li - 1].altitude_m if li else None
            got, layer_notes, near = _plan_layer(scene, 0, layer, takeoff, below_alt_m=below)
            planned += [(layer.altitude_m, i, res, wp) for i, (res, wp) in enumerate(got)]
            notes += [n for n in layer_notes if n not in notes]
            closest = min(closest, near)
            over, over_notes = _over_roof(scene, layer, got, takeoff)
            planned += over
            notes += [n for n in over_notes if n not in notes]
            bar.update(1)
        for layer, window in terrain_layers(scene, *band, first_layers[band]):
            got, layer_notes, near = _plan_layer(scene, 0, layer, takeoff, ground_window_m=window)
            planned += [(layer.altitude_m, i, res, wp) for i, (res, wp) in enumerate(got)]
            notes += [n for n in layer_notes if n not in notes]
            notes.append(
                f"band {band[0]:.1f}-{band[1]:.1f} m: walls standing on ground {window[0]:.1f}-{window[1]:.1f} m, "
                f"which the layers below cannot fly over, get a terrain layer at {layer.altitude_m:.1f} m "
                f"({len(got)} mission(s))"
            )
            climbed, climb_notes = _climb(scene, layer, window, got, takeoff)
            planned += climbed
            notes += [n for n in climb_notes if n not in notes]
        if closest < NEAR_WALL_FACTOR * plan.distance_m:
            # a narrow gap: the frame is short there; extra layers photograph only the walls near it
            fine = [
                lay
                for lay in band_layers(
                    scene, *band, wall_distance_m=closest, vertical_overlap=GAP_VERTICAL_OVERLAP
                )
                if all(abs(lay.altitude_m - n.altitude_m) > 0.25 for n in first_layers[band])
            ]
            added = 0
            for layer in fine:
                got, layer_notes, _ = _plan_layer(
                    scene, 0, layer, takeoff, near_only_m=NEAR_WALL_FACTOR * plan.distance_m
                )
                planned += [(layer.altitude_m, i, res, wp) for i, (res, wp) in enumerate(got)]
                notes += [n for n in layer_notes if n not in notes]
                added += len(got)
            notes.append(
                f"band {band[0]:.1f}-{band[1]:.1f} m: walls seen from {closest:.1f} m only (narrow gap) lack views; "
                f"{added} extra gap mission(s) photograph the walls there"
            )
    planned, empty = _with_photos(planned)
    if empty:
        notes.append(f"{empty} wall mission(s) that would take no photo left out (nothing there to see)")
    planned.sort(key=lambda t: (t[0], t[1]))
    levels = sorted({round(t[0], 3) for t in planned})
    multi = {lv: sum(1 for t in planned if round(t[0], 3) == lv) > 1 for lv in levels}
    seen_at: dict[float, int] = {}
    for alt, _, res, wp in planned:
        number = levels.index(round(alt, 3)) + 1
        i = seen_at.get(round(alt, 3), 0)
        seen_at[round(alt, 3)] = i + 1
        mid = f"wall-{number:02d}" + (f"-{_suffix(i)}" if multi[round(alt, 3)] else "")
        res = dataclasses.replace(res, mission_id=mid)
        results.append(res)
        walls_out[mid] = wp
    bar.close()
    if plan.roof:
        roofs, roof_notes = _roof_missions(scene, takeoff)
        notes += roof_notes
        results += roofs
    if not results:
        raise PlanningError(
            f"{scene.name}: no mission could be planned safely; see: " + "; ".join(notes[-3:])
        )
    if not any(r.kind is MissionKind.WALL for r in results):
        # what can be flown is planned, and the rest reported: the roof alone still helps a model
        notes.append(
            "no wall mission could be planned safely: the survey holds the roof only (see the notes above)"
        )
    survey = build_survey(scene, results, takeoff, notes)
    _check_clearance(survey)
    return PlanDetails(survey, walls_out, takeoff)


def _check_clearance(survey: Survey) -> None:
    """Last line of defence: no edge of any path, route or leg closer than min clearance."""
    need = survey.plan.min_clearance_m - 1e-6
    for m in survey.missions:
        for value, what in (
            (m.stats.min_clearance_wall_m, "building"),
            (m.stats.min_clearance_obstacle_m, "obstacle"),
        ):
            if value is not None and value < need:
                raise PlanningError(
                    f"mission {m.id}: a leg passes {value:.2f} m from the {what} (minimum {need:.2f} m)"
                )
