"""The reconstruction check: the ground truth's samples, the renderer's conventions, and the whole chain.

The whole chain (render with moderngl on EGL, SfM with pycolmap, measure) runs in the realistic
mode on a uniform ring of 48 photos round a small box (the floor it asserts is derived from
measured runs of that ring, docs/reconstruction.md), on a deliberately broken plan of the same
box (6 photos, 60 degrees apart) that must fail that floor, and on a run flown by the real
executor in the simulator, whose truth log gives the true poses.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

from missions.geodesy import LocalFrame
from missions.model import Camera
from missions.site import SitePart
from reconstruction.render import PhotoPose

ORIGIN = (47.397743, 8.545594, 488.0)


def write_site(
    folder: Path,
    *,
    k: int,
    width_m: float = 8.0,
    depth_m: float = 6.0,
    height_m: float = 4.0,
    for_reconstruction: bool = False,
) -> Path:
    """A box building as a site file (no roof mission: the chain test is about the walls);
    ``for_reconstruction`` plans it for one SfM model (docs/planning.md)."""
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
        f"plan: {{k: {k}, roof: false, distance_m: 8, min_clearance_m: 2, gps_error_m: 1, "
        f"for_reconstruction: {str(for_reconstruction).lower()}}}\n",
        encoding="utf-8",
    )
    return folder / "site.yaml"


def run_cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "archcapture", *map(str, args)], capture_output=True, text=True, timeout=300
    )


def plan(tmp: Path, k: int, *, for_reconstruction: bool = False) -> Path:
    site = write_site(tmp / f"site-k{k}", k=k, for_reconstruction=for_reconstruction)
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


def test_samples_against_an_attached_neighbour_are_left_out() -> None:
    """A terraced neighbour built against the east wall covers it: its samples go, the other three
    walls and the roof keep theirs (Den Haag's row had 71 % of its wall samples on party walls)."""
    from reconstruction.truth import _level_samples, _uncovered

    house = SitePart(shapely.box(0, 0, 10, 10), 0.0, 6.0, "house")
    neighbour = SitePart(shapely.box(10, 0, 18, 10), 0.0, 8.0, "neighbour")
    apart = SitePart(shapely.box(13, 0, 18, 10), 0.0, 8.0, "three metres off")
    samples = _level_samples((house,), 0.25)
    kept = _uncovered(samples, (neighbour,))
    wall = ~kept.is_roof
    assert int(wall.sum()) == 3 * 40 * 24  # three 10 m walls of 40 x 24 samples
    assert not np.any(wall & (kept.points[:, 0] > 9.9))
    assert int(kept.is_roof.sum()) == int(samples.is_roof.sum())  # open to the sky: a taller neighbour hides none
    assert len(_uncovered(samples, (apart,)).points) == len(samples.points)


def test_the_truth_of_a_terraced_house_leaves_its_party_wall_out(tmp_path: Path) -> None:
    """Through the site file: a neighbour declared as an obstacle against the box's east wall takes
    that wall's samples out of the truth completeness is counted on, and no other."""
    from reconstruction.truth import load_truth

    site = write_site(tmp_path / "row", k=3)  # an 8 x 6 x 4 m box centred on the origin
    alone = load_truth(site)
    frame = LocalFrame(*ORIGIN)
    xs, ys = [4.0, 12.0, 12.0, 4.0, 4.0], [-3.0, -3.0, 3.0, 3.0, -3.0]
    lat, lon = frame.to_wgs84(xs, ys)
    ring = [[float(b), float(a)] for a, b in zip(lat, lon, strict=True)]
    feature = {"type": "Feature", "properties": {"height": 7.0}, "geometry": {"type": "Polygon", "coordinates": [ring]}}
    (site.parent / "obstacles.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": [feature]}))
    site.write_text(site.read_text(encoding="utf-8") + "obstacles: obstacles.geojson\n", encoding="utf-8")
    row = load_truth(site)
    wall_alone, wall_row = ~alone.samples.is_roof, ~row.samples.is_roof
    east = alone.samples.points[:, 0] > 3.99
    assert int((wall_alone & east).sum()) == 24 * 16  # 6 m x 4 m at 0.25 m
    assert int(wall_row.sum()) == int(wall_alone.sum()) - 24 * 16
    assert not np.any(wall_row & (row.samples.points[:, 0] > 3.99))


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
    # straight down: nothing but roof and ground (a noise texel may match the sky's colour by chance;
    # a sky in the picture would be a whole region of it)
    assert (np.abs(down.astype(float) - sky).max(axis=2) <= 3).mean() < 0.001
    assert north.std() > 20  # rich texture for SIFT


def test_a_texture_cache_renders_the_same_photo_and_bakes_once(tmp_path: Path) -> None:
    """The benchmark renders every plan of a site from one cache: the second renderer must take the
    baked atlases as they are (the same arrays) and give the same picture; another seed bakes anew."""
    from reconstruction.render import PhotoPose, Renderer, TextureCache, intrinsics_for
    from reconstruction.truth import load_truth

    truth = load_truth(write_site(tmp_path, k=3))
    k = intrinsics_for(Camera(hfov_deg=60.0, vfov_deg=45.0), 320)
    pose = PhotoPose("n", np.array([0.0, -13.0, 2.0]), heading_deg=0.0, pitch_deg=0.0)
    with Renderer(truth, k) as renderer:
        plain = renderer.render(pose)
    cache: TextureCache = {}
    with Renderer(truth, k, textures=cache) as renderer:
        first = renderer.render(pose)
    baked = {key: [id(part.image) for part in parts] for key, (_, parts) in cache.items()}
    with Renderer(truth, k, textures=cache) as renderer:
        again = renderer.render(pose)
    assert baked and {key: [id(part.image) for part in parts] for key, (_, parts) in cache.items()} == baked
    assert np.array_equal(plain, first) and np.array_equal(first, again)
    with Renderer(truth, k, seed=1, textures=cache) as renderer:
        other = renderer.render(pose)
    assert len(cache) == 2 * len(baked) and not np.array_equal(other, first)


def ring_poses(radius_m: float = 11.0, per_ring: int = 24) -> list[PhotoPose]:
    """A uniform survey by hand: two rings round the box's centre (2.5 m and 6 m up), every
    ``360 / per_ring`` degrees, looking at the centre, the upper ring pitched down more."""
    poses = []
    for ring, (z, pitch) in enumerate(((2.5, -5.0), (6.0, -25.0))):
        for i in range(per_ring):
            heading = (360.0 * (i + 0.5 * ring) / per_ring) % 360.0
            a = math.radians(heading)
            position = np.array([-math.sin(a) * radius_m, -math.cos(a) * radius_m, z])
            poses.append(PhotoPose(f"r{ring}-{i:02d}.jpg", position, heading, pitch))
    return poses


# The floor: the 48-photo ring (15 degrees apart) measured realistic at 640 px, priors mapper and
# none, reached 0.926 of the walls within 0.2 m in one model (seed 1; docs/reconstruction.md has
# every seed); the floor sits below the lowest measured, above what the 6-photo plan reaches.
# (18 photos per ring, 20 degrees apart, split into 3-4 models in the realistic mode.)
RING_WALL_FLOOR_02 = 0.8
RING_WIDTH_PX = 640


def test_a_uniform_ring_reconstructs_in_one_model_in_the_realistic_check(tmp_path: Path) -> None:
    from reconstruction import CheckOptions, load_truth, reconstruct_poses

    truth = load_truth(write_site(tmp_path / "site", k=3))
    camera = Camera(hfov_deg=73.7, vfov_deg=53.1)
    report = reconstruct_poses(
        truth,
        camera,
        ring_poses(),
        tmp_path / "rec",
        width_px=RING_WIDTH_PX,
        options=CheckOptions(priors="both", seed=1),
    )
    assert report.settings.mode == "realistic" and report.settings.true_poses == "planned+error"
    assert report.settings.prior_error_median_m > 1.0  # GNSS-like priors, not the poses rendered at
    assert [r.priors for r in report.results] == ["mapper", "none"]
    for figures in report.results:
        assert figures.models == 1 and figures.registered >= 0.95, figures
        assert figures.at(0.2).walls is not None and figures.at(0.2).walls >= RING_WALL_FLOOR_02, figures
        assert figures.camera_error_median_m is not None and figures.camera_error_median_m < 0.1
        # the priors are metres off: aligned to them alone, the cameras are too
        assert figures.georeference_error_median_m is not None and figures.georeference_error_median_m > 0.3
        bands = figures.accuracy_by_triangulation
        assert [(b.lo_deg, b.hi_deg) for b in bands] == [(0, 5), (5, 10), (10, 20), (20, 180)]
        assert sum(b.points for b in bands) == figures.points  # every building point in one band
        # 48 photos 7.5 deg apart round the box: most points are seen across 20 deg or more
        assert bands[-1].share is not None and bands[-1].share > 0.5, bands
    saved = json.loads((tmp_path / "rec" / "reconstruction.json").read_text(encoding="utf-8"))
    assert [c["tolerance_m"] for c in saved["results"][0]["completeness"]] == [0.05, 0.1, 0.2, 0.5]
    assert len(saved["results"][0]["accuracy_by_triangulation"]) == 4
    assert len(list((tmp_path / "rec" / "images").glob("*.jpg"))) == 48


def test_a_broken_plan_fails_the_floor(tmp_path: Path) -> None:
    broken = plan(tmp_path, k=3)  # 6 photos round the box: 60 degrees between neighbours
    done = run_cli(
        "reconstruct", broken, "-o", tmp_path / "rec-broken", "--width", str(RING_WIDTH_PX), "--json",
        "--features", "3000",
    )
    assert done.returncode == 0, done.stderr[-3000:]
    bad = json.loads(done.stdout)
    assert bad["photos"] <= 8 and bad["settings"]["mode"] == "realistic"
    assert bad["sift_features"] == 3000  # the budget asked for is the one SfM ran with
    walls = next(c["walls"] for c in bad["results"][0]["completeness"] if c["tolerance_m"] == 0.2)
    assert walls is None or walls < RING_WALL_FLOOR_02, bad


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


@pytest.mark.parametrize("features", ["10", "100000", "many"])
def test_a_feature_budget_out_of_range_is_refused(tmp_path: Path, features: str) -> None:
    done = run_cli("reconstruct", tmp_path / "s.json", "-o", tmp_path / "o", "--features", features)
    assert done.returncode == 2 and "--features" in done.stderr and "Traceback" not in done.stderr


def test_sunlight_shades_the_walls_by_their_angle_to_the_sun(tmp_path: Path) -> None:
    """Lambert + ambient: under a sun in the south the south wall is brighter than the north one;
    with flat light both walls have the same mean (the same texture statistics)."""
    from reconstruction.render import Lighting, Renderer, intrinsics_for
    from reconstruction.truth import load_truth

    truth = load_truth(write_site(tmp_path, k=3, width_m=30.0, depth_m=30.0, height_m=20.0))
    k = intrinsics_for(Camera(hfov_deg=40.0, vfov_deg=30.0), 320)
    south = PhotoPose("s", np.array([0.0, -25.0, 10.0]), heading_deg=0.0, pitch_deg=0.0)
    north = PhotoPose("n", np.array([0.0, 25.0, 10.0]), heading_deg=180.0, pitch_deg=0.0)
    sun = Lighting(azimuth_deg=180.0, elevation_deg=30.0)
    with Renderer(truth, k, lighting=sun) as renderer:
        lit, shaded = renderer.render(south).mean(), renderer.render(north).mean()
    with Renderer(truth, k, lighting=Lighting(sun=False)) as renderer:
        flat_s, flat_n = renderer.render(south).mean(), renderer.render(north).mean()
    assert abs(flat_s - flat_n) < 0.1 * flat_s
    # the north wall gets the ambient share only; the south wall also cos(30 deg) of the sun
    expected = (sun.ambient + sun.diffuse * math.cos(math.radians(30.0))) / sun.ambient
    assert lit / shaded == pytest.approx(expected * flat_s / flat_n, rel=0.1)


def test_the_window_facade_repeats_at_the_bay_spacing(tmp_path: Path) -> None:
    """A wall seen square-on with --texture windows: its brightness along a row through the
    windows repeats every 3 m (the strongest period of the profile), the noise facade does not."""
    from reconstruction.render import Renderer, intrinsics_for
    from reconstruction.truth import load_truth

    truth = load_truth(write_site(tmp_path, k=3, width_m=40.0, depth_m=10.0, height_m=9.0))
    k = intrinsics_for(Camera(hfov_deg=60.0, vfov_deg=40.0), 640)
    distance = 15.0
    pose = PhotoPose("w", np.array([0.0, -5.0 - distance, 1.7]), heading_deg=0.0, pitch_deg=0.0)
    bay_px = k.fx * 3.0 / distance  # 3 m of wall in pixels
    periods = {}
    for texture in ("windows", "noise"):
        with Renderer(truth, k, texture=texture) as renderer:
            photo = renderer.render(pose).astype(float).mean(axis=2)
        row = photo[k.height_px // 2 - 3 : k.height_px // 2 + 3].mean(axis=0)  # 1.7 m: through the glass
        spectrum = np.abs(np.fft.rfft(row - row.mean()))
        frequency = int(np.argmax(spectrum[2:])) + 2
        periods[texture] = k.width_px / frequency
    assert periods["windows"] == pytest.approx(bay_px, rel=0.1), periods
    assert periods["noise"] != pytest.approx(bay_px, rel=0.1), periods


def write_dsm(folder: Path) -> None:
    """A reconnaissance DSM of the small box's site by hand, a height field of 0.5 m cells: flat
    ground, the box smeared half a metre wider than its walls (as a DSM draws it) and a 6 m tree
    block 9-12 m east of its centre."""
    import trimesh

    step = 0.5
    axis = np.arange(-30.0, 30.0 + step / 2, step)
    gx, gy = np.meshgrid(axis, axis)
    z = np.zeros_like(gx)
    z[(np.abs(gx) <= 4.5) & (np.abs(gy) <= 3.5)] = 4.0
    z[(gx >= 9.0) & (gx <= 12.0) & (np.abs(gy) <= 1.5)] = 6.0
    n = len(axis)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    mesh = trimesh.Trimesh(np.column_stack([gx.ravel(), gy.ravel(), z.ravel()]), faces)
    mesh.export(folder / "dsm.obj")
    site = (folder / "site.yaml").read_text(encoding="utf-8")
    (folder / "site.yaml").write_text(site + "mesh: dsm.obj\n", encoding="utf-8")


def test_the_truth_holds_the_reconnaissance_mesh_without_the_targets_smear(tmp_path: Path) -> None:
    import trimesh

    from reconstruction.truth import load_truth

    site = write_site(tmp_path, k=3)
    write_dsm(tmp_path)
    truth = load_truth(site)
    scene = truth.scene_mesh
    rays = trimesh.ray.ray_triangle.RayMeshIntersector(scene)

    def top(x: float, y: float) -> float:
        hits, _, _ = rays.intersects_location([[x, y, 50.0]], [[0.0, 0.0, -1.0]], multiple_hits=False)
        return float(hits[0, 2])

    assert top(10.5, 0.0) == pytest.approx(6.0, abs=0.01)  # the tree stands in the truth
    assert top(0.0, 0.0) == pytest.approx(4.0, abs=0.01)  # the building's roof
    assert top(4.3, 0.0) == pytest.approx(0.0, abs=0.06)  # the smear by the wall is gone: ground
    assert top(20.0, 20.0) == pytest.approx(0.0, abs=0.06)  # the DSM's own ground
    without = load_truth(write_site(tmp_path / "plain", k=3))
    assert len(without.surroundings) == 0 and len(truth.surroundings) > 0


def test_an_unreadable_reconnaissance_mesh_is_named_exit_2(tmp_path: Path) -> None:
    survey = plan(tmp_path, k=3)
    folder = tmp_path / "site-k3"
    (folder / "dsm.obj").write_bytes(b"v 1 2\nf 1 2 x\n\x00\xff garbage")
    site = (folder / "site.yaml").read_text(encoding="utf-8")
    (folder / "site.yaml").write_text(site + "mesh: dsm.obj\n", encoding="utf-8")
    done = run_cli("reconstruct", survey, "-o", tmp_path / "o")
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "dsm.obj" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "o").exists()


def _fly(survey_file: Path, run_dir: Path, truth_log: Path) -> None:
    """Fly ``survey_file`` with the real executor against the simulator (GPS noise, wind)."""
    from missions.io import load_survey
    from simulator.testing import running_simulator

    survey = load_survey(survey_file)
    home = (survey.takeoff.latitude_deg, survey.takeoff.longitude_deg, survey.takeoff.altitude_amsl_m)
    with running_simulator(
        home=home,
        speed=20.0,
        battery_s=survey.drone.flight_time_s,
        camera="mavlink",
        gps_noise_m=2.0,
        wind="1.5,-1.0",
        seed=5,
        truth_log=truth_log,
    ) as sim:
        done = run_cli(
            "fly", survey_file, "--connect", sim.connection_url, "--run-dir", run_dir, "--auto-continue"
        )
        assert done.returncode in (0, 6), done.stderr[-2000:]


def _true_positions(survey_file: Path, truth_log: Path) -> dict[str, np.ndarray]:
    """The true capture positions from the truth log, converted here (not by the code under test)."""
    from missions.io import load_survey

    survey = load_survey(survey_file)
    frame = LocalFrame(survey.origin.latitude_deg, survey.origin.longitude_deg, survey.origin.altitude_amsl_m)
    out = {}
    for line in truth_log.read_text(encoding="utf-8").splitlines():
        record = json.loads(line)
        if record["event"] == "capture":
            x, y = frame.to_local(record["lat"], record["lon"])
            out[Path(record["file"]).stem] = np.array(
                [x, y, record["rel_alt"] + survey.takeoff.z_m], dtype=float
            )
    return out


def test_a_flown_run_is_rendered_at_the_true_poses_of_its_truth_log(tmp_path: Path) -> None:
    """A survey flown with GNSS drift and wind is rendered where the truth log says the camera was.

    The plan is the one for reconstruction (its view graph is one component): the default plan of
    this box (20 photos, a predicted view graph of 4 components) reconstructed as 1 model in most
    flights and as 2-3 in some (issue 18's split), which made this test's one-model check a coin
    toss of the flight rather than a check of the truth-log rendering."""
    import shutil
    import sqlite3

    survey_file = plan(tmp_path, k=10, for_reconstruction=True)
    flight = tmp_path / "flight"
    run_dir, truth_log = flight / "run", flight / "simulator-truth.jsonl"
    flight.mkdir()
    _fly(survey_file, run_dir, truth_log)
    with sqlite3.connect(f"file:{run_dir / 'journal.sqlite'}?mode=ro", uri=True) as db:
        tags = [json.loads(r) for (r,) in db.execute("SELECT record FROM geotags ORDER BY image_number")]
    truth = _true_positions(survey_file, truth_log)
    tag_error = [
        float(np.linalg.norm(np.array([t["x_m"], t["y_m"], t["z_m"]]) - truth[Path(t["file_name"]).stem]))
        for t in tags
    ]
    assert np.median(tag_error) > 0.3  # the simulator's GPS noise: tags are not where the photos were

    done = run_cli(
        "reconstruct", survey_file, "-o", tmp_path / "rec", "--run", run_dir, "--width", "640", "--json"
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout)
    assert report["settings"]["true_poses"] == "truth-log" and report["poses"] == "flown"
    # the priors are the tags; measured against the truth log's poses, as this test computed them
    assert report["settings"]["prior_error_median_m"] == pytest.approx(float(np.median(tag_error)), abs=1e-6)
    figures = report["results"][0]
    assert figures["models"] == 1 and figures["registered"] >= 0.9, figures
    assert figures["camera_error_median_m"] < 0.1

    alone = tmp_path / "alone" / "run"  # the same run without its truth log
    shutil.copytree(run_dir, alone)
    done = run_cli(
        "reconstruct", survey_file, "-o", tmp_path / "rec2", "--run", alone, "--width", "400", "--json"
    )
    assert done.returncode == 0, done.stderr[-3000:]
    notes = [line for line in done.stderr.splitlines() if "truth log" in line]
    assert len(notes) == 1 and str(alone) in notes[0], done.stderr[-2000:]
    assert json.loads(done.stdout)["settings"]["true_poses"] == "flown+error"


def test_far_surroundings_are_split_off_for_the_coarser_texture() -> None:
    """A neighbour 60 m away is textured at the ground's density, a tree 5 m away at the
    building's: at the building's density a city block of neighbours took 24 GB (Kamppi)."""
    import trimesh

    from reconstruction.render import NEAR_M, split_near

    tree = trimesh.creation.box(extents=(2, 2, 6))
    tree.apply_translation([9, 0, 3])
    neighbour = trimesh.creation.box(extents=(20, 20, 15))
    neighbour.apply_translation([74, 0, 7.5])
    bounds = np.array([[-4.0, -3.0, 0.0], [4.0, 3.0, 4.0]])
    near, far = split_near(trimesh.util.concatenate([tree, neighbour]), bounds, NEAR_M)
    assert near is not None and far is not None
    assert len(near.faces) == len(tree.faces) and len(far.faces) == len(neighbour.faces)
    assert near.bounds[1, 0] < 11.0 and far.bounds[0, 0] > 60.0
    only_near, nothing = split_near(tree, bounds, NEAR_M)
    assert nothing is None and only_near is not None and len(only_near.faces) == len(tree.faces)


def test_running_out_of_memory_is_one_line_not_a_traceback(tmp_path: Path) -> None:
    """The check of a city-block site under a 3 GB address-space limit: one line, exit 1."""
    import resource

    site = Path(__file__).resolve().parents[2] / "examples" / "sites" / "helsinki-kamppi" / "site.yaml"
    done = run_cli("plan", site, "-o", tmp_path / "plan", "--report", "none", "--no-progress")
    assert done.returncode == 0, done.stderr[-2000:]

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (3 * 2**30, 3 * 2**30))

    survey = tmp_path / "plan" / "survey.json"
    args = ["reconstruct", str(survey), "-o", str(tmp_path / "rec"), "--width", "400"]
    done = subprocess.run(
        [sys.executable, "-m", "archcapture", *args],
        capture_output=True,
        text=True,
        timeout=600,
        preexec_fn=limit,
    )
    assert done.returncode == 1, done.stderr[-2000:]
    assert "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines()[-1] == (
        "archcapture reconstruct: error: out of memory (a smaller site or --width may fit)"
    )


def test_a_points_triangulation_angle_is_its_widest_pair_of_views() -> None:
    """Three cameras 10 m from a point: two 1 m apart (5.7 deg) and one 10 m off to the side
    (45 deg from the first); a point seen by one camera has no angle."""
    from reconstruction.sfm import widest_angles_deg

    centres = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    points = np.array([[0.0, 0.0, 10.0], [0.0, 0.0, 10.0], [0.0, 0.0, 10.0]])
    tracks = [np.array([0, 1]), np.array([0, 1, 2]), np.array([2])]
    got = widest_angles_deg(points, tracks, centres)
    assert got == pytest.approx([math.degrees(math.atan(0.1)), 45.0, 0.0], abs=1e-9)


def test_accuracy_is_broken_down_by_triangulation_angle(tmp_path: Path) -> None:
    """Points in the weak band (under 5 deg) that are 10 cm off, points seen across 30 deg on the
    surface: each band's share and p90 say which points carry the error."""
    from reconstruction import load_truth
    from reconstruction.measure import accuracy
    from reconstruction.sfm import SfmModel

    truth = load_truth(write_site(tmp_path / "site", k=3))
    # the box is 8 x 6 x 4 m centred on the origin: its south wall is y = -3
    xs = np.linspace(-3.0, 3.0, 40)
    on_wall = np.column_stack([xs, np.full(40, -3.0), np.full(40, 2.0)])
    off_wall = on_wall[:10] + [0.0, -0.1, 0.0]
    points = np.vstack([on_wall[10:], off_wall])
    angles = np.concatenate([np.full(30, 30.0), np.full(10, 3.0)])
    model = SfmModel(
        ("a.jpg", "b.jpg", "c.jpg"), np.zeros((3, 3)), points, np.full(40, 3), angles, True, np.zeros((3, 3))
    )
    acc = accuracy([model], truth)
    weak, _, _, good = acc.by_triangulation
    assert (weak.points, good.points) == (10, 30) and weak.share == pytest.approx(0.25)
    assert weak.p90_m == pytest.approx(0.1, abs=1e-6) and good.p90_m < 1e-6
