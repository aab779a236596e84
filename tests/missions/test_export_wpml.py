"""DJI WPML KMZ export, read back with zipfile + ElementTree against the format's structure.

The expected values come from ``survey.json`` (read as plain JSON) and from the ``.plan`` files
that ``plan`` wrote beside it, never from the exporter's code.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from survey_factory import mission, survey

from missions.errors import InputError
from missions.export.outputs import write_outputs
from missions.export.wpml import WPML_DRONES, WpmlDrone, write_kmz
from missions.split import split_survey

REPO = Path(__file__).resolve().parents[2]
BOX = REPO / "examples" / "sites" / "synthetic-box" / "site.yaml"
NS = {"kml": "http://www.opengis.net/kml/2.2", "wpml": "http://www.dji.com/wpmz/1.0.2"}
TAKEOFF, WAYPOINT = 22, 16  # MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT in the .plan files


def cli(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "archcapture", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
        env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"},
    )


@pytest.fixture(scope="module")
def planned(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("box")
    done = cli("plan", str(BOX), "-o", str(out), "--no-report", "--no-progress")
    assert done.returncode == 0, done.stderr
    return out


def read_kmz(path: Path) -> tuple[ET.Element, ET.Element]:
    with zipfile.ZipFile(path) as kmz:
        assert sorted(kmz.namelist()) == ["wpmz/template.kml", "wpmz/waylines.wpml"]
        return ET.fromstring(kmz.read("wpmz/template.kml")), ET.fromstring(kmz.read("wpmz/waylines.wpml"))


def text(element: ET.Element, path: str) -> str:
    found = element.find(path, NS)
    assert found is not None and found.text is not None, path
    return found.text


def test_box_survey_exports_one_kmz_per_flight_with_every_photo(planned: Path, tmp_path: Path) -> None:
    done = cli("export", str(planned / "survey.json"), "-o", str(tmp_path), "--format", "wpml")
    assert done.returncode == 0, done.stderr
    plans = sorted((planned / "plans").glob("flight-*.plan"))
    kmzs = sorted((tmp_path / "wpml").glob("*.kmz"))
    assert [p.stem for p in kmzs] == [p.stem for p in plans] and len(kmzs) >= 1

    data = json.loads((planned / "survey.json").read_text())
    photos = {i["id"]: i for m in data["missions"] for i in m["items"] if i["kind"] == "photo"}
    takeoff = data["takeoff"]
    seen: list[str] = []
    for kmz, plan in zip(kmzs, plans, strict=True):
        template, waylines = read_kmz(kmz)
        for root in (template, waylines):
            assert root.tag == "{http://www.opengis.net/kml/2.2}kml"
            config = root.find("kml:Document/wpml:missionConfig", NS)
            assert config is not None
            assert text(config, "wpml:droneInfo/wpml:droneEnumValue") == "77"  # Mavic 3 Enterprise
            assert text(config, "wpml:payloadInfo/wpml:payloadEnumValue") == "66"
            assert text(config, "wpml:finishAction") == "autoLand"
        assert text(template, "kml:Document/kml:Folder/wpml:templateType") == "waypoint"
        assert text(template, "kml:Document/kml:Folder/wpml:waylineCoordinateSysParam/wpml:heightMode") == (
            "relativeToStartPoint"
        )
        folder = waylines.find("kml:Document/kml:Folder", NS)
        assert folder is not None
        assert text(folder, "wpml:executeHeightMode") == "relativeToStartPoint"
        placemarks = folder.findall("kml:Placemark", NS)

        # one waypoint per take-off/waypoint item of the flight's .plan (the landing is autoLand)
        items = json.loads(plan.read_text())["mission"]["items"]
        nav = [i for i in items if i["command"] in (TAKEOFF, WAYPOINT)]
        assert len(placemarks) == len(nav)
        assert [int(text(p, "wpml:index")) for p in placemarks] == list(range(len(placemarks)))
        assert len(template.findall("kml:Document/kml:Folder/kml:Placemark", NS)) == len(placemarks)
        for placemark, item in zip(placemarks, nav, strict=True):
            lon, lat = (float(v) for v in text(placemark, "kml:Point/kml:coordinates").split(",")[:2])
            assert (lat, lon) == pytest.approx((item["params"][4], item["params"][5]), abs=1e-7)
            assert float(text(placemark, "wpml:executeHeight")) == pytest.approx(item["params"][6], abs=0.01)
        # starts and ends straight above the take-off point
        for end in (placemarks[0], placemarks[-1]):
            lon, lat = (float(v) for v in text(end, "kml:Point/kml:coordinates").split(",")[:2])
            assert (lat, lon) == pytest.approx((takeoff["latitude_deg"], takeoff["longitude_deg"]), abs=1e-7)

        for placemark in placemarks:
            funcs = [
                a.text for a in placemark.findall("wpml:actionGroup/wpml:action/wpml:actionActuatorFunc", NS)
            ]
            if "takePhoto" not in funcs:
                continue
            assert funcs[0] == "gimbalRotate" and funcs[-1] == "takePhoto"
            assert (
                text(placemark, "wpml:actionGroup/wpml:actionTrigger/wpml:actionTriggerType") == "reachPoint"
            )
            photo_id = text(
                placemark, "wpml:actionGroup/wpml:action/wpml:actionActuatorFuncParam/wpml:fileSuffix"
            )
            pose = photos[photo_id]
            seen.append(photo_id)
            lon, lat = (float(v) for v in text(placemark, "kml:Point/kml:coordinates").split(",")[:2])
            assert (lat, lon) == pytest.approx((pose["latitude_deg"], pose["longitude_deg"]), abs=1e-7)
            assert float(text(placemark, "wpml:executeHeight")) == pytest.approx(
                pose["relative_altitude_m"], abs=0.01
            )
            heading = float(text(placemark, "wpml:waypointHeadingParam/wpml:waypointHeadingAngle"))
            assert -180.0 <= heading <= 180.0
            assert math.isclose((heading - pose["heading_deg"] + 540.0) % 360.0, 180.0, abs_tol=1e-3)
            pitch = text(placemark, ".//wpml:gimbalPitchRotateAngle")
            assert float(pitch) == pytest.approx(pose["gimbal_pitch_deg"], abs=1e-4)
    assert sorted(seen) == sorted(photos) and len(seen) == len(set(seen))


def test_speed_beyond_wpml_is_refused_in_one_line_and_nothing_written(planned: Path, tmp_path: Path) -> None:
    data = json.loads((planned / "survey.json").read_text())
    data["drone"]["cruise_speed_m_s"] = 20.0  # the survey model allows 25 m/s; WPML stops at 15
    fast = tmp_path / "fast.json"
    fast.write_text(json.dumps(data))
    done = cli("export", str(fast), "-o", str(tmp_path / "out"), "--format", "wpml")
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert "drone.cruise_speed_m_s" in done.stderr and "20" in done.stderr
    assert not (tmp_path / "out" / "wpml").exists() and not (tmp_path / "out" / "survey.json").exists()


def test_waypoint_count_over_the_aircraft_limit_is_refused(tmp_path: Path) -> None:
    long = survey([mission("w1", 4.0, [0.4 * k for k in range(300)])])
    long = long.model_copy(update={"drone": long.drone.model_copy(update={"max_mission_items": 2000})})
    [flight] = split_survey(long)
    assert len(flight.photo_ids) == 300
    path = tmp_path / "long.json"
    path.write_text(long.model_dump_json())
    done = cli(
        "export", str(path), "-o", str(tmp_path / "out"), "--format", "wpml", "--wpml-drone", "mini4pro"
    )
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "flight 01" in done.stderr and "200" in done.stderr
    # the same survey fits an enterprise aircraft's wayline
    done = cli("export", str(path), "-o", str(tmp_path / "ok"), "--format", "wpml", "--wpml-drone", "m30")
    assert done.returncode == 0, done.stderr
    _, waylines = read_kmz(tmp_path / "ok" / "wpml" / "flight-01.kmz")
    assert text(waylines, "kml:Document/wpml:missionConfig/wpml:droneInfo/wpml:droneEnumValue") == "67"
    actions = waylines.findall(".//wpml:actionActuatorFunc", NS)
    assert sum(a.text == "takePhoto" for a in actions) == 300


def test_gimbal_pitch_outside_the_aircraft_range_names_the_waypoint(tmp_path: Path) -> None:
    wall = mission("w1", 4.0, [0.0, 8.0, 16.0])
    down = [i.model_copy(update={"gimbal_pitch_deg": -90.0}) for i in wall.items]
    nadir = survey([wall.model_copy(update={"items": down})])
    [flight] = split_survey(nadir)
    narrow = WpmlDrone("a camera tilting -60..0", 77, 0, 66, (-60.0, 0.0))
    with pytest.raises(InputError, match=r"waypoint \d+.*gimbal pitch -90 deg is outside .* -60 to 0 deg"):
        write_kmz(flight, nadir, tmp_path / "f.kmz", narrow)
    assert not (tmp_path / "f.kmz").exists()


def test_unknown_wpml_aircraft_is_an_input_error(tmp_path: Path) -> None:
    box = survey([mission("w1", 4.0, [0.0, 8.0])])
    with pytest.raises(InputError, match="unknown WPML aircraft 'phantom'"):
        write_outputs(box, tmp_path, formats=["wpml"], wpml_drone="phantom")


def test_a_photo_needing_gimbal_yaw_is_refused_not_written_wrong(tmp_path: Path) -> None:
    wall = mission("w1", 4.0, [0.0, 8.0, 16.0])
    turned = [i.model_copy(update={"gimbal_yaw_deg": 30.0}) if i.kind == "photo" else i for i in wall.items]
    side = survey([wall.model_copy(update={"items": turned})])
    [flight] = split_survey(side)
    with pytest.raises(InputError, match=r"flight 01 waypoint \d+: gimbal yaw 30 deg"):
        write_kmz(flight, side, tmp_path / "f.kmz", WPML_DRONES["m3e"])
    assert not (tmp_path / "f.kmz").exists()
