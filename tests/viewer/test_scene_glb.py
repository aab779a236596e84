"""scene.glb as ``archcapture plan`` writes it, read back with trimesh and checked against survey.json."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh
from viewer_fixtures import BOX, run_cli

from missions.io import load_survey
from missions.split import split_survey


def _colours(mesh: trimesh.Trimesh) -> np.ndarray:
    """The COLOR_0 bytes of a mesh as trimesh reads them back (under a material: a vertex attribute)."""
    visual = mesh.visual
    return np.asarray(visual.vertex_attributes["color"] if visual.kind != "vertex" else visual.vertex_colors)


def _children(scene: trimesh.Scene, group: str) -> list[str]:
    return sorted(scene.graph.transforms.children.get(group, []))


GLTF_TO_ENU = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])


def _segments(scene: trimesh.Scene, node: str) -> np.ndarray:
    """The node's line segments (N, 2, 3) in the survey's local ENU frame."""
    world, geom_name = scene.graph[node]
    path = scene.geometry[geom_name]
    pts = trimesh.transform_points(path.vertices, GLTF_TO_ENU @ world)
    return np.array([pts[e.points] for e in path.entities])


def test_scene_loads_back_with_one_node_per_photo_flight_and_solid(planned: Path) -> None:
    survey = load_survey(planned / "survey.json")
    scene = trimesh.load(planned / "scene.glb", force="scene")
    import yaml

    site = yaml.safe_load(BOX.read_text())
    buildings = json.loads((BOX.parent / site["building"]).read_text())["features"]
    obstacles = json.loads((BOX.parent / site["obstacles"]).read_text())["features"]

    frusta = _children(scene, "frusta")
    assert len(frusta) == len(survey.photo_ids) > 0
    assert {f"photo-{pid}" for pid in survey.photo_ids} == set(frusta)
    flights = split_survey(survey)
    assert len(flights) == len(list((planned / "plans").glob("*.plan")))
    flight_nodes = _children(scene, "flights")
    assert {n for n in flight_nodes if not n.endswith("-transit")} == {
        f"flight-{f.index:02d}" for f in flights
    }
    assert len(_children(scene, "building")) == len(buildings)
    assert len(_children(scene, "obstacles")) == len(obstacles)
    assert _children(scene, "levels") == sorted(f"level-{m.id}" for m in survey.missions)
    assert _children(scene, "coverage") == ["coverage-roof", "coverage-walls"]
    assert _children(scene, "takeoff") == ["takeoff-point"]
    meta = scene.metadata["archcapture"]
    assert meta["photos"] == len(survey.photo_ids) and meta["flights"] == len(flights)


def test_frusta_stand_at_the_photo_and_look_along_heading_and_pitch(planned: Path) -> None:
    survey = load_survey(planned / "survey.json")
    scene = trimesh.load(planned / "scene.glb", force="scene")
    for mission in survey.missions:
        for item in mission.photos:
            world, geom = scene.graph[f"photo-{item.id}"]
            mesh = scene.geometry[geom].copy()
            mesh.apply_transform(GLTF_TO_ENU @ world)
            apex, base = mesh.vertices[0], mesh.vertices[1:5].mean(axis=0)
            assert np.allclose(apex, [item.x_m, item.y_m, item.z_m], atol=1e-3)
            look = (base - apex) / np.linalg.norm(base - apex)
            heading = math.degrees(math.atan2(look[0], look[1])) % 360
            pitch = math.degrees(math.asin(look[2]))
            assert abs(pitch - item.gimbal_pitch_deg) < 0.1
            if item.gimbal_pitch_deg > -89.0:
                assert abs((heading - item.heading_deg + 180) % 360 - 180) < 0.1


def test_transit_legs_are_dashed_and_survey_legs_join_the_photos(planned: Path) -> None:
    survey = load_survey(planned / "survey.json")
    scene = trimesh.load(planned / "scene.glb", force="scene")
    photo_xyz = {
        (round(it.x_m, 2), round(it.y_m, 2), round(it.z_m, 2)) for m in survey.missions for it in m.photos
    }
    for flight in split_survey(survey):
        solid = _segments(scene, f"flight-{flight.index:02d}")
        ends = {tuple(np.round(p, 2)) for p in solid.reshape(-1, 3)}
        assert ends <= photo_xyz
        dashes = _segments(scene, f"flight-{flight.index:02d}-transit")
        gaps = np.linalg.norm(dashes[1:, 0] - dashes[:-1, 1], axis=1)
        assert (gaps > 0.1).sum() >= len(dashes) // 2  # dashes, not a continuous line


@pytest.mark.parametrize("surface", ["walls", "roof"])
def test_coverage_patches_sit_on_their_surface_and_are_coloured_by_count(planned: Path, surface: str) -> None:
    """Patch by patch against the planner's independent 3-D check (walls, or roof), recomputed here."""
    from scipy.spatial import cKDTree

    from planning.evaluate import evaluate_roof, evaluate_survey
    from planning.scene import load_scene

    survey = load_survey(planned / "survey.json")
    check = (evaluate_survey if surface == "walls" else evaluate_roof)(survey, load_scene(BOX))
    assert check.patch_count > 0
    scene = trimesh.load(planned / "scene.glb", force="scene")
    world, geom = scene.graph[f"coverage-{surface}"]
    mesh = scene.geometry[geom]
    centres = trimesh.transform_points(mesh.vertices, GLTF_TO_ENU @ world).reshape(-1, 4, 3).mean(axis=1)
    assert len(centres) == check.patch_count
    dist, index = cKDTree(check.centres).query(centres)
    assert float(dist.max()) < 0.2, "a coverage patch floats away from its wall patch"
    assert len(set(index.tolist())) == len(index)
    colours = [tuple(c) for c in _colours(mesh).reshape(-1, 4, 4)[:, 0, :3]]
    views = check.views[index]
    k = survey.plan.k
    full = {c for c, v in zip(colours, views, strict=True) if v >= k}
    short = {c for c, v in zip(colours, views, strict=True) if v < k}
    assert len(full) == 1 and not (full & short)
    r, g, _ = next(iter(full))
    assert g > r, "fully covered patches are drawn green"
    for c, v in zip(colours, views, strict=True):
        if v == 0:
            assert c[0] > c[1], "unseen patches are drawn red"


def _run_folder(planned: Path, run: Path) -> list[object]:
    """A run folder as the executor leaves it (survey.json, geotags.csv): photos taken 0..3 m off."""
    from executor.geotags import write_csv
    from missions.geotag import Geotag

    survey = load_survey(planned / "survey.json")
    run.mkdir(parents=True)
    (run / "survey.json").write_text((planned / "survey.json").read_text())
    flights = split_survey(survey)
    items = {it.id: (m.id, it) for m in survey.missions for it in m.photos}
    tags = []
    for flight in flights:
        for pid in flight.photo_ids:
            mid, it = items[pid]
            off = 3.0 * len(tags) / len(survey.photo_ids)  # east offset grows through the run
            tags.append(
                Geotag(
                    photo_id=pid,
                    image_number=len(tags) + 1,
                    file_name=f"IMG_{len(tags) + 1:04d}.JPG",
                    flight=flight.index,
                    utc="2026-01-01T00:00:00Z",
                    latitude_deg=it.latitude_deg,
                    longitude_deg=it.longitude_deg,
                    altitude_amsl_m=500.0,
                    relative_altitude_m=it.relative_altitude_m,
                    camera_yaw_deg=it.heading_deg,
                    camera_pitch_deg=it.gimbal_pitch_deg,
                    camera_roll_deg=0.0,
                    mission_id=mid,
                    error_horizontal_m=off,
                    error_vertical_m=0.0,
                    x_m=it.x_m + off,
                    y_m=it.y_m,
                    z_m=it.z_m,
                )
            )
    write_csv(tags, run / "geotags.csv")
    return tags


def test_view_of_a_run_adds_the_track_and_photos_coloured_by_error(planned: Path, tmp_path: Path) -> None:
    survey = load_survey(planned / "survey.json")
    flights = split_survey(survey)
    run = tmp_path / "run"
    tags: list[Any] = _run_folder(planned, run)
    result = run_cli("view", str(run), "--plan", str(planned), "--no-open")
    assert result.returncode == 0, result.stderr
    assert str(run / "viewer.html") in result.stdout
    scene = trimesh.load(run / "scene.glb", force="scene")
    taken = _children(scene, "taken")
    assert len(taken) == len(tags)
    assert len(_children(scene, "frusta")) == len(survey.photo_ids)  # the plan is still there
    assert len(_children(scene, "flown")) == len(flights)
    first, last = scene.graph[f"taken-{tags[0].photo_id}"][1], scene.graph[f"taken-{tags[-1].photo_id}"][1]
    c0 = _colours(scene.geometry[first])[0]
    c1 = _colours(scene.geometry[last])[0]
    assert c0[1] > c0[0] and c1[0] > c1[1], "0 m should be green, 3 m red"
    with (run / "geotags.csv").open() as handle:
        assert len(list(csv.DictReader(handle))) == len(tags)


def test_view_of_a_demo_run_reads_its_track_and_the_site(planned: Path, tmp_path: Path) -> None:
    """The demo's layout (plan/, run/, track.jsonl beside them), the plan folder without a 3-D view:
    the building comes from the survey's site file, the flown track from track.jsonl."""
    import shutil

    survey = load_survey(planned / "survey.json")
    flights = split_survey(survey)
    shutil.copytree(planned, tmp_path / "plan", ignore=shutil.ignore_patterns("scene.glb", "viewer.html"))
    _run_folder(planned, tmp_path / "run")
    samples = []
    for flight in flights:
        for item in flight.items:
            samples.append(
                {
                    "latitude_deg": item.latitude_deg,
                    "longitude_deg": item.longitude_deg,
                    "relative_altitude_m": item.relative_altitude_m,
                    "armed": True,
                }
            )
        samples.append({**samples[-1], "armed": False})  # landed: the next samples are the next flight
    (tmp_path / "track.jsonl").write_text("".join(json.dumps(x) + "\n" for x in samples))
    result = run_cli("view", str(tmp_path / "run"), "--no-open")
    assert result.returncode == 0, result.stderr
    scene = trimesh.load(tmp_path / "run" / "scene.glb", force="scene")
    assert len(_children(scene, "building")) >= 1 and _children(scene, "coverage") == []
    flown = _children(scene, "flown")
    assert len(flown) == len(flights)
    for name, flight in zip(flown, flights, strict=True):
        pts = _segments(scene, name).reshape(-1, 3)
        want = np.array([[it.x_m, it.y_m, it.z_m] for it in flight.items])
        assert np.abs(pts[::2][: len(want) - 1] - want[:-1]).max() < 0.05
    assert scene.metadata["archcapture"]["track_source"] == "track.jsonl"


def test_view_bad_folder_is_one_line_exit_2(tmp_path: Path) -> None:
    result = run_cli("view", str(tmp_path), "--no-open")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "no survey.json" in lines[0] and "Traceback" not in result.stderr
