"""Planning for reconstruction: view windows between neighbouring photos, bridge layers, the view graph."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import shapely
from scenes import box, make_scene, tree

from missions.model import ItemKind, Mission, MissionKind, Survey
from planning import plan_details
from planning.altitudes import BRIDGE_ROWS_M, band_layers
from planning.geometry import closed_arclength
from planning.overlap import WINDOW_HEADING_DEG, window_spacing_m
from planning.scene import load_scene
from planning.viewgraph import survey_viewgraph

ROOT = Path(__file__).resolve().parents[2]
BOX_SITE = ROOT / "examples" / "sites" / "synthetic-box" / "site.yaml"


def _pitch(m: Mission) -> float:
    """A mission's gimbal pitch (its photos share one)."""
    return next(it.gimbal_pitch_deg for it in m.items if it.kind is ItemKind.PHOTO)


def _box_with_roof() -> object:
    return make_scene([(box(0, 0, 24, 14), 0.0, 9.0)], [(tree(-6, 7), 0.0, 6.0)], name="box-roof", roof=True, for_reconstruction=True)


def test_consecutive_photos_of_a_layer_are_at_most_one_view_window_apart() -> None:
    """Along every level wall layer's path, no two consecutive photos are farther apart (arc length)
    than the spacing that keeps the required overlap, plus one candidate step. K-coverage alone
    put them ~11 m apart on such a box."""
    scene = _box_with_roof()
    details = plan_details(scene)  # type: ignore[arg-type]
    spacing = window_spacing_m(scene.camera, scene.plan.distance_m)  # type: ignore[attr-defined]
    checked = 0
    for mid, wp in details.walls.items():
        if wp.layer.gimbal_pitch_deg < -30.0:  # the bridge ring: its own, wider spacing
            continue
        s = np.sort([it.s_m for it in wp.legs.items if it.photo])
        total = float(closed_arclength(wp.safe.points)[-1])
        gaps = np.diff(np.concatenate([s, [s[0] + total]]))
        assert gaps.max() <= spacing + 2.0 * scene.plan.path_sampling_m + 1e-6, (mid, gaps.max(), spacing)  # type: ignore[attr-defined]
        checked += 1
    assert checked >= 1  # a 9 m box under a bridge ring has one level wall layer


def test_every_wall_of_a_ring_gets_square_on_photos_one_window_apart() -> None:
    """The view windows ask for a photo facing the wall square on (within the window's heading fan)
    every window spacing, along *every* wall of the footprint, the one from its last corner back to
    its first included. Judged from the footprint polygon itself: the direction from each photo to
    the nearest point of the building's outline. (The windows once took their directions from the
    footprint ring without its closing wall; along it the photos faced a corner, 30 deg off, 8 m
    apart, and on the set-back building 5 of them made a model of their own.)"""
    scene = _box_with_roof()
    details = plan_details(scene)  # type: ignore[arg-type]
    outline = shapely.union_all([lv.footprint for lv in scene.levels]).boundary  # type: ignore[attr-defined]
    spacing = window_spacing_m(scene.camera, scene.plan.distance_m)  # type: ignore[attr-defined]
    checked = 0
    for mid, wp in details.walls.items():
        if wp.layer.gimbal_pitch_deg < -30.0:  # the bridge ring: its own, wider spacing
            continue
        photos = [it for it in wp.legs.items if it.photo]
        xy = np.array([it.xy for it in photos])
        near = shapely.get_coordinates(shapely.shortest_line(shapely.points(xy), outline))[1::2]
        normal = np.arctan2(near[:, 1] - xy[:, 1], near[:, 0] - xy[:, 0])
        off = np.degrees(np.abs(np.angle(np.exp(1j * (np.array([it.heading for it in photos]) - normal)))))
        square = np.sort([it.s_m for it, o in zip(photos, off) if o <= WINDOW_HEADING_DEG + 1.0])
        total = float(closed_arclength(wp.safe.points)[-1])
        gaps = np.diff(np.concatenate([square, [square[0] + total]]))
        assert gaps.max() <= spacing + 2.0 * scene.plan.path_sampling_m + 1e-6, (mid, gaps.max(), spacing)  # type: ignore[attr-defined]
        checked += 1
    assert checked >= 1  # a 9 m box under a bridge ring has one level wall layer


def test_a_bridge_layer_looks_down_over_the_roof_edge() -> None:
    scene = _box_with_roof()
    survey = plan_details(scene).survey  # type: ignore[arg-type]
    bridges = [m for m in survey.missions if m.kind is MissionKind.WALL and _pitch(m) <= -40.0]
    assert bridges, [_pitch(m) for m in survey.missions]
    assert all(m.altitude_m > 9.0 + scene.plan.min_clearance_m for m in bridges)  # type: ignore[attr-defined]


def test_a_bridge_ring_takes_the_top_rows_so_a_9_m_wall_gets_one_level_ring() -> None:
    """The bridge ring answers for the top ``BRIDGE_ROWS_M`` of its band, so the level layers are
    placed for the wall below them: one ring on a 9 m box at d = 8 (8 m frames), where planned as
    if no bridge ring flew they came out two rings 2.6 m apart. The one ring still frames the wall
    up to the roof edge (gimbal level), since the bridge sees those rows only at 45 deg."""
    with_bridge = band_layers(_box_with_roof(), 0.0, 9.0)  # type: ignore[arg-type]
    without = band_layers(make_scene([(box(0, 0, 24, 14), 0.0, 9.0)], roof=False, for_reconstruction=True), 0.0, 9.0)
    assert len(without) == 2
    assert len(with_bridge) == 1
    (ring,) = with_bridge
    assert ring.resp_hi_m <= 9.0 - BRIDGE_ROWS_M + 1e-9
    tan_v = math.tan(math.radians(make_scene([], roof=False).camera.vfov_deg) / 2.0)
    frame_top = ring.altitude_m + 8.0 * math.tan(math.atan(tan_v) + math.radians(ring.gimbal_pitch_deg))
    assert frame_top >= 9.0 - 1.0, (ring.altitude_m, ring.gimbal_pitch_deg, frame_top)


def test_the_view_graph_joins_roof_and_walls_and_a_plan_without_bridges_splits() -> None:
    """One component with the bridge ring; the same survey without it falls into walls and roof
    (the failure the reconstruction check measured), which the graph must show."""
    plain = load_scene(BOX_SITE)
    scene = plain.with_plan(for_reconstruction=True)
    survey = plan_details(scene).survey
    graph = survey_viewgraph(survey, scene)
    assert len(graph.components) == 1
    assert len(graph.components[0]) == len(survey.photo_ids)
    assert not graph.bridges and not graph.articulation
    without = survey.model_copy(
        update={"missions": [m for m in survey.missions if m.kind is MissionKind.ROOF or _pitch(m) > -40.0]}
    )
    split = survey_viewgraph(without, scene)
    assert len(split.components) >= 2
    roof_nodes = {i for i, m in enumerate(split.missions) if m.startswith("roof")}
    assert any(set(c) == roof_nodes for c in split.components)


def test_photos_far_apart_on_one_wall_are_separate_models() -> None:
    """Two neighbouring photos of a layer and one half the loop away: the far one shares no surface
    with them, so the graph has two components; every edge weight is a share in (0, 1]."""
    scene = make_scene([(box(0, 0, 20, 12), 0.0, 9.0)], name="three", roof=False)
    survey = plan_details(scene).survey
    wall = survey.missions[0]
    photos = [it for it in wall.items if it.kind is ItemKind.PHOTO]
    lone = wall.model_copy(update={"items": [photos[0], photos[1], photos[len(photos) // 2]]})
    graph = survey_viewgraph(survey.model_copy(update={"missions": [lone]}), scene)
    assert len(graph.ids) == 3
    assert sorted(len(c) for c in graph.components) == [1, 2]
    assert [(a, b) for a, b, _ in graph.edges] == [(0, 1)]
    assert graph.bridges == ((0, 1),)  # the one pair joining its model: its loss splits it
    for _, _, w in graph.edges:
        assert 0.0 < w <= 1.0


def test_plan_writes_viewgraph_json(tmp_path: Path) -> None:
    out = tmp_path / "out"
    run = subprocess.run(
        [sys.executable, "-m", "archcapture", "plan", str(BOX_SITE), "-o", str(out), "--no-progress", "--report", "fast"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert run.returncode == 0, run.stderr
    data = json.loads((out / "viewgraph.json").read_text())
    survey = Survey.model_validate_json((out / "survey.json").read_text())
    assert len(data["nodes"]) == len(survey.photo_ids)
    ids = {n["id"] for n in data["nodes"]}
    assert len(ids) == len(data["nodes"])
    for n in data["nodes"]:
        assert n["id"].startswith(n["mission"] + "/") and len(n["position"]) == 3
    for e in data["edges"]:
        assert 0 <= e["a"] < len(data["nodes"]) and 0 <= e["b"] < len(data["nodes"]) and math.isfinite(e["weight"])
    assert sorted(i for c in data["components"] for i in c) == list(range(len(data["nodes"])))
    assert data["bridges"] == [] or all(len(b) == 2 for b in data["bridges"])
    assert isinstance(data["articulation"], list)
    assert "Predicted view graph" in (out / "report.md").read_text()


def test_the_coverage_plan_of_the_box_is_predicted_to_split() -> None:
    """The coverage plan (``for_reconstruction: false``, K-coverage alone) splits into walls and
    roof: the two models the reconstruction benchmark measured (33 + 16 photos), which the graph
    must predict."""
    scene = load_scene(BOX_SITE).with_plan(for_reconstruction=False)
    graph = survey_viewgraph(plan_details(scene).survey, scene)
    assert len(graph.components) >= 2


def test_plan_is_for_reconstruction_by_default_and_coverage_on_request(tmp_path: Path) -> None:
    """``archcapture plan`` of the box: by default one predicted model; ``--coverage`` the fewest
    photos for K views, which the view graph predicts to split, and whose report says it was not
    planned for one model."""
    graphs = {}
    for name, extra in (("default", []), ("coverage", ["--coverage"])):
        out = tmp_path / name
        command = ["plan", str(BOX_SITE), "-o", str(out), "--report", "fast", *extra]
        run = subprocess.run(
            [sys.executable, "-m", "archcapture", *command],
            capture_output=True,
            text=True,
            timeout=300,
            cwd=ROOT,
        )
        assert run.returncode == 0, run.stderr
        graphs[name] = json.loads((out / "viewgraph.json").read_text())
        said = "This is the coverage plan" in (out / "report.md").read_text()
        assert said is (name == "coverage")
        survey = json.loads((out / "survey.json").read_text())
        assert survey["plan"]["for_reconstruction"] is (name == "default")
    assert len(graphs["default"]["components"]) == 1
    assert len(graphs["coverage"]["components"]) >= 2
    assert len(graphs["coverage"]["nodes"]) < len(graphs["default"]["nodes"])


def test_a_survey_of_no_photo_has_a_graph_that_holds_together() -> None:
    """The fall-back's test on a graph with no photo: nothing to split, no error (it indexed the
    largest group, which a graph of no photo does not have)."""
    scene = _box_with_roof()
    survey = plan_details(scene).survey.model_copy(update={"missions": []})
    graph = survey_viewgraph(survey, scene)
    assert graph.components == () and graph.holds_together()
