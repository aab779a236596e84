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
from dataclasses import dataclass, field

from tqdm import tqdm

from missions.errors import PlanningError
from missions.model import MissionKind, Survey
from planning.altitudes import (
    RECONSTRUCTION_FALLBACK_OVERLAP,
    Layer,
    band_layers,
    height_bands,
    reconstruction_overlap,
    terrain_layers,
)
from planning.evaluate import CheckScene, check_scene
from planning.extra_layers import bridge_jobs, bridges, climb, over_roof
from planning.geometry import FloatArray
from planning.layer_context import WallPlan
from planning.parallel import fork_map
from planning.roof_missions import roof_missions
from planning.scene import Scene
from planning.survey_builder import MissionResult, build_survey
from planning.takeoff import choose_takeoff
from planning.viewgraph import ViewGraph, survey_viewgraph
from planning.wall_missions import plan_layer

__all__ = ["PlanDetails", "plan_details", "plan_survey"]

GAP_VERTICAL_OVERLAP = 0.2  # gap layers: every row is still seen K times, so less layer overlap is needed
NEAR_WALL_FACTOR = 0.9  # patches short of K views this close (x d) to the path get extra gap layers


@dataclass(frozen=True)
class PlanDetails:
    """The survey and what it was made from."""

    survey: Survey
    walls: dict[str, WallPlan] = field(default_factory=dict)
    takeoff_xy: FloatArray | None = None
    planned: Scene | None = None  # the scene as planned: its layer overlap after any fall-back
    graph: ViewGraph | None = None  # the survey's predicted view graph, where planning needed it
    check: CheckScene | None = None  # the 3-D check's scene (mesh, patches) planning built for that graph


def plan_survey(scene: Scene, *, progress: bool = False) -> Survey:
    """Plan every wall layer and the roof of ``scene``; the result is the mission model."""
    return plan_details(scene, progress=progress).survey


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


def plan_details(scene: Scene, *, progress: bool = False, workers: int | None = None) -> PlanDetails:
    """The survey with the per-mission internals.

    ``workers``: processes for the independent layers (each band's layers and the bridge layers);
    None: as many as this process has CPUs, 1: all in this process (a district task's one CPU).
    The survey is the same either way.

    A plan for reconstruction spaces its layers at ``RECONSTRUCTION_VERTICAL_OVERLAP``; where the
    predicted view graph of that plan splits into groups SfM would reconstruct apart, the layers
    are planned again at ``RECONSTRUCTION_FALLBACK_OVERLAP`` (docs/planning.md).
    """
    details = _plan_details(scene, progress, workers, [])
    denser = _fallback_scene(scene)
    if denser is None:
        return details
    check = check_scene(scene)  # the same walls and mesh at either overlap: built once, reused by the report
    graph = survey_viewgraph(details.survey, scene, check=check)
    if graph.holds_together():
        return dataclasses.replace(details, graph=graph, check=check)  # the report's, not computed again
    sizes = "+".join(str(len(c)) for c in graph.components if len(c) > 1)
    note = (
        f"layers at {reconstruction_overlap(scene):.0%} vertical overlap: the predicted view graph split "
        f"({sizes} photos); planned at {RECONSTRUCTION_FALLBACK_OVERLAP:.0%}"
    )
    return dataclasses.replace(_plan_details(denser, progress, workers, [note]), check=check)


def _fallback_scene(scene: Scene) -> Scene | None:
    """``scene`` with the fall-back layer overlap, or None when that would plan the same layers
    (no plan for reconstruction, an overlap set by the caller, or bands whose ring count it keeps)."""
    if not scene.plan.for_reconstruction or scene.layer_overlap is not None:
        return None
    denser = dataclasses.replace(scene, layer_overlap=RECONSTRUCTION_FALLBACK_OVERLAP)
    bands = height_bands(scene)
    if all(band_layers(scene, *b) == band_layers(denser, *b) for b in bands):
        return None
    return denser


def _plan_details(scene: Scene, progress: bool, workers: int | None, extra_notes: list[str]) -> PlanDetails:
    """``plan_details`` at ``scene``'s layer overlap; ``extra_notes`` go to the survey's notes."""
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
    notes: list[str] = [take_note, *extra_notes]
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
    bridging = bridge_jobs(scene, bands) if plan.roof and plan.for_reconstruction else []
    # the band layers and the bridge layers depend on nothing but the scene: planned side by side
    jobs: list[tuple[Layer, float | None]] = [
        (layer, first_layers[band][li - 1].altitude_m if li else None)
        for band in bands
        for li, layer in enumerate(first_layers[band])
    ] + [(layer, None) for _, layer in bridging]

    def one(job: tuple[Layer, float | None]) -> tuple[list[tuple[MissionResult, WallPlan]], list[str], float]:
        return plan_layer(scene, 0, job[0], takeoff, below_alt_m=job[1])

    done = iter(fork_map(one, jobs, workers))
    for band in bands:
        closest = math.inf
        for layer in first_layers[band]:
            got, layer_notes, near = next(done)
            planned += [(layer.altitude_m, i, res, wp) for i, (res, wp) in enumerate(got)]
            notes += [n for n in layer_notes if n not in notes]
            closest = min(closest, near)
            over, over_notes = over_roof(scene, layer, got, takeoff)
            planned += over
            notes += [n for n in over_notes if n not in notes]
            bar.update(1)
        for layer, window in terrain_layers(scene, *band, first_layers[band]):
            got, layer_notes, near = plan_layer(scene, 0, layer, takeoff, ground_window_m=window)
            planned += [(layer.altitude_m, i, res, wp) for i, (res, wp) in enumerate(got)]
            notes += [n for n in layer_notes if n not in notes]
            notes.append(
                f"band {band[0]:.1f}-{band[1]:.1f} m: walls standing on ground {window[0]:.1f}-{window[1]:.1f} m, "
                f"which the layers below cannot fly over, get a terrain layer at {layer.altitude_m:.1f} m "
                f"({len(got)} mission(s))"
            )
            climbed, climb_notes = climb(scene, layer, window, got, takeoff)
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
                got, layer_notes, _ = plan_layer(
                    scene, 0, layer, takeoff, near_only_m=NEAR_WALL_FACTOR * plan.distance_m
                )
                planned += [(layer.altitude_m, i, res, wp) for i, (res, wp) in enumerate(got)]
                notes += [n for n in layer_notes if n not in notes]
                added += len(got)
            notes.append(
                f"band {band[0]:.1f}-{band[1]:.1f} m: walls seen from {closest:.1f} m only (narrow gap) lack views; "
                f"{added} extra gap mission(s) photograph the walls there"
            )
    planned += bridges(bridging, list(done), notes)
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
        roofs, roof_notes = roof_missions(scene, takeoff)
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
    return PlanDetails(survey, walls_out, takeoff, scene)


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
