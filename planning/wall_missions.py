"""The missions of one wall layer: per offset loop, the safe loop's poses or tours through free space.

safe path (FM^2 detours) -> candidates and visibility -> pose selection (K views of every patch,
a photo in every view window) -> order and legs -> access route. Where the loop is blocked or
sees less than free space could, the layer is flown in free space (``planning.freespace``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from missions.model import MissionKind
from planning.altitudes import BRIDGE_NOTE, Layer, vertical_clearance_m
from planning.boundary import building_at
from planning.chain import joined_selection, reinforced_selection
from planning.fmm import ClearanceGrid
from planning.freespace import free_candidates, free_space, normal_depths, shrunk_note, tours
from planning.geometry import FloatArray, closed_line
from planning.layer_context import LayerContext, Timer, WallPlan, layer_patches, layer_visibility, lazy_grid
from planning.legs import FlownItem, Legs, access_route, order_and_legs
from planning.obstacles import ObstacleMap, obstacle_map
from planning.offset import OffsetLoop, offset_loops
from planning.overlap import view_windows, window_spacing_m
from planning.patches import Patches
from planning.roof_access import access_over_roof
from planning.safe_path import SafePath, find_bays, safe_loop
from planning.scene import Scene
from planning.solvers import Selection, paper_photo_count, solve
from planning.survey_builder import MissionResult
from planning.visibility import Candidates, candidates

__all__ = ["photo_count", "plan_layer"]

ITEMS_PER_PHOTO = 3  # waypoint + gimbal + capture: what one photo costs of the item limit

FOCUS_REACH_M = 6.0  # a climb layer's raster reaches this much farther than distance_m round its walls
GAP_DEPTH_QUANTILE = 0.1  # gap layers are spaced for the walls seen from this close (a robust minimum)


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


def photo_count(scene: Scene, path_length: float) -> int:
    plan = scene.plan
    cap = max(1, (scene.drone.max_mission_items - 8) // ITEMS_PER_PHOTO)
    if plan.photos_per_mission is not None:
        return plan.photos_per_mission
    width = scene.camera.footprint_m(plan.distance_m)[0]
    return paper_photo_count(path_length, width, plan.k, cap)


def _select(
    ctx: LayerContext,
    cands: Candidates,
    vis: np.ndarray,
    path_length_m: float,
    targets: tuple[FloatArray, ...],
    closed: bool,
) -> Selection:
    """The layer's photos: K views of every patch, and a photo in every view window
    (``planning.overlap``) so that neighbours overlap enough to match."""
    plan = ctx.scene.plan
    n_head = len(cands.headings) // max(len(cands.positions), 1)
    roomy = _gnss_roomy(ctx, cands) if plan.for_reconstruction else np.ones(len(cands), bool)
    windows = (
        view_windows(
            cands,
            targets,
            vis.any(axis=1) & roomy,
            window_spacing_m(
                ctx.scene.camera,
                plan.distance_m / max(math.cos(math.radians(ctx.layer.gimbal_pitch_deg)), 0.5),
            ),
            path_length_m if closed else None,
        )
        if plan.for_reconstruction
        else []
    )
    sel = solve(
        plan.solver,
        vis,
        plan.k,
        n=photo_count(ctx.scene, path_length_m),
        s_m=cands.s_m,
        pos_index=cands.pos_index,
        n_headings=n_head,
        seed=plan.seed,
        time_limit_s=plan.time_limit_s,
        windows=windows,
    )
    # the fixed-N solvers keep the paper's N (and ignore the windows): nothing is added to them
    joins = plan.for_reconstruction and plan.solver == "min-photos"
    return _joined(sel, vis, cands, roomy) if joins else sel


def _gnss_roomy(ctx: LayerContext, cands: Candidates) -> np.ndarray:
    """The candidates that stand ``min_clearance_m + gps_error_m`` from the building and every
    obstacle at the layer's altitude.

    Only these serve the photos added for matching (view windows, joins): a narrow gap (a
    neighbour a few metres from the wall) has room for min clearance but not for the GNSS error
    on top, and a 2 m drift there took a drift flight of the CityJSON site within 1.1 m of the
    wall. Its walls keep the K views the coverage solve gives them, as in the default plan."""
    plan = ctx.scene.plan
    hazards = ctx.omap.hazards
    if hazards.is_empty or not len(cands):
        return np.ones(len(cands), bool)
    gap = shapely.distance(shapely.points(cands.positions), hazards)
    return np.asarray(gap >= plan.min_clearance_m + plan.gps_error_m)[cands.pos_index]


def _joined(sel: Selection, vis: np.ndarray, cands: Candidates, roomy: np.ndarray) -> Selection:
    """The selection with the photos that join its predicted view graph (``planning.chain``),
    chosen among the ``roomy`` candidates only."""
    chosen, added, left = joined_selection(vis, cands.headings, sel.chosen, roomy)
    chosen, doubled, weak = reinforced_selection(vis, cands.headings, chosen, roomy)
    notes = list(sel.notes)
    if added:
        notes.append(f"{added} photo(s) added to join the layer's photos into one chain")
    if doubled:
        notes.append(f"{doubled} photo(s) added so that no single match holds the layer's photos together")
    if weak:
        notes.append(f"{weak} small group(s) of photos still hang on a single predicted match (no pose doubles it)")
    if left > 1:
        notes.append(f"the layer's photos are predicted to match in {left} separate groups (no pose joins them)")
    return dataclasses.replace(sel, chosen=chosen, notes=tuple(notes))


def _served(vis: np.ndarray, k: int) -> int:
    """How many views the candidates can give the patches, counted up to K each."""
    return int(np.minimum(vis.sum(axis=0), k).sum()) if vis.size else 0


def _access(ctx: LayerContext, path: FloatArray) -> tuple[FloatArray, float, float | None, list[str]] | None:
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
    ctx: LayerContext,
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
    ctx: LayerContext, mid: str, loop: OffsetLoop, near_only_m: float | None = None
) -> tuple[list[tuple[MissionResult, WallPlan]], list[str]]:
    """The missions of one offset loop: the loop itself where it is flyable and serves the walls as
    well as free space can, else tours through the layer's free space (``planning.freespace``)."""
    scene, layer, timer = ctx.scene, ctx.layer, ctx.timer
    plan = scene.plan
    if ctx.focus is not None:  # a climb layer: a few walls, flown from free space only
        patches = layer_patches(ctx, loop, None, None)
        if not len(patches):
            return [], []
        free = _free_plan(ctx, mid, loop, patches, [])
        return (free[0], free[1]) if free is not None else ([], [])
    safe, notes = _safe_for_loop(scene, loop, ctx.omap, ctx.grid, ctx.walls)
    timer.lap("safe_path")
    patches = layer_patches(ctx, loop, safe.points if safe is not None else None, near_only_m)
    if not len(patches):
        return [], []
    loop_vis: np.ndarray | None = None
    if safe is not None:
        notes += list(safe.notes)
        cands = candidates(
            safe.points, loop.targets, plan.path_sampling_m, plan.max_view_angle_deg, patches, plan.range_m
        )
        loop_vis = layer_visibility(ctx, cands, patches)
        timer.lap("visibility")
        # a bridge layer's rows are the band layers' to cover: it needs its loop over the roof edge,
        # not free-space tours for the views its loop misses (on a crowded site they cost a third
        # of the planning time)
        if _served(loop_vis, plan.k) < plan.k * len(patches) and layer.note != BRIDGE_NOTE:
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
    ctx: LayerContext,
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
    sel = _select(ctx, cands, vis, safe.length_m, loop.targets, closed=True)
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
    ctx: LayerContext,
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
    vis = layer_visibility(ctx, cands, patches)
    timer.lap("visibility")
    sel = _select(ctx, cands, vis, float(shapely.LinearRing(loop.points).length), loop.targets, closed=False)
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


def plan_layer(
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
    timer = Timer()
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
    grid = lazy_grid(omap.hazards, region)
    out: list[tuple[MissionResult, WallPlan]] = []
    closest = math.inf  # closest approach of a path to its wall where some patch lacks views
    obstacles_grid = lazy_grid(omap.obstacles, region)
    ctx = LayerContext(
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
