"""What every mission of one wall layer shares (``LayerContext``), its wall patches and its visibility.

A layer (``planning.altitudes.Layer``) is planned against one obstacle map, one clearance grid
and one take-off point; its patches are the walls sliced at its height, less those under the
ground (sloped sites) or outside a climb or gap layer's focus, and its visibility matrix is the
strict model of ``planning.visibility`` with the 2.5-D occluders a layer looking down needs.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from planning.altitudes import BRIDGE_NOTE, Layer, goes_on_above
from planning.fmm import ClearanceGrid, make_grid
from planning.geometry import FloatArray, closed_line
from planning.legs import Legs
from planning.obstacles import ObstacleMap
from planning.offset import OffsetLoop
from planning.patches import Patches, wall_patches
from planning.safe_path import SafePath
from planning.scene import Scene
from planning.solvers import Selection
from planning.visibility import Candidates, HeightOccluder, visibility_matrix

__all__ = ["LayerContext", "Timer", "WallPlan", "layer_patches", "layer_visibility", "lazy_grid"]

GRID_MARGIN_M = 25.0  # the FMM grid reaches this far beyond the offset loops (room to route around)
GROUND_PROBE_M = 0.5  # the ground at a wall patch is read this far out along its normal
GROUND_ROW_M = 0.25  # rows closer than this to the ground are not asked for
TERRAIN_BLOCK_MARGIN_M = 0.3  # a layer lower than the ground + min clearance + this cannot serve a patch
FOCUS_TOLERANCE_M = 0.3  # a climb layer's patches: those this close to the short ones of the layer below
DECLARED_CELL_M = 0.5  # the declared obstacles' tops are rastered at this for a layer looking down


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


class Timer:
    def __init__(self) -> None:
        self.times: dict[str, float] = {}
        self._t = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.times[name] = self.times.get(name, 0.0) + now - self._t
        self._t = now


def lazy_grid(hazards: BaseGeometry, region: BaseGeometry) -> Callable[[], ClearanceGrid]:
    cache: list[ClearanceGrid] = []

    def get() -> ClearanceGrid:
        if not cache:
            cache.append(make_grid(hazards, region.buffer(GRID_MARGIN_M).bounds))
        return cache[0]

    return get


@dataclass(frozen=True)
class LayerContext:
    """What every mission of one layer shares."""

    scene: Scene
    layer: Layer
    walls: BaseGeometry
    omap: ObstacleMap
    grid: Callable[[], ClearanceGrid]
    obstacles_grid: Callable[[], ClearanceGrid]
    takeoff: FloatArray
    timer: Timer
    below_alt_m: float | None = None  # the band's layer below this one (None: the lowest)
    ground_window_m: tuple[float, float] | None = None  # a terrain layer: the ground its patches stand on
    focus: BaseGeometry | None = None  # a climb layer: only the patches at these points


def layer_patches(
    ctx: LayerContext, loop: OffsetLoop, near_to: FloatArray | None, near_only_m: float | None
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
    if ctx.layer.note == BRIDGE_NOTE and ctx.scene.levels and len(patches):
        # a bridge ring is for the roof edge: a taller part's walls the band's top level layer
        # frames up to the band's top (``band_layers``), and the next band's layers go on above
        keep &= ~goes_on_above(ctx.scene, patches.centres, patches.normals, ctx.layer.band_hi_m)
    if near_only_m is not None and near_to is not None and len(patches):
        keep &= shapely.distance(shapely.points(patches.centres), closed_line(near_to)) < near_only_m
    return Patches(patches.centres[keep], patches.normals[keep], patches.widths[keep])


def _rows_down(ctx: LayerContext, patches: Patches) -> float | FloatArray:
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


def layer_visibility(ctx: LayerContext, cands: Candidates, patches: Patches) -> np.ndarray:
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


def _height_occluder(ctx: LayerContext, patches: Patches, down: float | FloatArray) -> HeightOccluder | None:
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


def _with_target_tops(ctx: LayerContext, xs: FloatArray, ys: FloatArray, z: FloatArray) -> FloatArray:
    """``z`` raised to the target's level tops: seen from over the roof, a wing hides the courtyard
    wall behind it by its height, not by its outline."""
    for level in ctx.scene.levels:
        z = np.where(shapely.contains_xy(level.footprint, xs, ys), np.maximum(z, level.height_m), z)
    return z


def _declared_heights(ctx: LayerContext, patches: Patches, down: float | FloatArray) -> HeightOccluder:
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
