"""The whole pipeline: safety of every flown leg (property test), coverage bars, determinism, the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scenes import CAMERA, box, l_scene, make_scene, neighbour_scene, setback_scene, tree, u_scene

import planning
from missions.model import ItemKind, MissionKind
from missions.safety import check_flight
from missions.split import split_survey
from planning import plan_details, plan_survey
from planning.evaluate import baseline_photos, evaluate_photos, evaluate_survey
from planning.viewgraph import survey_viewgraph

ROOT = Path(__file__).resolve().parents[2]
# one building per site; the district tile (many buildings) has its own tests in tests/district
SITES = sorted(
    p for p in (ROOT / "examples" / "sites").glob("*/site.yaml") if p.parent.name != "helsinki-district"
)


def test_public_names() -> None:
    assert planning.__all__ == ["plan_details", "plan_survey"]


def _assert_contract(survey) -> None:
    """The Mission docstring's safety contract, checked independently of the planner's own figures."""
    need = survey.plan.min_clearance_m - 1e-6
    for m in survey.missions:
        hazards = shapely.union_all([shapely.Polygon(p.exterior, p.holes) for p in m.building + m.obstacles])
        chains = [
            np.array(m.safe_path + m.safe_path[:1]),
            np.array(m.access_route),
            np.array([[it.x_m, it.y_m] for it in m.items]),
        ]
        for chain in chains:
            if len(chain) >= 2 and not hazards.is_empty:
                assert shapely.distance(shapely.LineString(chain), hazards) >= need, m.id
        ring = shapely.LinearRing(m.safe_path)
        for it in m.items:
            if it.path_s_m is not None:
                on = ring.interpolate(it.path_s_m)
                assert on.distance(shapely.Point(it.x_m, it.y_m)) < 1e-3
        assert m.access_route and np.allclose(
            m.access_route[-1], np.array(ring.interpolate(m.access_s_m).coords[0]), atol=1e-3
        )
        assert all(it.relative_altitude_m <= survey.max_altitude_m for it in m.items)
    fence = shapely.Polygon(survey.geofence)
    for m in survey.missions:
        assert fence.contains(shapely.MultiPoint([[it.x_m, it.y_m] for it in m.items]))


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    w=st.floats(8, 30),
    h=st.floats(8, 25),
    height=st.floats(5, 20),
    trees=st.lists(
        st.tuples(st.floats(0, 1), st.sampled_from([0, 1, 2, 3]), st.floats(-3, 3), st.floats(0.3, 3)),
        max_size=3,
    ),
)
def test_every_flown_leg_keeps_the_clearance(w, h, height, trees) -> None:
    """Random boxes with trees near their offset path: split into flights, check every leg."""
    obstacles = []
    for t, side, off, r in trees:
        d = 8.0 + off
        x, y = [(t * w, -d), (w + d, t * h), (t * w, h + d), (-d, t * h)][side]
        obstacles.append((tree(x, y, r), 0.0, height + 5))
    scene = make_scene([(box(0, 0, w, h), 0.0, height)], obstacles, roof=True)
    survey = plan_survey(scene)
    _assert_contract(survey)
    for flight in split_survey(survey):
        check = check_flight(flight, survey)
        assert check.ok, check.violations[:2]


@pytest.mark.parametrize("scene_fn", [l_scene, u_scene, setback_scene, neighbour_scene])
def test_coverage_and_photo_bars_under_the_independent_check(scene_fn) -> None:
    """The coverage plan (``for_reconstruction: false``): K views of every patch with at most 80 %
    of the evenly spaced ring's photos."""
    scene = scene_fn(for_reconstruction=False)
    survey = plan_survey(scene)
    _assert_contract(survey)
    ours = evaluate_survey(survey, scene)
    base = evaluate_photos(scene, baseline_photos(scene))
    assert ours.fraction(scene.plan.k) >= 0.99
    assert ours.photo_count <= 0.8 * base.photo_count


@pytest.mark.parametrize("scene_fn", [l_scene, u_scene, setback_scene, neighbour_scene])
def test_a_plan_for_reconstruction_keeps_coverage_and_is_one_model(scene_fn) -> None:
    """``for_reconstruction``: the view windows keep 70 % frontal overlap and the chains are joined
    (docs/planning.md), so no longer fewer photos at any price, but never more than the evenly
    spaced ring at the same layers, K-coverage kept, and one model to expect."""
    scene = scene_fn(for_reconstruction=True)
    details = plan_details(scene)
    survey = details.survey
    _assert_contract(survey)
    ours = evaluate_survey(survey, scene)
    base = evaluate_photos(scene, baseline_photos(details.planned))
    assert ours.fraction(scene.plan.k) >= 0.99
    assert ours.photo_count <= base.photo_count
    # one model to expect: at most a stray photo or two apart (one that alone sees a patch deep in
    # a gap), never a group of its own
    components = survey_viewgraph(survey, scene).components
    assert len(components[0]) >= 0.98 * ours.photo_count
    assert all(len(c) < 3 for c in components[1:]), [len(c) for c in components]


def _wall_altitudes(survey) -> list[float]:
    return sorted({round(m.altitude_m, 2) for m in survey.missions if m.kind is MissionKind.WALL})


def test_a_12_m_box_for_reconstruction_flies_two_level_rings_and_holds_together() -> None:
    """Kamppi's case: a 12 m wall under an 8 m frame at 8 m. Half a frame between layers is two level
    rings (a facade grid's 60 % would be three), and the predicted view graph still holds together,
    so the plan keeps them and says nothing of a fall-back."""
    scene = make_scene([(box(0, 0, 30, 20), 0.0, 12.0)], roof=True, for_reconstruction=True)
    details = plan_details(scene)
    levels = [a for a in _wall_altitudes(details.survey) if a < 12.0]  # the bridge ring flies above the roof
    assert len(levels) == 2, levels
    assert not [n for n in details.survey.notes if "vertical overlap" in n]
    graph = survey_viewgraph(details.survey, scene)
    assert len(graph.components[0]) == sum(len(c) for c in graph.components)


def test_where_half_a_frame_between_layers_splits_the_graph_the_layers_are_planned_denser() -> None:
    """The set-back scene's layers half a frame apart share too little for the predicted view graph
    (120 + 46 photos): the plan is made again with denser layers, says so, and holds together."""
    scene = setback_scene(for_reconstruction=True)
    details = plan_details(scene)
    said = [n for n in details.survey.notes if "vertical overlap" in n]
    assert len(said) == 1 and "split" in said[0], details.survey.notes
    assert details.planned is not None and details.planned.layer_overlap is not None
    assert details.planned.layer_overlap > 0.5
    graph = survey_viewgraph(details.survey, scene)
    assert len(graph.components[0]) >= 0.98 * sum(len(c) for c in graph.components)
    # The check's scene built to predict the first plan's graph serves the re-planned survey's report
    # (the same walls and mesh at either overlap), not built a second time: the same graph either way.
    assert details.check is not None
    reused = survey_viewgraph(details.survey, scene, check=details.check)
    assert reused.components == graph.components and reused.edges == graph.edges


def _photos_in_gnss_margin(survey, scene) -> int:
    """Photos nearer than min clearance + GNSS error to the building or an obstacle (2-D, the
    footprints as the scene declares them)."""
    footprints = [*(lv.footprint for lv in scene.levels), *(o.footprint for o in scene.obstacles)]
    hazards = shapely.union_all(footprints)
    xy = np.array([(i.x_m, i.y_m) for m in survey.missions for i in m.items if i.kind == "photo"])
    gap = shapely.distance(shapely.points(xy), hazards)
    return int((gap < scene.plan.min_clearance_m + scene.plan.gps_error_m).sum())


def test_a_plan_for_reconstruction_adds_no_photo_in_a_narrow_gap() -> None:
    """The photos added for matching (view windows, joins) stand min clearance + GNSS error clear:
    in the neighbour's 7 m gap there is room for min clearance only, and a drift pushes a photo
    taken there towards a wall. So the plan for reconstruction has no more photos in that margin
    than the coverage plan, whose K views of the gap's walls it keeps."""
    coverage, scene = neighbour_scene(for_reconstruction=False), neighbour_scene(for_reconstruction=True)
    survey, plain = plan_survey(scene), plan_survey(coverage)
    assert len(survey.photo_ids) > len(plain.photo_ids)  # it did add photos
    assert _photos_in_gnss_margin(survey, scene) <= _photos_in_gnss_margin(plain, coverage)
    assert evaluate_survey(survey, scene).fraction(scene.plan.k) >= 0.99


def test_paper_visibility_model_is_lenient_and_worse_in_3d() -> None:
    scene = l_scene(visibility_model="paper")
    survey = plan_survey(scene)
    strict = plan_survey(l_scene())
    assert len(survey.photo_ids) < len(strict.photo_ids)
    assert evaluate_survey(survey, scene).fraction(3) < evaluate_survey(strict, l_scene()).fraction(3)


def _without_timings(survey) -> dict:
    data = survey.model_dump(mode="json")
    for m in data["missions"]:
        m["stats"].pop("solve_time_s")
        m["stats"].pop("stage_times_s")
    return data


def test_same_scene_same_plan() -> None:
    a = _without_timings(plan_survey(u_scene(roof=True)))
    b = _without_timings(plan_survey(u_scene(roof=True)))
    assert a == b
    ga1 = _without_timings(plan_survey(l_scene(solver="ga", photos_per_mission=12, seed=5)))
    ga2 = _without_timings(plan_survey(l_scene(solver="ga", photos_per_mission=12, seed=5)))
    assert ga1 == ga2


def test_roof_lawnmower_is_nadir_and_heads_along_the_lines() -> None:
    scene = make_scene([(box(0, 0, 40, 16), 0, 10)], roof=True)
    survey = plan_survey(scene)
    roof = survey.mission("roof")
    assert roof.kind is MissionKind.ROOF
    assert roof.altitude_m == pytest.approx(10 + scene.plan.roof_height_above_m)
    photos = roof.photos
    assert all(p.gimbal_pitch_deg == -90 for p in photos)
    assert {round(p.heading_deg) % 180 for p in photos} == {90}  # lines along the long (east-west) axis
    xs = np.array([p.x_m for p in photos])
    ys = np.array([p.y_m for p in photos])
    assert xs.min() <= 0.5 and xs.max() >= 39.5 and ys.min() < 8 < ys.max()


def test_the_default_roof_grid_flies_the_usual_mapping_overlaps() -> None:
    """75 % along a line and 60 % between lines (Pix4D's general case, and the uniform survey's):
    at 80 / 70 % the set-back's two roofs took 39 photos where 26 reconstruct as completely
    (docs/reconstruction-benchmark.md). Overlaps measured from the photo positions and the
    camera's fields of view, not from the planner's spacing."""
    scene = make_scene([(box(0, 0, 40, 30), 0, 10)], roof=True)
    roof = plan_survey(scene).mission("roof")
    h = roof.altitude_m - 10.0
    along = 2 * h * np.tan(np.radians(CAMERA.vfov_deg) / 2)  # the image's short side runs along the line
    across = 2 * h * np.tan(np.radians(CAMERA.hfov_deg) / 2)
    xy = np.array([[p.x_m, p.y_m] for p in roof.photos])
    line_y = np.round(xy[:, 1], 3)
    lines = sorted(set(line_y.tolist()))
    assert len(lines) >= 2
    steps = [np.diff(np.sort(xy[line_y == y, 0])) for y in lines]
    front = 1 - max(float(s.max()) for s in steps) / along
    side = 1 - float(np.diff(lines).max()) / across
    assert 0.745 <= front < 0.8  # half a point for the centimetre the poses are rounded to
    assert 0.595 <= side < 0.7


def _roof_frames(roof, top_m: float) -> list[shapely.Polygon]:
    """Each nadir photo's frame on the roof plane, from its position, heading and the camera's
    fields of view (the image's short side along the heading)."""
    h = roof.altitude_m - top_m
    half_along = h * np.tan(np.radians(CAMERA.vfov_deg) / 2)
    half_across = h * np.tan(np.radians(CAMERA.hfov_deg) / 2)
    frames = []
    for p in roof.photos:
        t = np.radians(90.0 - p.heading_deg)  # compass heading to the math angle of the line
        u, v = np.array([np.cos(t), np.sin(t)]), np.array([-np.sin(t), np.cos(t)])
        c = np.array([p.x_m, p.y_m])
        corners = [c + a * half_along * u + b * half_across * v for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        frames.append(shapely.Polygon(corners))
    return frames


@pytest.mark.parametrize(("length_m", "width_m", "one_line"), [(20.0, 12.0, True), (40.0, 30.0, False)])
def test_a_roof_narrower_than_a_frame_is_one_line_and_every_roof_is_framed_k_times(
    length_m: float, width_m: float, one_line: bool
) -> None:
    """A roof narrower than one frame is one line: the rule before gave the 20 x 12 m box two (14
    photos), each framing all of the roof K times over on its own. Across the lines, every roof
    point stays in K frames 2 m inside their edges (position error), on a wide roof too. (Along a
    line the end photos stand over the roof's ends, a rule this test leaves alone: it keeps 4 m
    off them.)"""
    scene = make_scene([(box(0, 0, length_m, width_m), 0, 9)], roof=True)
    roof = plan_survey(scene).mission("roof")
    inner = [f.buffer(-2.0) for f in _roof_frames(roof, 9.0)]
    xs, ys = np.meshgrid(np.linspace(4.0, length_m - 4.0, 33), np.linspace(0.0, width_m, 31))
    points = shapely.points(xs.ravel(), ys.ravel())
    seen = sum(shapely.contains(f, points).astype(int) for f in inner)
    assert seen.min() >= scene.plan.k
    lines = sorted(set(np.round([p.y_m for p in roof.photos], 2).tolist()))
    if one_line:
        assert len(lines) == 1, lines
    else:  # a block: each line has a neighbour to tie to
        assert len(lines) >= 2


def test_the_outermost_line_flies_its_roof_out_to_the_edge() -> None:
    """One line over a 10 x 12 m roof with a 1.2 m ledge along its foot running 5 m further: the
    line flies as far as the roof reaches anywhere across it, not only within half a spacing of
    it, so that the ledge's end is in K frames too."""
    shape = shapely.Polygon([(0, 0), (15, 0), (15, 1.2), (10, 1.2), (10, 12), (0, 12)])
    scene = make_scene([(shape, 0, 9)], roof=True)
    roof = plan_survey(scene).mission("roof")
    assert len({round(p.y_m, 2) for p in roof.photos}) == 1
    frames = _roof_frames(roof, 9.0)
    ledge_end = shapely.points([(14.9, 0.1), (14.9, 1.1)])
    seen = sum(shapely.contains(f, ledge_end).astype(int) for f in frames)
    assert seen.min() >= scene.plan.k, seen


def test_takeoff_is_outside_the_offset_paths_and_clear() -> None:
    details = plan_details(l_scene(roof=True))
    take = shapely.Point(details.takeoff_xy)
    for m in details.survey.missions:
        if m.kind is MissionKind.WALL:
            assert not shapely.Polygon(m.safe_path).contains(take)
        for p in m.obstacles + m.building:
            assert take.distance(shapely.Polygon(p.exterior)) >= 2.0 + 2.0


def test_transits_inserted_where_a_leg_cuts_an_obstacle() -> None:
    # few photos per layer (fixed N), so that legs are long enough to cut the neighbour's corner:
    # the default solver's view windows keep consecutive photos too close for any leg to cut it
    survey = plan_survey(neighbour_scene(solver="greedy", photos_per_mission=8))
    assert any(it.kind is ItemKind.TRANSIT for m in survey.missions for it in m.items)


@pytest.mark.parametrize("site", SITES, ids=[p.parent.name for p in SITES])
def test_archcapture_plan_on_each_example_site(site: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    run = subprocess.run(
        [sys.executable, "-m", "archcapture", "plan", str(site), "-o", str(out), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert run.returncode == 0, run.stderr
    survey = json.loads((out / "survey.json").read_text())
    assert survey["missions"]
    plans = sorted(p.name for p in (out / "plans").iterdir())
    assert plans and all(p.startswith("flight-") for p in plans)
    report = (out / "report.md").read_text()
    assert "Independent 3-D check" in report and (out / "overview.png").stat().st_size > 1000
    notes = [line for line in report.splitlines() if line.startswith("- ")]
    assert not [n for n in notes if any(n.startswith(f"- {m['id']}: {m['id']}") for m in survey["missions"])]


def test_bad_command_line_values_exit_2(tmp_path: Path) -> None:
    if not SITES:
        pytest.skip("no example site")
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "archcapture",
            "plan",
            str(SITES[0]),
            "-o",
            str(tmp_path),
            "--k",
            "0",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert run.returncode == 2
    assert "--k" in run.stderr and "Traceback" not in run.stderr


def test_building_mesh_and_open_site_mesh() -> None:
    """Only a building mesh, and a site mesh with a ground plane, an open-walled neighbour and a tree."""
    import dataclasses

    import trimesh

    l_shape = shapely.union_all([box(0, 0, 30, 10), box(0, 0, 10, 25)])
    building = trimesh.creation.extrude_polygon(l_shape, 12.0)
    ground = trimesh.Trimesh(
        vertices=[[-60, -60, 0], [90, -60, 0], [90, 90, 0], [-60, 90, 0]], faces=[[0, 1, 2], [0, 2, 3]]
    )
    neighbour = trimesh.creation.box(extents=(10, 20, 18))
    neighbour.apply_translation([45, 5, 9])
    neighbour = neighbour.submesh([np.flatnonzero(~(neighbour.face_normals[:, 0] < -0.9))], append=True)
    trunk = trimesh.creation.cylinder(radius=1.5, height=9)
    trunk.apply_translation([20, -8, 4.5])
    site = trimesh.util.concatenate([ground, neighbour, trunk, building])
    scene = dataclasses.replace(
        make_scene([], roof=True), building_mesh=building, site_mesh=site, site_model=None
    )
    survey = plan_survey(scene)
    _assert_contract(survey)
    # the neighbour's missing wall needs no closing: the mesh is rasterised, not sliced
    assert any(s.label == "mesh" for s in scene.site_model.solids)
    walls = [m for m in survey.missions if m.kind is MissionKind.WALL]
    assert walls and all(m.obstacles for m in walls)  # the tree and the neighbour were found in the mesh
    assert evaluate_survey(survey, scene).fraction(3) >= 0.99
    for flight in split_survey(survey):
        assert check_flight(flight, survey).ok


def test_closed_courtyard_is_entered_over_the_roof_and_flown_safely() -> None:
    # a 40 x 36 m block, 9 m tall, round a 24 x 22 m courtyard: the 8 m offset loop fits inside,
    # no route at the mission altitude reaches it, so the flight goes over the roof at 9 + 2 + 2 m
    block = box(0, 0, 40, 36).difference(box(8, 7, 32, 29))
    scene = make_scene([(block, 0.0, 9.0)], [(tree(-9, 18), 0.0, 8.0)], name="block")
    survey = plan_survey(scene)
    inner = [m for m in survey.missions if m.access_altitude_m is not None]
    assert inner, survey.notes
    court = shapely.Polygon([(8, 7), (32, 7), (32, 29), (8, 29)])
    for m in inner:
        assert m.access_altitude_m == pytest.approx(13.0)
        assert all(court.contains(shapely.Point(i.x_m, i.y_m)) for i in m.items)
        assert court.contains(shapely.Point(m.access_route[-1]))
        assert m.photos
    assert any("courtyard 1: entered over the roof at 13.0 m" in n for n in survey.notes)
    flights = split_survey(survey)
    flown = {mid for f in flights for mid in f.mission_ids}
    assert {m.id for m in inner} <= flown
    for f in flights:
        result = check_flight(f, survey)
        assert result.ok, result.violations
        highs = [i.z_m for i in f.items if set(f.mission_ids) & {m.id for m in inner}]
        assert not highs or max(highs) <= 13.0 + 1e-6


def test_courtyard_too_narrow_for_the_offset_is_photographed_from_inside_and_every_flight_is_safe() -> None:
    # 12 x 8 m courtyard, distance 7 m: the paper's offset path cannot fit; it used to be skipped
    ring = box(-14, -12, 14, 12).difference(box(-6, -4, 6, 4))
    scene = make_scene([(ring, 0.0, 12.0)], distance_m=7.0, min_clearance_m=2.0, gps_error_m=1.0)
    survey = plan_survey(scene)
    check = evaluate_survey(survey, scene)
    assert check.centres is not None
    inside = shapely.contains_xy(box(-6.5, -4.5, 6.5, 4.5), check.centres[:, 0], check.centres[:, 1])
    assert inside.sum() >= 100  # the courtyard's walls are observable from the space inside it
    seen = check.areas[inside & (check.views >= scene.plan.k)].sum() / check.areas[inside].sum()
    assert seen >= 0.9
    for flight in split_survey(survey):
        assert check_flight(flight, survey).ok


def test_courtyard_filled_by_a_tree_is_photographed_from_over_the_roof_and_every_flight_is_safe() -> None:
    # no camera stands in the 12 x 8 m courtyard beside the 10 m crown at any wall layer; a pilot
    # looks down into it from above the roof (the 3-D check counts the crown as an occluder)
    ring = box(-14, -12, 14, 12).difference(box(-6, -4, 6, 4))
    crown = shapely.Point(0.5, 0.0).buffer(2.5)
    scene = make_scene(
        [(ring, 0.0, 12.0)], [(crown, 0.0, 10.0)], distance_m=7.0, min_clearance_m=2.0, gps_error_m=1.0
    )
    survey = plan_survey(scene)
    above = [m for m in survey.missions if m.kind is MissionKind.WALL and m.altitude_m > 12.0]
    assert above and all(m.altitude_m >= 12.0 + scene.plan.min_clearance_m for m in above)
    check = evaluate_survey(survey, scene)
    assert check.centres is not None
    inside = shapely.contains_xy(box(-6.5, -4.5, 6.5, 4.5), check.centres[:, 0], check.centres[:, 1])
    seen = check.areas[inside & (check.views >= scene.plan.k)].sum() / check.areas[inside].sum()
    assert seen >= 0.85
    for flight in split_survey(survey):
        assert check_flight(flight, survey).ok
