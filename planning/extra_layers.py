"""Layers added to the band layers for what they leave: climb layers over rising ground, over-roof
layers into courtyards, and bridge layers that tie each roof to its walls."""

from __future__ import annotations

import numpy as np
import shapely

from planning.altitudes import Layer, bridge_layer, climb_layer, over_roof_layer, vertical_clearance_m
from planning.boundary import building_at
from planning.freespace import free_view_depths
from planning.geometry import FloatArray
from planning.layer_context import GROUND_PROBE_M, GROUND_ROW_M, WallPlan
from planning.obstacles import obstacle_map
from planning.offset import offset_loops
from planning.patches import Patches, wall_patches
from planning.scene import Scene
from planning.survey_builder import MissionResult
from planning.wall_missions import plan_layer

__all__ = ["bridges", "climb", "over_roof"]

CLIMB_STEPS = 4  # walls a terrain layer leaves short of K views get up to this many higher layers
ROOF_RIM_M = 1.0  # the roof round a courtyard: the levels this close to its walls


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


def climb(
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
        found, layer_notes, _ = plan_layer(scene, 0, high, takeoff, ground_window_m=window, focus=focus)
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


def over_roof(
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
        found, layer_notes, _ = plan_layer(scene, 0, high, takeoff, focus=focus)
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


def bridge_jobs(scene: Scene, bands: list[tuple[float, float]]) -> list[tuple[tuple[float, float], Layer]]:
    """The bridge layers (``planning.altitudes.bridge_layer``) to plan, each with its band: an
    oblique ring over every band's roof edge, so the roof photos and the wall photos join in one
    model. Planned by the caller beside the wall layers (they are independent of them)."""
    out = []
    for band in bands:
        layer = bridge_layer(scene, *band)
        if layer is not None:
            out.append((band, layer))
    return out


def bridges(
    jobs: list[tuple[tuple[float, float], Layer]],
    planned: list[tuple[list[tuple[MissionResult, WallPlan]], list[str], float]],
    notes: list[str],
) -> list[tuple[float, int, MissionResult, WallPlan]]:
    """The bridge layers' missions, from ``planned`` (``plan_layer``'s result for each job)."""
    out: list[tuple[float, int, MissionResult, WallPlan]] = []
    for (band, layer), (got, layer_notes, _) in zip(jobs, planned, strict=True):
        out += [(layer.altitude_m, i, res, wp) for i, (res, wp) in enumerate(got)]
        notes += [n for n in layer_notes if n not in notes]
        notes.append(
            f"band {band[0]:.1f}-{band[1]:.1f} m: a bridge layer at {layer.altitude_m:.1f} m looking down "
            f"{-layer.gimbal_pitch_deg:.0f} deg ties the roof to the walls ({len(got)} mission(s))"
        )
    return out
