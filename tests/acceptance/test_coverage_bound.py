"""The reconstruction benchmark's coverage bound (benchmarks/coverage_bound.py) is what it claims.

On a tiny site written here (a 10 x 10 x 10 m box; a 40 m tall, 0.5 m thick neighbour wall 3 m
east of its east face, running 15 m past both ends; a 12 m neighbour block built against its south
face), the geometry fixes the answer:

* the east face's middle (3 <= y <= 7 m along it, up to 8 m high) cannot be seen by any camera
  kept 2 m clear: in front of it within 70 deg of its normal a camera is within 1 m of the
  neighbour's plane or 1 m of the box (the gap is 3 m; a view 70 deg off the normal reaches at
  most 1 / cos 70 = 2.9 m before it has to be within 1 m of the neighbour, never past the
  face's ends from there, never above 10.9 m, so always within 1.4 m of the box);
* the south face, against the block, cannot be seen at all; the west face, open, entirely.

And on real sites no plan (the uniform survey, a ring built here, the planner's survey) beats the
bound.
"""

from __future__ import annotations

import ast
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import coverage_bound as cb
from baselines import flyable, uniform_survey
from make_sites import LAT0, LON0, fc, poly, rect

from missions.site import read_site
from reconstruction.render import PhotoPose
from reconstruction.truth import load_truth

REPO = Path(__file__).resolve().parents[2]
ROW = REPO / "examples/sites/denhaag-3dbag-row/site.yaml"
SETBACK = REPO / "examples/sites/synthetic-setback/site.yaml"


def _write_site(folder: Path, neighbours: bool, screen: bool = False) -> Path:
    """The box, and (``neighbours``) the tall wall 3 m east of it and the block against its south
    face, (``screen``) an 8 m wide, 40 m tall screen 4 m in front of its west face."""
    folder.mkdir(parents=True, exist_ok=True)
    obstacles = []
    if neighbours:
        obstacles += [
            poly(rect(13.0, -15.0, 13.5, 25.0), name="wall", height=40.0),
            poly(rect(-5.0, -8.0, 15.0, 0.0), name="block", height=12.0),
        ]
    if screen:
        obstacles.append(poly(rect(-5.0, 1.0, -4.0, 9.0), name="screen", height=40.0))
    box = poly(rect(0, 0, 10, 10), name="box", height=10.0)
    (folder / "building.geojson").write_text(json.dumps(fc([box])))
    (folder / "obstacles.geojson").write_text(json.dumps(fc(obstacles)))
    (folder / "site.yaml").write_text(
        f"name: {folder.name}\n"
        f"origin: {{lat: {LAT0}, lon: {LON0}, alt: 488.0}}\n"
        "building: building.geojson\n"
        "obstacles: obstacles.geojson\n"
        "camera: {preset: dji-phantom-4-pro}\n"
        "drone: {max_mission_items: 99, flight_time_s: 1200, battery_reserve: 0.2, max_altitude_m: 120}\n"
        "plan: {k: 3, distance_m: 8, min_clearance_m: 2, gps_error_m: 1}\n"
    )
    return folder / "site.yaml"


@pytest.fixture(scope="module")
def gap_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _write_site(tmp_path_factory.mktemp("gap") / "gap", neighbours=True)


def _faces(samples: cb.BoundSamples) -> dict[str, np.ndarray]:
    """Wall samples by the face they are on (outward normal east, west, north, south)."""
    n, wall = samples.normals, ~samples.is_roof
    return {
        "east": wall & (n[:, 0] > 0.9),
        "west": wall & (n[:, 0] < -0.9),
        "north": wall & (n[:, 1] > 0.9),
        "south": wall & (n[:, 1] < -0.9),
    }


def _bound(site: Path, settings: cb.SiteSettings | None = None) -> tuple[cb.BoundSamples, np.ndarray]:
    truth = load_truth(site)
    samples = cb.bound_samples(truth)
    scene = cb.scan_scene(truth, settings or cb.site_settings(site))
    return samples, cb.bound_views(scene, samples)


def test_the_hidden_face_loses_what_the_geometry_hides(gap_site: Path, tmp_path: Path) -> None:
    samples, views = _bound(gap_site)
    faces = _faces(samples)
    p = samples.points
    hidden = faces["east"] & (p[:, 1] >= 3.0) & (p[:, 1] <= 7.0) & (p[:, 2] <= 8.0)
    assert hidden.sum() > 50
    assert (views[hidden] == 0).all()  # not even one camera
    assert (views[faces["south"]] == 0).all()  # the block stands against it
    assert (views[faces["west"]] >= 3).all()  # open: every sample by >= 3 separated cameras
    # without the neighbours the same face is seeable everywhere: the drop is the neighbours'
    open_samples, open_views = _bound(_write_site(tmp_path / "open", neighbours=False))
    assert (open_views[_faces(open_samples)["east"]] >= 3).all()
    assert (views[faces["east"]] >= 3).mean() <= 1.0 - hidden.sum() / faces["east"].sum()


def test_views_far_off_the_normal_count(tmp_path: Path) -> None:
    """Behind an 8 m screen 4 m in front of it, the west face's middle is seen only from more than
    ~50 deg off its normal (the screen covers +-45 deg, and the cameras keep 2 m from its edges):
    the fan reaches out to 70 deg, so the face is still seen everywhere by >= 3 cameras."""
    samples, views = _bound(_write_site(tmp_path / "screen", neighbours=False, screen=True))
    west = _faces(samples)["west"]
    behind = west & (np.abs(samples.points[:, 1] - 5.0) <= 0.5) & (samples.points[:, 2] <= 9.0)
    assert behind.sum() > 10
    assert (views[west] >= 3).all()


def test_the_fan_is_wide_and_its_directions_are_different_cameras() -> None:
    f = cb.fan()
    assert np.allclose(np.linalg.norm(f, axis=1), 1.0)
    tilt = np.degrees(np.arccos(f[:, 2]))
    assert tilt.max() <= cb.MAX_INCIDENCE_DEG + 1e-9 and tilt.max() >= cb.MAX_INCIDENCE_DEG - cb.FAN_STEP_DEG
    cos = f @ f.T
    np.fill_diagonal(cos, -1.0)
    assert np.degrees(np.arccos(cos.max())) >= cb.MIN_SEPARATION_DEG


def test_a_camera_inside_min_clearance_does_not_count(gap_site: Path) -> None:
    truth = load_truth(gap_site)
    settings = cb.site_settings(gap_site)
    scene = cb.scan_scene(truth, settings)
    # in the 3 m gap, at mid-height: 1.5 m from the box and from the neighbour; then 2.5 m west of the box
    points = np.array([[11.5, 5.0, 5.0], [12.2, 5.0, 5.0], [-2.5, 5.0, 5.0], [-8.0, 5.0, 1.0]])
    assert cb.is_clear(scene, points).tolist() == [False, False, True, False]  # the last: 1 m over the ground
    # with a 1 m clearance the gap holds cameras, and the hidden face is seen: clearance hid it
    samples, views = _bound(gap_site, cb.SiteSettings(1.0, settings.range_m, settings.ceiling_m))
    p = samples.points
    hidden = _faces(samples)["east"] & (p[:, 1] >= 3.0) & (p[:, 1] <= 7.0) & (p[:, 2] <= 8.0)
    assert (views[hidden] >= 3).mean() > 0.9


def _west_grid() -> list[PhotoPose]:
    """Photos facing east from 8 m west of the box only: a flat orbit of one side."""
    return [
        PhotoPose(f"w{i:03d}.jpg", np.array([-8.0, y, z]), 90.0, 0.0)
        for i, (y, z) in enumerate((y, z) for y in np.arange(-3.0, 14.0, 2.0) for z in (2.5, 5.0, 7.5, 10.0))
    ]


def test_a_one_sided_plan_covers_that_side_only(gap_site: Path) -> None:
    truth = load_truth(gap_site)
    samples = cb.bound_samples(truth)
    scene = cb.scan_scene(truth, cb.site_settings(gap_site))
    camera = read_site(gap_site).site.camera.to_camera()
    views = cb.plan_views(scene, samples, _west_grid(), camera)
    faces = _faces(samples)
    assert (views[faces["west"]] >= 3).mean() > 0.95
    assert (views[faces["east"]] == 0).all() and (views[faces["south"]] == 0).all()
    assert (views[faces["north"]] >= 1).mean() < 0.05  # > 70 deg off its normal from there
    assert (views[samples.is_roof] >= 1).mean() < 0.05  # level photos at or under the roof's height
    # turned away (heading west), the same positions see nothing: the frustum counts
    away = [PhotoPose(p.name, p.position, 270.0, 0.0) for p in _west_grid()]
    assert (cb.plan_views(scene, samples, away, camera) == 0).all()


def _ring(site: Path, out_m: float, heights: tuple[float, ...]) -> list[PhotoPose]:
    """Photos on a circle ``out_m`` past the building's bounding-box corners, each facing the
    centre, 10 deg down; only those that keep the site's min clearance (``baselines.flyable``):
    the bound is for flyable plans."""
    truth = load_truth(site)
    centre = truth.building_bounds.mean(axis=0)
    radius_m = float(np.hypot(*np.diff(truth.building_bounds[:, :2], axis=0)[0]) / 2 + out_m)
    poses = []
    for z in heights:
        for a in np.radians(np.arange(0.0, 360.0, 8.0)):
            xy = centre[:2] + radius_m * np.array([math.sin(a), math.cos(a)])
            heading = (math.degrees(a) + 180) % 360
            poses.append(PhotoPose(f"r{len(poses):03d}.jpg", np.array([*xy, z]), heading, -10.0))
    ok = flyable(read_site(site), poses)
    assert 0 < ok.sum()
    return [p for p, good in zip(poses, ok, strict=True) if good]


@pytest.mark.parametrize("site", ["gap", ROW, SETBACK], ids=["gap", "denhaag-3dbag-row", "synthetic-setback"])
def test_no_plan_beats_the_bound(site: Path | str, gap_site: Path) -> None:
    path = gap_site if site == "gap" else Path(site)
    geo = read_site(path)
    truth = load_truth(path)
    plans = {
        "uniform": uniform_survey(geo).poses,
        "ring": _ring(path, 8.0, (2.5, 5.0, 8.0, 12.0)),
        "near ring": _ring(path, 2.5, (3.0, 6.0)),
    }
    out = cb.site_coverage(path, plans, geo.site.camera.to_camera(), truth)
    bound = out["coverage_bound"]
    for name, c in out["coverage"].items():
        for key in ("wall_ge1", "wall_ge3", "roof_ge1", "roof_ge3"):
            assert c[key] <= bound[key], (name, key, c[key], bound[key])
    assert max(c["wall_ge3"] for c in out["coverage"].values()) > 0.2  # the plans see something
    # sample by sample too: no sample a plan sees by >= 3 (>= 1) lacks 3 (1) bound witnesses
    samples = cb.bound_samples(truth)
    scene = cb.scan_scene(truth, cb.site_settings(path))
    witnesses = cb.bound_views(scene, samples)
    for poses in plans.values():
        seen = cb.plan_views(scene, samples, poses, geo.site.camera.to_camera())
        assert not ((seen >= 3) & (witnesses < 3)).any() and not ((seen >= 1) & (witnesses < 1)).any()


def test_the_bound_imports_nothing_of_the_planner() -> None:
    """coverage_bound imports no planning module itself (the ground truth's loader needs the DSM's
    smear width from planning.sitemodel, and importing any planning module loads the package
    whole, so a sys.modules check would prove nothing)."""
    tree = ast.parse((REPO / "benchmarks" / "coverage_bound.py").read_text(encoding="utf-8"))
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert names and not [m for m in names if m.split(".")[0] == "planning"], names
