"""Photos the predicted view graph leaves alone (issue 18): the roof lines leave out the photos over
open ground between roof parts, and the report names every photo that is still a model of its own
and says why."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import shapely
from scenes import box, make_scene, neighbour_scene

from missions.model import ItemKind, MissionKind, Survey
from planning import plan_details
from planning.evaluate import check_scene, roof_patches_3d, sightings
from planning.scene import load_scene
from planning.viewgraph import MIN_SHARED_SAMPLES, _photos, _ranges, summary_lines, survey_viewgraph


def _two_wings() -> object:
    """Two 20 x 12 m wings of one 8 m building, 50 m of open ground between them: the roof
    lawnmower's lines run along both."""
    wings = shapely.union_all([box(0, 0, 20, 12), box(70, 0, 90, 12)])
    return make_scene([(wings, 0.0, 8.0)], name="wings", roof=True, for_reconstruction=True)


def _sees(survey: Survey, scene: object) -> list[int]:
    """Surface samples (walls and roofs) each photo sees, by ``planning.evaluate``'s own test."""
    check = check_scene(scene)  # type: ignore[arg-type]
    photos, _, _, roof = _photos(survey)
    rc, rn, _ = roof_patches_3d(scene)  # type: ignore[arg-type]
    centres = np.vstack([check.centres, rc])
    normals = np.vstack([check.normals, rn])
    ranges = _ranges(scene, photos, roof, rc[:, 2])  # type: ignore[arg-type]
    cam, _ = sightings(scene, photos, check.mesh, centres, normals, ranges)  # type: ignore[arg-type]
    return list(np.bincount(cam, minlength=len(photos)))


def test_no_roof_photo_over_the_open_ground_between_two_wings() -> None:
    """Every roof photo sees some roof or wall; the lines crossing the 50 m between the wings took
    20 photos there that saw nothing, each a model of its own."""
    scene = _two_wings()
    survey = plan_details(scene).survey  # type: ignore[arg-type]
    seen = _sees(survey, scene)
    _, _, _, roof = _photos(survey)
    blind = [i for i, (n, r) in enumerate(zip(seen, roof, strict=True)) if r and n == 0]
    assert not blind, blind
    graph = survey_viewgraph(survey, scene)  # type: ignore[arg-type]
    assert not graph.alone, [graph.ids[a.index] for a in graph.alone]
    assert sum(roof) > 0 and any(m.kind is MissionKind.ROOF for m in survey.missions)


def test_the_report_names_a_lone_photo_in_a_narrow_gap_and_why() -> None:
    """A photo of the neighbour scene's 7 m gap kept alone: the report names it and gives its gap
    (measured here from the neighbour's footprint) against min clearance + GNSS error."""
    scene = neighbour_scene(for_reconstruction=True)
    survey = plan_details(scene).survey
    wall = survey.missions[0]
    neighbour = box(22, -10, 40, 25)
    photos = [it for it in wall.items if it.kind is ItemKind.PHOTO]
    gaps = [shapely.Point(it.x_m, it.y_m).distance(neighbour) for it in photos]
    room = scene.plan.min_clearance_m + scene.plan.gps_error_m
    pick = min(range(len(photos)), key=lambda i: gaps[i])
    assert gaps[pick] < room
    lone = wall.model_copy(update={"items": [photos[pick]]})
    graph = survey_viewgraph(survey.model_copy(update={"missions": [lone]}), scene)
    text = "\n".join(summary_lines(graph))
    line = next(ln for ln in text.splitlines() if ln.strip().startswith(f"- {wall.id}/0 "))
    assert f"in a {gaps[pick]:.1f} m gap" in line, line
    assert f"keep {room:.1f} m" in line, line
    assert "photos predicted to register with no other (a model of one photo each): 1" in text


def test_the_report_names_every_lone_photo_of_den_haag_with_what_it_sees() -> None:
    """Den Haag's terraced house: the bridge ring's photos over the attached neighbours see a
    sliver of the small roof. Every one-photo component is named, and the count of samples the
    line gives is the one ``planning.evaluate`` finds for that photo."""
    site = Path(__file__).resolve().parents[2] / "examples" / "sites" / "denhaag-3dbag-row" / "site.yaml"
    scene = load_scene(site)
    survey = plan_details(scene).survey
    graph = survey_viewgraph(survey, scene)
    singles = sorted(c[0] for c in graph.components if len(c) == 1)
    assert singles, "Den Haag's plan was measured with one-photo components"
    text = "\n".join(summary_lines(graph))
    seen = _sees(survey, scene)
    named: set[int] = set()
    slivers = 0
    for ln in text.splitlines():
        m = re.match(r"\s+- (\S+)/(\d+)(?:–(\d+))? ", ln)
        if not m:
            continue
        first = graph.ids.index(f"{m[1]}/{m[2]}")
        last = graph.ids.index(f"{m[1]}/{m[3]}") if m[3] else first
        run = range(first, last + 1)
        named |= set(run)
        said = re.search(r"sees only (\d+)(?:–(\d+))? surface samples", ln)
        if said:
            lo, hi = int(said[1]), int(said[2] or said[1])
            assert (lo, hi) == (min(seen[i] for i in run), max(seen[i] for i in run)), ln
            assert hi < MIN_SHARED_SAMPLES
            slivers += 1
    assert named == set(singles), (named, singles)
    assert slivers >= 1  # the bridge ring over the neighbours' roofs
