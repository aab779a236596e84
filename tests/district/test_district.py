"""A small real district through the real command line on a local Ray: kill, report, resume, identity.

The district is five small buildings of the shipped ``helsinki-district`` tile (every other of its
212 buildings and its trees are their obstacles) plus a 120 m tower that no plan can fly
(``drone.max_altitude_m``): a building that fails by itself. One building's worker is killed
for real (SIGKILL, through the documented ``ARCHCAPTURE_DISTRICT_KILL`` hook), then the run is
resumed. Every planned building's survey must equal ``archcapture plan SITE --target ID`` of it
alone, byte for byte in the .plan files and in survey.json but for its wall-clock fields.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

# one pytest-xdist worker for the module (make test): the district run its tests read is one module fixture
pytestmark = pytest.mark.xdist_group("test_district")

REPO = Path(__file__).resolve().parents[2]
TILE = REPO / "examples" / "sites" / "helsinki-district"
FIVE = ["way-123921820", "way-123921814", "way-123921821", "way-123921811", "way-165642843"]
KILLED = "way-123921814"
TOWER = "tower-too-tall"
WALL_CLOCK = ("solve_time_s", "stage_times_s")


def run_cli(
    *args: str, env: dict[str, str] | None = None, timeout: float = 400
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "archcapture", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
        env={**os.environ, **(env or {})},
    )


def site_text(targets: list[str], *, extra: str = "") -> str:
    return f"""name: five
origin: {{lat: 60.16692400, lon: 24.94702000, alt: 15.0}}
building: building.geojson
obstacles: {TILE / "obstacles.geojson"}
level_height_m: 3.2
drone: {{flight_time_s: 1380, battery_reserve: 0.25, max_altitude_m: 100}}
plan: {{k: 3, distance_m: 8, min_clearance_m: 2.5, gps_error_m: 1.5}}
targets:
  in: {json.dumps(targets)}
{extra}"""


def write_site(folder: Path, targets: list[str]) -> Path:
    """The tile's buildings plus the tower, and a site file selecting ``targets``."""
    folder.mkdir(parents=True, exist_ok=True)
    data = json.loads((TILE / "building.geojson").read_text(encoding="utf-8"))
    lon, lat = 24.9470, 60.1630  # about 430 m south of the origin, clear of the tile's buildings
    d = 0.0001
    ring = [[lon, lat], [lon + d, lat], [lon + d, lat + d], [lon, lat + d], [lon, lat]]
    data["features"].append(
        {
            "type": "Feature",
            "properties": {"building_id": TOWER, "height": 120},
            "geometry": {"type": "Polygon", "coordinates": [ring]},
        }
    )
    (folder / "building.geojson").write_text(json.dumps(data), encoding="utf-8")
    site = folder / "site.yaml"
    site.write_text(site_text(targets), encoding="utf-8")
    return site


def without_wall_clock(value: object) -> object:
    if isinstance(value, dict):
        return {k: without_wall_clock(v) for k, v in value.items() if k not in WALL_CLOCK}
    if isinstance(value, list):
        return [without_wall_clock(v) for v in value]
    return value


def survey_of(folder: Path) -> object:
    data = json.loads((folder / "survey.json").read_text(encoding="utf-8"))
    if data.get("site_file"):  # stored relative to survey.json: compare the file it names
        data["site_file"] = os.path.normpath(folder / data["site_file"])
    return without_wall_clock(data)


@pytest.fixture(scope="module")
def district(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """Run the district with one worker killed, keep its report, then resume it."""
    root = tmp_path_factory.mktemp("district")
    site = write_site(root / "site", [*FIVE, TOWER])
    out = root / "out"
    first = run_cli(
        "plan", str(site), "-o", str(out), "--report", "none", env={"ARCHCAPTURE_DISTRICT_KILL": KILLED}
    )
    report = json.loads((out / "district.json").read_text(encoding="utf-8"))
    markdown = (out / "district.md").read_text(encoding="utf-8")
    mtimes = {b: (out / b / "survey.json").stat().st_mtime_ns for b in FIVE if b != KILLED}
    killed_folder = (out / KILLED).exists()
    second = run_cli("plan", str(site), "-o", str(out), "--report", "none")
    return {
        "site": site,
        "out": out,
        "first": first,
        "report": report,
        "markdown": markdown,
        "mtimes": mtimes,
        "killed_folder": killed_folder,
        "second": second,
        "resumed": json.loads((out / "district.json").read_text(encoding="utf-8")),
    }


def test_killed_worker_and_bad_building_are_reported_and_the_rest_planned(district: dict) -> None:
    first = district["first"]
    assert first.returncode == 3, first.stderr
    assert "Traceback" not in first.stderr
    assert "2 of 6 buildings failed" in first.stderr
    buildings = district["report"]["buildings"]
    assert buildings[KILLED]["status"] == "failed"
    assert buildings[KILLED]["error"].startswith("worker lost")
    assert buildings[TOWER]["status"] == "failed"
    assert "drone.max_altitude_m" in buildings[TOWER]["error"]
    for b in FIVE:
        if b != KILLED:
            assert buildings[b]["status"] == "planned", buildings[b]
            assert buildings[b]["photos"] > 0 and buildings[b]["flights"] >= 1
            assert (district["out"] / b / "plans" / "flight-01.plan").is_file()
    assert district["killed_folder"] is False  # nothing half written for the lost building
    totals = district["report"]["totals"]
    assert totals["planned"] == 4 and totals["failed"] == 2
    assert totals["photos"] == sum(buildings[b]["photos"] for b in FIVE if b != KILLED)
    assert totals["vehicle_days"] > 0 and totals["flight_hours"] > 0
    assert sorted(district["report"]["order"]) == sorted(b for b in FIVE if b != KILLED)
    # the workers were separate processes, two at a time on this machine
    assert len({buildings[b]["pid"] for b in FIVE if b != KILLED}) >= 2
    md = district["markdown"]
    assert f"| {KILLED} |" not in md  # rows link their folder
    assert f"[{KILLED}]({KILLED}/) | failed" in md and "worker lost" in md
    assert f"[{TOWER}]({TOWER}/) | failed" in md


def test_resume_plans_only_what_is_missing(district: dict) -> None:
    second = district["second"]
    assert second.returncode == 3, second.stderr  # the tower still cannot be flown
    assert "4 kept from the last run" in second.stdout
    buildings = district["resumed"]["buildings"]
    assert buildings[KILLED]["status"] == "planned" and not buildings[KILLED]["resumed"]
    for b in FIVE:
        if b != KILLED:
            assert buildings[b]["resumed"] is True
            assert (district["out"] / b / "survey.json").stat().st_mtime_ns == district["mtimes"][b]
    assert buildings[TOWER]["status"] == "failed" and not buildings[TOWER]["resumed"]
    out = district["out"]
    for name in ("district.md", "district.kml", "district.geojson", "district.png"):
        assert (out / name).stat().st_size > 0
    features = json.loads((out / "district.geojson").read_text())["features"]
    assert {f["properties"]["building_id"] for f in features} == set(FIVE)
    assert (out / "district.kml").read_text().count("<Folder>\n      <name>way-") == len(FIVE)


def test_every_building_equals_planning_it_alone(district: dict, tmp_path: Path) -> None:
    """``plan SITE --target ID`` (the same site file, one target, no Ray) writes the same survey."""
    out = district["out"]
    for b in FIVE:
        alone = tmp_path / b
        done = run_cli("plan", str(district["site"]), "--target", b, "-o", str(alone), "--report", "none")
        assert done.returncode == 0, done.stderr
        assert survey_of(alone) == survey_of(out / b), b
        plans = sorted(p.name for p in (alone / "plans").iterdir())
        assert plans == sorted(p.name for p in (out / b / "plans").iterdir())
        for name in plans:
            assert (alone / "plans" / name).read_bytes() == (out / b / "plans" / name).read_bytes(), (b, name)


def test_a_site_filtered_to_one_target_plans_it_the_same(district: dict, tmp_path: Path) -> None:
    """A separate site file whose targets select one building: only ``site_file`` (its path) differs."""
    b = FIVE[2]
    folder = district["site"].parent
    one = folder / "one.yaml"
    one.write_text(site_text([b]), encoding="utf-8")
    done = run_cli("plan", str(one), "-o", str(tmp_path / "one"), "--report", "none")
    assert done.returncode == 0, done.stderr
    alone = survey_of(tmp_path / "one")
    together = survey_of(district["out"] / b)
    assert isinstance(alone, dict) and isinstance(together, dict)
    assert alone.pop("site_file") == str(one) and together.pop("site_file") == str(district["site"])
    assert alone == together


def test_serial_run_matches_ray(district: dict, tmp_path: Path) -> None:
    """--serial (one process, no Ray) plans the same surveys: the benchmark's baseline is the same work."""
    folder = district["site"].parent
    two = folder / "two.yaml"
    two.write_text(site_text(FIVE[3:]), encoding="utf-8")
    done = run_cli("plan", str(two), "-o", str(tmp_path / "serial"), "--report", "none", "--serial")
    assert done.returncode == 0, done.stderr
    assert "serial" in json.loads((tmp_path / "serial" / "district.json").read_text())["totals"]["engine"]
    for b in FIVE[3:]:
        assert survey_of(tmp_path / "serial" / b) == {
            **survey_of(district["out"] / b),  # type: ignore[dict-item]
            "site_file": str(two),
        }


def test_single_building_plan_does_not_import_ray(tmp_path: Path) -> None:
    code = (
        "import sys\nfrom archcapture.cli import main\n"
        f"code = main(['plan', {str(REPO / 'examples/sites/synthetic-box/site.yaml')!r}, '-o', "
        f"{str(tmp_path / 'box')!r}, '--report', 'none', '--no-progress'])\n"
        "assert code == 0\nbad = [m for m in sys.modules if m.split('.')[0] in ('ray', 'district')]\n"
        "assert not bad, bad[:5]"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300, cwd=REPO)


def test_district_imports_neither_executor_simulator_nor_viewer() -> None:
    code = (
        "import sys, district, district.cli, district.runner, district.summary, district.work\n"
        "import planning.tile\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('executor', 'simulator', 'viewer', 'ray')]\n"
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60, cwd=REPO)
