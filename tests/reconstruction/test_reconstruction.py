"""The reconstruction check: the ground truth's samples, the renderer's conventions, and the whole chain.

The whole chain (``archcapture reconstruct`` as a subprocess: render with pyrender/OSMesa, SfM
with pycolmap, measure) runs on a 20-photo survey that the real planner makes of a small box,
and on a deliberately broken plan of the same box (6 photos, 60 degrees apart): the figures
asserted are ones the broken plan fails.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

from missions.geodesy import LocalFrame
from missions.model import Camera
from missions.site import SitePart

ORIGIN = (47.397743, 8.545594, 488.0)


def write_site(
    folder: Path, *, k: int, width_m: float = 8.0, depth_m: float = 6.0, height_m: float = 4.0
) -> Path:
    """A box building as a site file (no roof mission: the chain test is about the walls)."""
    folder.mkdir(parents=True, exist_ok=True)
    frame = LocalFrame(*ORIGIN)
    x, y = width_m / 2, depth_m / 2
    corners = [(-x, -y), (x, -y), (x, y), (-x, y), (-x, -y)]
    lat, lon = frame.to_wgs84([c[0] for c in corners], [c[1] for c in corners])
    ring = [[float(b), float(a)] for a, b in zip(lat, lon, strict=True)]
    feature = {"type": "Feature", "properties": {"name": "box", "height": height_m}}
    feature["geometry"] = {"type": "Polygon", "coordinates": [ring]}
    (folder / "building.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": [feature]}))
    (folder / "site.yaml").write_text(
        "name: small-box\norigin: {lat: 47.397743, lon: 8.545594, alt: 488.0}\nbuilding: building.geojson\n"
        "camera: {preset: dji-phantom-4-pro}\n"
        f"plan: {{k: {k}, roof: false, distance_m: 8, min_clearance_m: 2, gps_error_m: 1}}\n",
        encoding="utf-8",
    )
    return folder / "site.yaml"


def run_cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "archcapture", *map(str, args)], capture_output=True, text=True, timeout=300
    )


def plan(tmp: Path, k: int) -> Path:
    site = write_site(tmp / f"site-k{k}", k=k)
    done = run_cli("plan", site, "-o", tmp / f"plan-k{k}")
    assert done.returncode == 0, done.stderr
    return tmp / f"plan-k{k}" / "survey.json"


def test_samples_of_a_set_back_building_leave_out_the_covered_roof() -> None:
    from reconstruction.truth import _level_samples

    lower = SitePart(shapely.box(0, 0, 10, 10), 0.0, 3.0, "lower")
    upper = SitePart(shapely.box(2, 2, 8, 8), 3.0, 6.0, "upper")
    samples = _level_samples((lower, upper), 0.25)
    # lower: 40 m of wall x 12 rows; roof 40 x 40 samples less the 24 x 24 under the upper storey
    assert int((~samples.is_roof & (samples.level == 0)).sum()) == 160 * 12
    assert int((samples.is_roof & (samples.level == 0)).sum()) == 40 * 40 - 24 * 24
    # upper: 24 m of wall x 12 rows, its whole roof
    assert int((~samples.is_roof & (samples.level == 1)).sum()) == 96 * 12
    assert int((samples.is_roof & (samples.level == 1)).sum()) == 24 * 24


def test_the_renderer_looks_where_the_pose_says(tmp_path: Path) -> None:
    """A camera south of the box facing north sees the wall in the middle; facing south, the sky above."""
    from reconstruction.render import PhotoPose, Renderer, intrinsics_for
    from reconstruction.truth import load_truth

    truth = load_truth(write_site(tmp_path, k=3))
    k = intrinsics_for(Camera(hfov_deg=60.0, vfov_deg=45.0), 320)
    sky = np.array([0.55, 0.7, 0.9]) * 255
    with Renderer(truth, k) as renderer:
        north = renderer.render(PhotoPose("n", np.array([0.0, -13.0, 2.0]), heading_deg=0.0, pitch_deg=0.0))
        south = renderer.render(PhotoPose("s", np.array([0.0, -13.0, 2.0]), heading_deg=180.0, pitch_deg=0.0))
        down = renderer.render(PhotoPose("d", np.array([0.0, 0.0, 30.0]), heading_deg=0.0, pitch_deg=-90.0))
    centre = (k.height_px // 2, k.width_px // 2)
    assert np.abs(north[centre].astype(float) - sky).max() > 3  # textured wall, not sky
    assert (
        np.abs(south[10, k.width_px // 2].astype(float) - sky).max() <= 2
    )  # looking away, above the horizon
    assert (
        np.abs(down.astype(float) - sky).max(axis=2).min() > 3
    )  # straight down: nothing but roof and ground
    assert north.std() > 20  # rich texture for SIFT


def test_whole_chain_on_a_20_photo_survey_and_a_broken_plan(tmp_path: Path) -> None:
    good = plan(tmp_path, k=10)
    done = run_cli("reconstruct", good, "-o", tmp_path / "rec-good", "--width", "960", "--json")
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout)
    assert 18 <= report["photos"] <= 24
    assert report["registered"] >= 0.9
    assert max(report["model_sizes"]) >= report["photos"] / 2
    assert report["camera_error_median_m"] < 0.1  # 10 cm: photos 8 m from the wall
    assert report["accuracy_median_m"] < 0.03 and report["accuracy_p95_m"] < 0.25
    assert report["completeness_wall"] > 0.4
    assert report["completeness_tolerance_m"] == 0.2
    for key in ("accuracy_mean_m", "accuracy_rms_m", "completeness", "models"):
        assert key in report
    assert (tmp_path / "rec-good" / "reconstruction.json").is_file()
    assert len(list((tmp_path / "rec-good" / "images").glob("*.jpg"))) == report["photos"]

    broken = plan(tmp_path, k=3)  # 6 photos round the box: 60 degrees between neighbours
    done = run_cli("reconstruct", broken, "-o", tmp_path / "rec-broken", "--width", "960", "--json")
    assert done.returncode == 0, done.stderr[-3000:]
    bad = json.loads(done.stdout)
    assert bad["photos"] <= 8
    assert bad["registered"] < 0.9, bad
    assert bad["completeness_wall"] is None or bad["completeness_wall"] <= 0.4, bad


def test_bad_input_is_one_line_exit_2(tmp_path: Path) -> None:
    survey = plan(tmp_path, k=3)
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "mine.txt").write_text("keep", encoding="utf-8")
    for args, needle in (
        ((survey, "-o", taken), "not an empty folder"),
        ((tmp_path / "missing.json", "-o", tmp_path / "o1"), "not found"),
        ((survey, "-o", tmp_path / "o2", "--run", tmp_path / "no-run"), "not a directory"),
    ):
        done = run_cli("reconstruct", *args)
        assert done.returncode == 2, done.stderr
        assert done.stderr.count("\n") == 1 and needle in done.stderr and "Traceback" not in done.stderr
    assert [p.name for p in taken.iterdir()] == ["mine.txt"]
    data = json.loads(survey.read_text(encoding="utf-8"))
    data["site_file"] = str(tmp_path / "gone" / "site.yaml")
    moved = tmp_path / "moved.json"
    moved.write_text(json.dumps(data), encoding="utf-8")
    done = run_cli("reconstruct", moved, "-o", tmp_path / "o3")
    assert done.returncode == 2 and "site_file" in done.stderr and done.stderr.count("\n") == 1
    assert not (tmp_path / "o3").exists()


@pytest.mark.parametrize("width", [100, 5000])
def test_width_out_of_range_is_refused(tmp_path: Path, width: int) -> None:
    done = run_cli("reconstruct", tmp_path / "s.json", "-o", tmp_path / "o", "--width", str(width))
    assert done.returncode == 2 and "outside" in done.stderr
