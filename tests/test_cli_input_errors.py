"""Every kind of bad input through the real command line: exit 2, one line naming file and field, no traceback.

Each case starts from a copy of the shipped synthetic-box site and breaks one thing.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BOX = REPO / "examples" / "sites" / "synthetic-box"


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "archcapture", *args], capture_output=True, text=True, timeout=120, cwd=REPO
    )


@pytest.fixture()
def site(tmp_path: Path) -> Path:
    folder = tmp_path / "site"
    shutil.copytree(BOX, folder)
    return folder


def edit_json(path: Path, change: Callable[[dict], None]) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def building_ring(data: dict) -> list[list[float]]:
    return data["features"][0]["geometry"]["coordinates"][0]


def set_yaml(site: Path, old: str, new: str) -> None:
    text = (site / "site.yaml").read_text()
    assert old in text, old
    (site / "site.yaml").write_text(text.replace(old, new))


def _open_ring(site: Path) -> None:
    edit_json(site / "building.geojson", lambda d: building_ring(d).pop())


def _short_ring(site: Path) -> None:
    def change(d: dict) -> None:
        ring = building_ring(d)
        del ring[1:3]

    edit_json(site / "building.geojson", change)


def _bow_tie(site: Path) -> None:
    def change(d: dict) -> None:
        ring = building_ring(d)
        ring[1], ring[2] = ring[2], ring[1]

    edit_json(site / "building.geojson", change)


def _no_height(site: Path) -> None:
    edit_json(site / "building.geojson", lambda d: d["features"][0]["properties"].pop("height"))


def _negative_height(site: Path) -> None:
    edit_json(site / "building.geojson", lambda d: d["features"][0]["properties"].update(height=-3))


def _inverted_heights(site: Path) -> None:
    edit_json(site / "building.geojson", lambda d: d["features"][0]["properties"].update(min_height=9))


def _text_height(site: Path) -> None:
    edit_json(site / "building.geojson", lambda d: d["features"][0]["properties"].update(height="tall"))


def _line_building(site: Path) -> None:
    def change(d: dict) -> None:
        ring = building_ring(d)
        d["features"][0]["geometry"] = {"type": "LineString", "coordinates": ring}

    edit_json(site / "building.geojson", change)


def _swapped_lat_lon(site: Path) -> None:
    edit_json(site / "building.geojson", lambda d: [p.reverse() for p in building_ring(d)])


def _lon_out_of_range(site: Path) -> None:
    def change(d: dict) -> None:
        building_ring(d)[1][0] += 200.0

    edit_json(site / "building.geojson", change)


def _broken_geojson(site: Path) -> None:
    (site / "building.geojson").write_text('{"type": "FeatureCollection", "features": [\n  {"type": }\n]}')


def _broken_yaml(site: Path) -> None:
    (site / "site.yaml").write_text("building: building.geojson\ncamera: {preset: dji-mavic-3\nplan: {}\n")


def _broken_json_site(site: Path) -> None:
    (site / "site.json").write_text('{"building": "building.geojson",\n "plan": {"k": 3,}}')


def _unknown_preset(site: Path) -> None:
    set_yaml(site, "preset: dji-phantom-4-pro", "preset: gopro-hero")


def _k_zero(site: Path) -> None:
    set_yaml(site, "k: 3", "k: 0")


def _impossible_battery(site: Path) -> None:
    set_yaml(site, "flight_time_s: 1200", "flight_time_s: 10")


def _too_few_items(site: Path) -> None:
    set_yaml(site, "max_mission_items: 99", "max_mission_items: 3")


def _altitude_limit_below_roof(site: Path) -> None:
    set_yaml(site, "drone:\n", "drone:\n  max_altitude_m: 20\n")


def _distance_inside_clearance(site: Path) -> None:
    set_yaml(site, "distance_m: 8", "distance_m: 2.5")


def _unknown_field(site: Path) -> None:
    set_yaml(site, "plan:\n", "plan:\n  speed_of_light: 3\n")


def _far_origin(site: Path) -> None:
    set_yaml(site, "origin: {lat: 47.397743,", "origin: {lat: 47.44,")


def _missing_file(site: Path) -> None:
    (site / "building.geojson").unlink()


def _garbage_mesh(site: Path) -> None:
    (site / "recon.ply").write_bytes(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n\x00\x01garbage"
    )
    (site / "site.yaml").write_text((site / "site.yaml").read_text() + "mesh: recon.ply\n")


def _empty_mesh(site: Path) -> None:
    (site / "recon.obj").write_text("# no vertices, no faces\n")
    (site / "site.yaml").write_text((site / "site.yaml").read_text() + "mesh: recon.obj\n")


def _nan_mesh_vertex(site: Path) -> None:
    """A reconnaissance mesh (binary PLY) whose fourth vertex, on two faces of a box, is NaN."""
    import numpy as np
    import trimesh

    box = trimesh.creation.box((4.0, 4.0, 4.0))
    vertices = box.vertices.copy()
    vertices[3] = [np.nan, 1.0, 2.0]
    trimesh.Trimesh(vertices, box.faces, process=False).export(site / "recon.ply")
    (site / "site.yaml").write_text((site / "site.yaml").read_text() + "mesh: recon.ply\n")


def _inf_building_mesh_vertex(site: Path) -> None:
    """A building mesh (OBJ) with an infinite coordinate in its third vertex, instead of the GeoJSON."""
    (site / "building.obj").write_text("v 0 0 0\nv 10 0 0\nv 10 inf 0\nv 0 0 9\nf 1 2 3\nf 1 2 4\nf 2 3 4\n")
    set_yaml(site, "building: building.geojson", "building_mesh: building.obj")


def _bad_crs(site: Path) -> None:
    (site / "recon.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (site / "site.yaml").write_text(
        (site / "site.yaml").read_text() + "mesh: recon.obj\nmesh_crs: EPSG:999999\n"
    )


def _tree_without_radius(site: Path) -> None:
    edit_json(site / "obstacles.geojson", lambda d: d["features"][0]["properties"].pop("radius"))


def _takeoff_in_building(site: Path) -> None:
    text = (site / "site.yaml").read_text()
    start = text.index("takeoff:")
    end = text.index("\n", start)
    (site / "site.yaml").write_text(text[:start] + "takeoff: {lat: 47.397743, lon: 8.545594}" + text[end:])


def _dem_missing(site: Path) -> None:
    (site / "site.yaml").write_text((site / "site.yaml").read_text() + "dem: ground.tif\n")


def _dem_garbage(site: Path) -> None:
    (site / "ground.tif").write_bytes(b"II*\x00 this is no GeoTIFF")
    _dem_missing(site)


def _dem_without_crs(site: Path) -> None:
    import numpy as np
    import rasterio
    from affine import Affine

    with rasterio.open(
        site / "ground.tif",
        "w",
        driver="GTiff",
        height=4,
        width=4,
        count=1,
        dtype="float32",
        transform=Affine(1.0, 0.0, 0.0, 0.0, -1.0, 4.0),
    ) as dst:
        dst.write(np.zeros((4, 4), "float32"), 1)
    _dem_missing(site)


CASES: list[tuple[str, Callable[[Path], None], str, str]] = [
    ("DEM missing", _dem_missing, "ground.tif", "dem: cannot read the DEM"),
    ("DEM not a GeoTIFF", _dem_garbage, "ground.tif", "dem: cannot read the DEM"),
    ("DEM without CRS", _dem_without_crs, "ground.tif", "dem: the DEM GeoTIFF has no CRS"),
    # name, breakage, the file named, what the line must say (field and problem)
    (
        "open ring",
        _open_ring,
        "building.geojson",
        "features[0].geometry.coordinates: ring 0: ring is not closed",
    ),
    ("short ring", _short_ring, "building.geojson", "at least 4 positions"),
    (
        "self-intersection",
        _bow_tie,
        "building.geojson",
        "features[0].geometry: polygon is not simple: self-intersection at lon",
    ),
    ("missing height", _no_height, "building.geojson", "features[0].properties.height: missing height"),
    (
        "negative height",
        _negative_height,
        "building.geojson",
        "features[0].properties.height: height must be > 0",
    ),
    (
        "min >= height",
        _inverted_heights,
        "building.geojson",
        "features[0].properties.min_height: min_height 9 m must be below",
    ),
    (
        "height not a number",
        _text_height,
        "building.geojson",
        "features[0].properties.height: must be a number",
    ),
    (
        "line as building",
        _line_building,
        "building.geojson",
        "features[0].geometry: a building must be a Polygon",
    ),
    ("lat/lon swapped", _swapped_lat_lon, "site.yaml", "origin: is 5653.8 km from the building footprint"),
    (
        "longitude out of range",
        _lon_out_of_range,
        "building.geojson",
        "features[0].geometry.coordinates: position [208.5",
    ),
    ("invalid GeoJSON", _broken_geojson, "building.geojson", "invalid JSON at line 2"),
    ("invalid YAML", _broken_yaml, "site.yaml", "invalid YAML at line"),
    (
        "unknown preset",
        _unknown_preset,
        "site.yaml",
        "camera.preset: unknown camera preset 'gopro-hero'; valid presets: dji-mavic-3, dji-phantom-4-pro",
    ),
    ("K < 1", _k_zero, "site.yaml", "plan.k: Input should be greater than or equal to 1"),
    (
        "battery too small",
        _impossible_battery,
        "site.yaml",
        "drone.flight_time_s: Input should be greater than 30",
    ),
    (
        "item limit too small",
        _too_few_items,
        "site.yaml",
        "drone.max_mission_items: Input should be greater than or equal to 8",
    ),
    (
        "altitude limit below roof",
        _altitude_limit_below_roof,
        "site.yaml",
        "drone.max_altitude_m: 20 m is below the roof mission's altitude (9.0 m top + plan.roof_height_above_m 15 m)",
    ),
    (
        "distance inside clearance",
        _distance_inside_clearance,
        "site.yaml",
        "plan.distance_m: 2.5 m leaves no room",
    ),
    ("unknown field", _unknown_field, "site.yaml", "plan.speed_of_light: unknown field"),
    ("origin far away", _far_origin, "site.yaml", "origin: is 4.7 km from the building footprint"),
    ("missing file", _missing_file, "site.yaml", "building: file not found"),
    ("unreadable mesh", _garbage_mesh, "recon.ply", "mesh: cannot read mesh"),
    ("empty mesh", _empty_mesh, "recon.obj", "mesh: "),
    ("NaN mesh vertex", _nan_mesh_vertex, "recon.ply", "mesh: vertex 3 is (nan, 1, 2)"),
    (
        "inf building mesh vertex",
        _inf_building_mesh_vertex,
        "building.obj",
        "building_mesh: vertex 2 is (10, inf, 0)",
    ),
    ("unknown CRS", _bad_crs, "site.yaml", "mesh_crs: unknown or unusable CRS"),
    (
        "point without radius",
        _tree_without_radius,
        "obstacles.geojson",
        "features[0].properties.radius: a Point obstacle needs a radius",
    ),
    (
        "takeoff inside building",
        _takeoff_in_building,
        "site.yaml",
        "takeoff: is inside the building footprint",
    ),
]


@pytest.mark.parametrize(("name", "breakage", "file_name", "expected"), CASES, ids=[c[0] for c in CASES])
def test_bad_site_input(
    site: Path, name: str, breakage: Callable[[Path], None], file_name: str, expected: str
) -> None:
    breakage(site)
    target = site / ("site.json" if (site / "site.json").exists() else "site.yaml")
    result = run_cli("check", str(target))
    assert result.returncode == 2, (name, result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("archcapture check: error: ")
    assert file_name in lines[0] and expected in lines[0], lines[0]


def test_plan_refuses_a_nan_mesh_vertex(site: Path, tmp_path: Path) -> None:
    """``plan`` (not only ``check``) stops before planning: trimesh alone would drop the vertex and plan."""
    _nan_mesh_vertex(site)
    result = run_cli(
        "plan", str(site / "site.yaml"), "-o", str(tmp_path / "out"), "--no-report", "--no-progress"
    )
    assert result.returncode == 2, result.stderr
    [line] = result.stderr.strip().splitlines()
    assert "recon.ply: mesh: vertex 3 is (nan, 1, 2)" in line
    assert not (tmp_path / "out" / "survey.json").exists()


def test_valid_site_passes(site: Path) -> None:
    result = run_cli("check", str(site / "site.yaml"))
    assert result.returncode == 0, result.stderr
    assert "site synthetic-box: valid" in result.stdout
    assert "building: 1 part(s), top 9 m" in result.stdout


def test_bad_survey_files(tmp_path: Path) -> None:
    broken = tmp_path / "survey.json"
    broken.write_text('{"schema_version": 1,\n "missions": [')
    result = run_cli("export", str(broken), "-o", str(tmp_path / "out"))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "survey.json: invalid JSON at line 2" in result.stderr
    broken.write_text(json.dumps({"schema_version": 7, "missions": []}))
    result = run_cli("check", str(broken))
    assert result.returncode == 2
    assert "survey.json: schema_version: schema version 7 is not supported" in result.stderr
    assert "newer archcapture" in result.stderr
    broken.write_text(json.dumps({"schema_version": 1, "missions": [], "name": "x"}))
    result = run_cli("export", str(broken), "-o", str(tmp_path / "out"))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert "survey.json: origin: Field required" in result.stderr
    assert not (tmp_path / "out").exists()


PLAN_CASES = [
    "open ring",
    "self-intersection",
    "negative height",
    "unknown preset",
    "empty mesh",
    "origin far away",
    "battery too small",
    "altitude limit below roof",
]


@pytest.mark.parametrize("name", PLAN_CASES)
def test_bad_site_input_through_plan(site: Path, tmp_path: Path, name: str) -> None:
    """The same one-line errors come out of 'archcapture plan', and nothing is written."""
    _, breakage, file_name, expected = next(c for c in CASES if c[0] == name)
    breakage(site)
    out = tmp_path / "out"
    result = run_cli("plan", str(site / "site.yaml"), "-o", str(out))
    assert result.returncode == 2, (name, result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("archcapture plan: error: ")
    assert file_name in lines[0] and expected in lines[0], lines[0]
    assert not (out / "survey.json").exists()


def test_check_survey_written_by_plan(tmp_path: Path) -> None:
    out = tmp_path / "out"
    planned = run_cli("plan", str(BOX / "site.yaml"), "-o", str(out))
    assert planned.returncode == 0, planned.stderr
    result = run_cli("check", str(out / "survey.json"))
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("survey synthetic-box:")
    flights = len(list((out / "plans").glob("*.plan")))
    assert result.stdout.count(": safe") == flights >= 1
    again = run_cli("export", str(out / "survey.json"), "-o", str(tmp_path / "again"), "--format", "wpl")
    assert again.returncode == 0, again.stderr
    assert sorted(p.suffix for p in (tmp_path / "again" / "plans").iterdir()) == [".waypoints"] * flights
