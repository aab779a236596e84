"""CityJSON as a site input: the shipped 3D BAG excerpt, LoD fallback, and bad files through the CLI.

Expected values are computed here from ``city.json`` with plain JSON, numpy, shapely and pyproj
(the file's own transform and CRS), not with the reader under test.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from pyproj import Transformer

from missions.site import read_site, read_tile

REPO = Path(__file__).resolve().parents[2]
SITE = REPO / "examples" / "sites" / "delft-cityjson"
TARGET = "NL.IMBAG.Pand.0503100000033964"
RADIUS_M = 40.0  # the site's neighbour_radius_m


def city() -> dict[str, Any]:
    return json.loads((SITE / "city.json").read_text())


def lod_vertices(data: dict[str, Any], building: str, lod: str) -> np.ndarray:
    """RD New + NAP coordinates of every vertex of the building's parts' geometry at ``lod``."""
    objects, t = data["CityObjects"], data["transform"]
    verts = np.asarray(data["vertices"], float) * t["scale"] + np.asarray(t["translate"])
    used: set[int] = set()

    def walk(b: Any) -> None:
        if isinstance(b, int):
            used.add(b)
        else:
            for x in b:
                walk(x)

    for member in [building, *objects[building].get("children", [])]:
        for g in objects[member].get("geometry", []):
            if g["lod"] == lod:
                walk(g["boundaries"])
    return verts[sorted(used)]


def test_the_3dbag_excerpt_reads_as_target_mesh_and_neighbours() -> None:
    data = city()
    geo = read_site(SITE / "site.yaml")
    assert geo.building == () and geo.building_mesh is not None and geo.site_mesh is not None
    target = lod_vertices(data, TARGET, "2.2")
    # origin: on the target's lowest point; the mesh spans its LoD2.2 heights above it
    assert geo.frame.altitude_amsl_m == pytest.approx(target[:, 2].min(), abs=1e-6)
    assert geo.building_mesh.bounds[:, 2] == pytest.approx([0.0, np.ptp(target[:, 2])], abs=1e-6)
    # horizontally where pyproj puts RD New (EPSG:28992) in WGS84, then the local frame
    lon, lat = Transformer.from_crs("EPSG:28992", "EPSG:4326", always_xy=True).transform(
        target[:, 0], target[:, 1]
    )
    x, y = geo.frame.to_local(np.asarray(lat), np.asarray(lon))
    assert geo.building_mesh.bounds[:, :2] == pytest.approx(
        np.array([[min(x), min(y)], [max(x), max(y)]]), abs=0.01
    )
    # neighbours: every other building whose LoD2.2 outline is within 40 m of the target's
    hull = shapely.MultiPoint(target[:, :2]).convex_hull
    near = {}
    for object_id, obj in data["CityObjects"].items():
        if obj["type"] != "Building" or object_id == TARGET:
            continue
        other = lod_vertices(data, object_id, "2.2")
        gap = shapely.MultiPoint(other[:, :2]).convex_hull.distance(hull)
        assert abs(gap - RADIUS_M) > 1.0, "a neighbour on the radius makes this test ambiguous"
        if gap <= RADIUS_M:
            near[object_id] = float(np.ptp(other[:, 2]))
    assert 3 <= len(near) < len(data["CityObjects"]) / 2
    assert {o.label: o.height_m for o in geo.obstacles} == pytest.approx(near, abs=1e-6)
    assert any("LoD 2.2" in note for note in geo.notes)
    assert read_tile(SITE / "site.yaml") is None  # one target, not a district


@pytest.fixture()
def site(tmp_path: Path) -> Path:
    shutil.copytree(SITE, tmp_path / "site")
    return tmp_path / "site"


def edit_city(site: Path, change: Callable[[dict[str, Any]], None]) -> None:
    data = json.loads((site / "city.json").read_text())
    change(data)
    (site / "city.json").write_text(json.dumps(data))


def test_the_highest_lod_there_is_is_taken(site: Path) -> None:
    part = f"{TARGET}-0"
    edit_city(
        site,
        lambda d: d["CityObjects"][part].update(
            geometry=[g for g in d["CityObjects"][part]["geometry"] if g["lod"] != "2.2"]
        ),
    )
    geo = read_site(site / "site.yaml")
    lod13 = lod_vertices(city(), TARGET, "1.3")
    assert geo.building_mesh is not None
    assert geo.building_mesh.bounds[1, 2] == pytest.approx(lod13[:, 2].max() - lod13[:, 2].min(), abs=1e-6)
    assert any("LoD 1.3" in note for note in geo.notes)


def run_check(site: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "archcapture", "check", str(site / "site.yaml")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )


def _unknown_id(site: Path) -> None:
    text = (site / "site.yaml").read_text().replace(TARGET, "NL.IMBAG.Pand.0000000000000000")
    (site / "site.yaml").write_text(text)


def _no_geometry(site: Path) -> None:
    edit_city(site, lambda d: [d["CityObjects"][m].update(geometry=[]) for m in (TARGET, f"{TARGET}-0")])


def _unknown_crs(site: Path) -> None:
    edit_city(
        site, lambda d: d["metadata"].update(referenceSystem="https://www.opengis.net/def/crs/EPSG/0/999999")
    )


def _no_crs(site: Path) -> None:
    edit_city(site, lambda d: d["metadata"].pop("referenceSystem"))


def _index_out_of_range(site: Path) -> None:
    def change(d: dict[str, Any]) -> None:
        solid = next(g for g in d["CityObjects"][f"{TARGET}-0"]["geometry"] if g["lod"] == "2.2")
        solid["boundaries"][0][0][0][0] = len(d["vertices"]) + 5

    edit_city(site, change)


def _no_building_id(site: Path) -> None:
    text = "\n".join(
        line for line in (site / "site.yaml").read_text().splitlines() if "building_id" not in line
    )
    (site / "site.yaml").write_text(text + "\n")


CASES = [
    (
        "unknown object id",
        _unknown_id,
        "site.yaml: building_id: no building 'NL.IMBAG.Pand.0000000000000000'",
    ),
    ("no geometry", _no_geometry, f"city.json: CityObjects.{TARGET}.geometry: no geometry"),
    ("unknown CRS", _unknown_crs, "city.json: metadata.referenceSystem: unknown CRS"),
    ("no CRS", _no_crs, "city.json: metadata.referenceSystem: missing"),
    (
        "index out of range",
        _index_out_of_range,
        f"city.json: CityObjects.{TARGET}-0.geometry[2].boundaries: vertex",
    ),
    ("several buildings, no id", _no_building_id, "site.yaml: building_id: required: "),
]


@pytest.mark.parametrize(("name", "breakage", "expected"), CASES, ids=[c[0] for c in CASES])
def test_bad_cityjson_is_one_line_naming_file_and_field(
    site: Path, name: str, breakage: Callable[[Path], None], expected: str
) -> None:
    breakage(site)
    done = run_check(site)
    assert done.returncode == 2, (name, done.stdout, done.stderr)
    assert "Traceback" not in done.stderr
    [line] = done.stderr.strip().splitlines()
    assert expected in line, line


SPEED = 10.0  # simulated seconds per wall-clock second: half the executor tests' 20x, as 137 photos on a
# loaded 2-core machine at 20x lost a photo or two to yaw still settling (camera heading 20 deg off)
GNSS_NOISE_M, WIND = 2.0, "4.0,3.0"  # realistic conditions: drifting GNSS error, wind with gusts


@pytest.fixture(scope="module")
def planned(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped CityJSON site planned once through the command line."""
    out = tmp_path_factory.mktemp("cityjson") / "out"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "archcapture",
            "plan",
            str(SITE / "site.yaml"),
            "-o",
            str(out),
            "--report",
            "none",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=REPO,
    )
    assert done.returncode == 0, done.stderr
    return out


@pytest.mark.parametrize("noise_m", [0.0, GNSS_NOISE_M], ids=["ideal", "gnss-drift-and-gusts"])
def test_the_cityjson_site_plans_and_flies_in_the_simulator(
    planned: Path, tmp_path: Path, noise_m: float
) -> None:
    """Planned from city.json, flown whole through the real mavsdk binding against the simulator over UDP."""
    from simulator.testing import running_simulator

    out, run = planned, tmp_path / "run"
    survey = json.loads((out / "survey.json").read_text())
    photos = {i["id"]: i for m in survey["missions"] for i in m["items"] if i["kind"] == "photo"}
    assert len(photos) > 50
    t = survey["takeoff"]
    home = (t["latitude_deg"], t["longitude_deg"], t["altitude_amsl_m"])
    with running_simulator(
        home=home,
        speed=SPEED,
        battery_s=survey["drone"]["flight_time_s"],
        **({} if noise_m == 0 else {"gps_noise_m": noise_m, "wind": WIND, "seed": 1}),
    ) as sim:
        fly = ["fly", str(out / "survey.json"), "--connect", sim.connection_url, "--run-dir", str(run)]
        flown = subprocess.run(
            [sys.executable, "-m", "archcapture", *fly, "--auto-continue"],
            capture_output=True,
            text=True,
            timeout=900,
            cwd=REPO,
        )
        captures = [r for r in sim.truth() if r["event"] == "capture"]
    assert flown.returncode == 0, flown.stdout[-2000:] + flown.stderr[-2000:]
    tagged = [row.split(",")[0] for row in (run / "geotags.csv").read_text().splitlines()[1:]]
    assert sorted(tagged) == sorted(photos)
    assert len(captures) >= len(photos)  # a photo taken off its heading is taken again
    # each photo really taken near its pose: PX4 accepts a waypoint inside its acceptance radius of
    # its own estimate, and the estimate drifts by the GNSS error
    geo = read_site(SITE / "site.yaml")
    bound = survey["drone"]["acceptance_radius_m"] + 2 * noise_m
    lat, lon = np.array([c["lat"] for c in captures]), np.array([c["lon"] for c in captures])
    cx, cy = geo.frame.to_local(lat, lon)
    true_xyz = np.column_stack(
        [cx, cy, [c["rel_alt"] + t["altitude_amsl_m"] - geo.frame.altitude_amsl_m for c in captures]]
    )
    for pose in photos.values():
        gaps = np.hypot(true_xyz[:, 0] - pose["x_m"], true_xyz[:, 1] - pose["y_m"])
        assert gaps.min() < bound, (pose["id"], gaps.min())
    # and never inside the LoD2.2 building: every true capture point outside it, clear of its walls
    assert geo.building_mesh is not None
    assert not geo.building_mesh.contains(true_xyz).any()
    _assert_clear_within_the_plans_gnss_promise(geo.building_mesh, captures, true_xyz, survey, geo)


def _assert_clear_within_the_plans_gnss_promise(
    mesh: Any, captures: list[dict[str, Any]], true_xyz: np.ndarray, survey: dict[str, Any], geo: Any
) -> None:
    """Every capture clear of the LoD2.2 building by what the plan promises under the errors it met.

    The plan keeps its photos ``min_clearance_m + gps_error_m`` out (the test below), so a photo
    keeps ``min_clearance_m`` as long as the position estimate is within ``gps_error_m`` of the
    truth (the site's own figure, 1.5 m here) and the vehicle shoots at the planned pose. The
    flight's drift (2 m RMS; up to 4 m was seen) is larger at times, and the autopilot shoots
    within its acceptance of the waypoint (up to 1 m off in gusts): by those excesses, which no plan
    was told about, the vehicle may come closer. So: the estimate (what the vehicle flew on) keeps
    min clearance, and each true capture point keeps min clearance less the drift beyond
    ``gps_error_m`` and less the estimate's distance from its planned photo (drift = estimate -
    truth, from the simulator's truth log)."""
    plan = survey["plan"]
    rx, ry = geo.frame.to_local(
        np.array([c["reported_lat"] for c in captures]), np.array([c["reported_lon"] for c in captures])
    )
    # the estimate's height is the capture's AMSL `alt`; its relative_alt is PX4's height over the
    # ground (the range finder's), which does not carry the estimate's vertical drift
    rz = [c["reported_alt_amsl"] - geo.frame.altitude_amsl_m for c in captures]
    reported_xyz = np.column_stack([rx, ry, rz])
    planned = np.array([[i["x_m"], i["y_m"], i["z_m"]] for m in survey["missions"] for i in m["items"] if i["kind"] == "photo"])
    tracking = np.linalg.norm(reported_xyz[:, None, :] - planned[None], axis=2).min(axis=1)
    drift = np.linalg.norm(reported_xyz - true_xyz, axis=1)
    believed = np.abs(trimesh_distance(mesh, reported_xyz))
    # PX4 shoots once the estimate is inside its acceptance radius of the waypoint, so the estimate
    # is promised the plan's standoff less that radius: in gusts it came 1.99 m from the wall (CI,
    # 2 cores), inside min clearance though its photo was planned 3.5 m out (docs/executor.md)
    accept = survey["drone"]["acceptance_radius_m"]
    assert tracking.max() < accept + 0.5, tracking.max()
    standoff = plan["min_clearance_m"] + plan["gps_error_m"]
    assert believed.min() > standoff - accept, believed.min()
    clearance = np.abs(trimesh_distance(mesh, true_xyz))
    owed = plan["min_clearance_m"] - np.maximum(drift - plan["gps_error_m"], 0.0) - tracking
    worst = int(np.argmin(clearance - owed))
    said = f"capture {captures[worst].get('index')}: {clearance[worst]:.2f} m from the wall, drift {drift[worst]:.2f} m"
    assert clearance[worst] > owed[worst], f"{said}, {tracking[worst]:.2f} m off its pose, owed {owed[worst]:.2f} m"


def test_every_photo_of_the_cityjson_plan_keeps_the_gnss_margin_from_the_lod22_wall(planned: Path) -> None:
    """The plan for reconstruction keeps its photos ``min_clearance_m + gps_error_m`` from the
    LoD2.2 building in 3-D (the site's 5.9 m gap between the target's corner and a neighbour has
    room for min clearance only; without the margin the view windows put 17 photos there)."""
    survey = json.loads((planned / "survey.json").read_text())
    assert survey["plan"]["for_reconstruction"]  # the default
    geo = read_site(SITE / "site.yaml")
    photos = np.array([[i["x_m"], i["y_m"], i["z_m"]] for m in survey["missions"] for i in m["items"] if i["kind"] == "photo"])
    clearance = np.abs(trimesh_distance(geo.building_mesh, photos))
    margin = survey["plan"]["min_clearance_m"] + survey["plan"]["gps_error_m"]
    assert clearance.min() >= margin, (clearance.min(), int((clearance < margin).sum()))


def trimesh_distance(mesh: Any, points: np.ndarray) -> np.ndarray:
    import trimesh

    return np.asarray(trimesh.proximity.signed_distance(mesh, points))


def test_building_id_with_a_geojson_building_is_refused(tmp_path: Path) -> None:
    box = tmp_path / "box"
    shutil.copytree(REPO / "examples" / "sites" / "synthetic-box", box)
    (box / "site.yaml").write_text((box / "site.yaml").read_text() + "building_id: way-1\n")
    done = run_check(box)
    assert done.returncode == 2 and "site.yaml: building_id: names a CityObject" in done.stderr, done.stderr
