"""The executor's pure parts: phase selection, journal, geotags, safe way home, preflight, hub, upload."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sqlite3
from pathlib import Path

import pytest
from executor_fixtures import make_survey, run_async

import executor
from executor.abort import remainder_items, safe_home_items
from executor.attribution import PhotoSlot
from executor.control import Hub
from executor.flight import Inputs, Phase, select_phase
from executor.geotags import export_all, geo_txt_lines, quaternion_to_euler_deg
from executor.journal import Journal
from executor.link import PxMode, Snapshot, decode_px4_mode
from executor.precision import CaptureGate, PoseTolerance, ShutterLag
from executor.preflight import check_battery, check_fence_and_altitude, check_vehicle
from executor.settings import load_settings
from executor.timing import remaining_time_s
from executor.upload import items_match, to_mavsdk
from missions.errors import FlightError, InputError, SafetyError, SurveyFileError
from missions.geodesy import LocalFrame
from missions.geotag import Geotag
from missions.mavlink_items import Command, flight_items
from missions.model import Survey
from missions.split import split_survey


def test_public_names() -> None:
    assert sorted(executor.__all__) == executor.__all__
    for name in executor.__all__:
        assert hasattr(executor, name), name


# -- phase selection -------------------------------------------------------------------------
AIR = {"armed": True, "in_air": True, "link_alive": True}


@pytest.mark.parametrize(
    ("phase", "inputs", "expected"),
    [
        (Phase.PREFLIGHT, Inputs(**AIR, gate_done=False), Phase.PREFLIGHT),
        (Phase.PREFLIGHT, Inputs(**AIR, gate_done=True), Phase.UPLOADING),
        (Phase.UPLOADING, Inputs(**AIR, gate_done=True), Phase.ARMING),
        (Phase.ARMING, Inputs(**AIR, gate_done=True), Phase.STARTING),
        (Phase.STARTING, Inputs(**AIR, gate_done=True), Phase.SURVEYING),
        (Phase.STARTING, Inputs(**AIR, command="abort"), Phase.RETURNING),
        (Phase.SURVEYING, Inputs(**AIR), Phase.SURVEYING),
        (Phase.SURVEYING, Inputs(**AIR, command="pause"), Phase.PAUSED),
        (Phase.SURVEYING, Inputs(**AIR, command="resume"), Phase.SURVEYING),
        (Phase.SURVEYING, Inputs(**AIR, command="abort"), Phase.RETURNING),
        (Phase.SURVEYING, Inputs(**AIR, low_battery=True), Phase.RETURNING),
        (Phase.SURVEYING, Inputs(**AIR, autopilot_mode=PxMode.RTL), Phase.RETURNING),
        (Phase.SURVEYING, Inputs(**AIR, autopilot_mode=PxMode.HOLD), Phase.PAUSED),
        (Phase.PAUSED, Inputs(**AIR, command="resume"), Phase.SURVEYING),
        (Phase.PAUSED, Inputs(**AIR, command="pause"), Phase.PAUSED),
        (Phase.PAUSED, Inputs(**AIR, low_battery=True), Phase.RETURNING),
        (Phase.RETURNING, Inputs(**AIR, command="resume"), Phase.RETURNING),
        (Phase.RETURNING, Inputs(armed=False, in_air=False, link_alive=True), Phase.LANDED),
        (Phase.SURVEYING, Inputs(armed=False, in_air=False, link_alive=True), Phase.LANDED),
        # PX4 run 3's phantom flight: on the ground, disarmed, but it never left the ground in this
        # flight (a stale heartbeat from the last one): not landed, not over
        (
            Phase.SURVEYING,
            Inputs(armed=False, in_air=False, link_alive=True, left_ground=False),
            Phase.SURVEYING,
        ),
        (Phase.SURVEYING, Inputs(**AIR, stalled=True), Phase.RETURNING),
        # link down: nothing is selected, whatever the stale telemetry says
        (
            Phase.SURVEYING,
            Inputs(armed=False, in_air=False, link_alive=False, command="abort"),
            Phase.SURVEYING,
        ),
        (Phase.PAUSED, Inputs(armed=True, in_air=True, link_alive=False, low_battery=True), Phase.PAUSED),
    ],
)
def test_select_phase(phase: Phase, inputs: Inputs, expected: Phase) -> None:
    assert select_phase(phase, inputs) is expected


def test_px4_modes_decode_like_px4() -> None:
    assert decode_px4_mode(50593792) is PxMode.HOLD  # recorded from PX4 SITL
    assert decode_px4_mode((4 << 16) | (4 << 24)) is PxMode.MISSION
    assert decode_px4_mode((4 << 16) | (5 << 24)) is PxMode.RTL
    assert decode_px4_mode((4 << 16) | (6 << 24)) is PxMode.LAND
    assert decode_px4_mode(3 << 16) is PxMode.MANUAL
    assert decode_px4_mode(0) is PxMode.UNKNOWN


# -- journal ---------------------------------------------------------------------------------
def _tag(photo: str, number: int, flight: int = 1) -> Geotag:
    return Geotag(
        photo_id=photo,
        image_number=number,
        file_name=f"IMG_{number:04d}.JPG",
        flight=flight,
        utc="2026-01-01T00:00:00.000Z",
        latitude_deg=47.0 + number * 1e-5,
        longitude_deg=8.0,
        altitude_amsl_m=500.0,
        relative_altitude_m=10.0,
        camera_yaw_deg=90.0,
        camera_pitch_deg=-10.0,
        camera_roll_deg=0.0,
        x_m=1.0,
        y_m=2.0,
        z_m=10.0,
    )


def test_journal_keeps_one_geotag_per_photo_across_reopen(tmp_path: Path) -> None:
    with Journal.create(tmp_path, survey_json="{}", survey_name="s") as j:
        n = j.start_flight(["a", "b"], [{"seq": 0}], "{}")
        assert j.record_geotag(_tag("a", 1))
        assert not j.record_geotag(_tag("a", 2))  # PX4's re-trigger: refused
        j.record_miss("b", n, "no confirmation")
        assert j.open_flight() is not None
    with Journal.open(tmp_path) as j:
        assert [t.photo_id for t in j.geotags()] == ["a"]
        assert j.done_ids() == {"a"}
        assert j.done_ids(give_up_after=1) == {"a", "b"}
        assert j.done_ids(give_up_after=2) == {"a"}
        j.add_upload(1, [{"seq": 0}, {"seq": 1}])
        number, uploads, _ = j.open_flight()  # type: ignore[misc]
        assert number == 1 and [len(u) for u in uploads] == [1, 2]
        j.end_flight(1, "completed")
        assert j.open_flight() is None
    mode = sqlite3.connect(tmp_path / "journal.sqlite").execute("PRAGMA journal_mode").fetchone()[0]
    assert mode == "wal"


def test_journal_refuses_to_overwrite_and_bad_dirs(tmp_path: Path) -> None:
    Journal.create(tmp_path, survey_json="{}", survey_name="s").close()
    with pytest.raises(SurveyFileError, match="already exists"):
        Journal.create(tmp_path, survey_json="{}", survey_name="s")
    with pytest.raises(SurveyFileError, match="not a run directory"):
        Journal.open(tmp_path / "nowhere")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "journal.sqlite").write_bytes(b"not a database at all" * 100)
    with pytest.raises(SurveyFileError, match="unreadable"):
        Journal.open(tmp_path / "junk")


# -- geotags ---------------------------------------------------------------------------------
def test_geo_txt_and_csv(tmp_path: Path) -> None:
    tags = [_tag("a", 1), _tag("b", 2)]
    paths = export_all(tags, tmp_path)
    lines = paths["geo.txt"].read_text().splitlines()
    assert lines[0] == "EPSG:4326"
    assert lines == geo_txt_lines(tags)
    name, lon, lat, alt, yaw, pitch, roll = lines[2].split()
    assert name == "IMG_0002.JPG" and float(lon) == 8.0 and math.isclose(float(lat), 47.00002)
    assert (float(alt), float(yaw), float(pitch), float(roll)) == (500.0, 90.0, -10.0, 0.0)
    with paths["geotags.csv"].open() as handle:
        rows = list(csv.DictReader(handle))
    assert [r["photo_id"] for r in rows] == ["a", "b"]
    assert paths["colmap_priors.txt"].read_text().splitlines()[0] == "IMG_0001.JPG 1.000 2.000 10.000"


def test_quaternion_euler_round_trip() -> None:
    import numpy as np
    from scipy.spatial.transform import Rotation

    for roll, pitch, yaw in [(0, -30, 90), (5, -89, 200), (0, 0, 359)]:
        x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll], degrees=True).as_quat()
        got = quaternion_to_euler_deg([w, x, y, z])
        assert np.allclose(got[:2], (roll, pitch), atol=1e-6)
        assert math.isclose((got[2] - yaw + 180) % 360 - 180, 0.0, abs_tol=1e-6)


# -- safe way home, remainder -------------------------------------------------------------------
def _raw(survey: Survey) -> list:
    flight = split_survey(survey, survey.drone)[0]
    return flight_items(flight, cruise_speed_m_s=survey.drone.cruise_speed_m_s)


def test_safe_way_home_retraces_flown_positions() -> None:
    raw = _raw(make_survey())
    positions = [it for it in raw if it.is_position]
    last = positions[5].seq
    home = safe_home_items(raw, last)
    home_pos = [(it.x, it.y, it.z) for it in home if it.command == Command.NAV_WAYPOINT]
    assert home_pos == [(it.x, it.y, it.z) for it in reversed(positions[:6])]
    assert home[-1].command == Command.NAV_LAND and (home[-1].x, home[-1].y) == (raw[0].x, raw[0].y)
    assert not any(it.command in (Command.IMAGE_START_CAPTURE, Command.NAV_TAKEOFF) for it in home)
    assert [it.seq for it in home] == list(range(len(home)))


def test_remainder_resends_gimbal_and_keeps_photo_ids() -> None:
    raw = _raw(make_survey())
    photo_wps = [it for it in raw if it.command == Command.NAV_WAYPOINT and it.photo_id]
    target = photo_wps[3]
    rest = remainder_items(raw, target.seq)
    assert [it.command for it in rest[:3]] == [
        Command.DO_CHANGE_SPEED,
        Command.DO_GIMBAL_MANAGER_CONFIGURE,
        Command.DO_GIMBAL_MANAGER_PITCHYAW,
    ]
    assert rest[3].photo_id == target.photo_id and rest[3].x == target.x
    assert [it.photo_id for it in rest if it.command == Command.IMAGE_START_CAPTURE] == [
        it.photo_id for it in raw[target.seq :] if it.command == Command.IMAGE_START_CAPTURE
    ]
    with pytest.raises(ValueError, match="not a position item"):
        remainder_items(raw, target.seq + 1)


def test_remaining_time_shrinks_along_the_flight() -> None:
    survey = make_survey()
    raw = _raw(survey)
    snap = Snapshot(latitude_deg=raw[0].x, longitude_deg=raw[0].y, relative_altitude_m=0.0)
    times = [remaining_time_s(raw, it.seq, snap, survey) for it in raw if it.is_position]
    assert times[0] > times[len(times) // 2] > 0
    flight = split_survey(survey, survey.drone)[0]
    assert 0.4 * flight.estimated_time_s < times[0] < 1.6 * flight.estimated_time_s


# -- preflight -----------------------------------------------------------------------------------
def test_preflight_refuses_fence_altitude_battery_and_position() -> None:
    survey = make_survey(fence_half_m=40.0)
    raw = _raw(survey)
    assert check_fence_and_altitude(survey, raw) == pytest.approx(6.0)
    tight = make_survey(fence_half_m=10.0)  # the path at 13 m leaves this fence
    with pytest.raises(SafetyError, match="outside the geofence"):
        check_fence_and_altitude(tight, _raw(tight))
    k = next(it.seq for it in raw if it.command == Command.NAV_WAYPOINT)
    high = [*raw[:k], raw[k].model_copy(update={"z": 500.0}), *raw[k + 1 :]]
    with pytest.raises(SafetyError, match="above the altitude limit"):
        check_fence_and_altitude(survey, high)
    flight = split_survey(survey, survey.drone)[0]
    with pytest.raises(FlightError, match="swap the battery"):
        check_battery(flight, survey, 0.3)
    assert check_battery(flight, survey, 1.0) < 1.0
    near = Snapshot(latitude_deg=survey.takeoff.latitude_deg, longitude_deg=survey.takeoff.longitude_deg)
    assert check_vehicle(survey, near) < 0.01
    far = Snapshot(
        latitude_deg=survey.takeoff.latitude_deg + 0.001, longitude_deg=survey.takeoff.longitude_deg
    )
    with pytest.raises(SafetyError, match="from the planned take-off point"):
        check_vehicle(survey, far)
    with pytest.raises(FlightError, match="no global position"):
        check_vehicle(survey, Snapshot())


# -- hub -----------------------------------------------------------------------------------------
def test_hub_refuses_garbage_unauthorised_and_unsafe_commands() -> None:
    hub = Hub(token="t0k")
    hub.set_phase("surveying")
    for garbage in (b"", b"{", b"[1,2]", b'{"command": "self-destruct", "token": "t0k"}', b"\xff\xfe"):
        reply = hub.submit_raw(garbage)
        assert not reply.accepted and reply.error and reply.error.startswith("invalid command")
    assert "unauthorised" in (hub.submit_raw(b'{"command": "pause"}').error or "")
    assert "unauthorised" in (hub.submit_raw(b'{"command": "pause", "token": "nope"}').error or "")
    assert not hub.submit_raw(b'{"command": "continue", "token": "t0k"}').accepted  # not while flying
    assert hub.take({"pause", "continue"}) is None
    ok = hub.submit_raw(b'{"command": "pause", "token": "t0k", "id": "9"}')
    assert ok.accepted and ok.id == "9"
    cmd = hub.take({"pause"})
    assert cmd is not None and cmd.command == "pause"


# -- upload conversion -----------------------------------------------------------------------------
def test_to_mavsdk_scales_positions_and_frames() -> None:
    raw = _raw(make_survey())
    items = to_mavsdk(raw)
    wp = next(i for i, r in zip(items, raw, strict=True) if r.command == Command.NAV_WAYPOINT)
    src = raw[wp.seq]
    assert wp.frame == 6 and wp.x == round(src.x * 1e7) and wp.y == round(src.y * 1e7)
    pitchyaw = next(i for i in items if i.command == Command.DO_GIMBAL_MANAGER_PITCHYAW)
    assert pitchyaw.frame == 2 and math.isnan(pitchyaw.param3)
    assert items_match(items, items) is None
    changed = to_mavsdk([*raw[:2], raw[2].model_copy(update={"param1": 99.0}), *raw[3:]])
    assert "param1" in (items_match(items, changed) or "")
    assert "holds" in (items_match(items, items[:-1]) or "")


def test_settings_validation_names_the_field(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="camera_miss"):
        load_settings(None, camera_miss="sometimes")
    cfg = tmp_path / "c.yaml"
    cfg.write_text("vehicle_id: dr2\nauto_continue: true\n")
    s = load_settings(cfg)
    assert s.vehicle_id == "dr2" and s.auto_continue
    with pytest.raises(InputError, match="mqtt"):
        load_settings(None, mqtt="http://x").mqtt_broker()


@run_async
async def test_console_prompt_enter_means_continue_only_when_waiting() -> None:
    import asyncio
    import io

    from executor.control import start_console_prompt

    hub = Hub()
    hub.set_phase("surveying")
    start_console_prompt(hub, io.StringIO("\n"))
    await asyncio.sleep(0.2)
    assert hub.take({"continue"}) is None  # refused while flying
    hub.set_phase("swap_wait")
    start_console_prompt(hub, io.StringIO("\n"))
    for _ in range(50):
        if (cmd := hub.take({"continue"})) is not None:
            break
        await asyncio.sleep(0.02)
    assert cmd is not None and cmd.command == "continue"


def test_docstring_examples_run() -> None:
    import doctest
    import importlib

    names = (
        "abort",
        "attribution",
        "control",
        "flight",
        "flight_state",
        "precision",
        "geotags",
        "journal",
        "link",
        "mavsdk_log",
        "messages",
        "settings",
        "api",
        "watchdog",
    )
    for name in names:
        module = importlib.import_module(f"executor.{name}")
        result = doctest.testmod(module)
        assert result.failed == 0, name
        if name in ("abort", "attribution", "flight_state", "precision", "link", "geotags", "mavsdk_log", "watchdog"):
            assert result.attempted > 0, name


def test_captures_go_to_the_photo_by_sequence_and_3d_view_not_horizontal_distance() -> None:
    """PX4 run 3: wall layers share x and y; REACHED names the capture item after the hold; a
    capture may come just before or after that report. Each capture must find its own layer's pose."""
    from executor.attribution import CaptureView, match_capture, photo_slots
    from missions.mavlink_items import Command, RawItem

    raw: list[RawItem] = []
    layers = (4.5, 5.9)
    for z in layers:  # two layers, same x/y, one heading each
        for k, heading in enumerate((30.0, 120.0)):
            pid = f"z{z}-p{k}"
            lat = 47.0 + k * 0.00003
            raw.append(
                RawItem(
                    seq=len(raw),
                    frame=6,
                    command=Command.NAV_WAYPOINT,
                    x=lat,
                    y=8.0,
                    z=z,
                    param1=1.0,
                    param2=2.0,
                    param4=heading,
                    photo_id=pid,
                )
            )
            raw.append(RawItem(seq=len(raw), frame=2, command=Command.IMAGE_START_CAPTURE, photo_id=pid))
    slots = photo_slots(raw)
    captured: set[str] = set()
    done = -1
    for slot in slots:
        # 1.1 m below the pose (PX4 SITL: +-1.2 m), 1.5 m off, 10 deg off heading: still this pose
        view = CaptureView(
            slot.latitude_deg + 1.3e-5,
            slot.longitude_deg,
            slot.relative_altitude_m - 0.6,
            (slot.camera_yaw_deg or 0.0) + 10.0,
        )
        got = match_capture(slots, view, done_seq=done, captured=captured, pending=set())  # before REACHED
        assert got is not None and got.photo_id == slot.photo_id
        captured.add(got.photo_id)
        done = slot.capture_seq  # REACHED for the capture item after the hold
        again = match_capture(slots, view, done_seq=done, captured=captured, pending=set())  # a re-trigger
        assert again is not None and again.photo_id == slot.photo_id
    far = CaptureView(47.001, 8.0, 4.5, 30.0)
    assert match_capture(slots, far, done_seq=-1, captured=set(), pending=set()) is None


def _cli(*args: str, env: dict[str, str] | None = None) -> tuple[int, str]:
    import os
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "archcapture", *args],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, **(env or {})},
        stdin=subprocess.DEVNULL,
    )
    return done.returncode, done.stderr


def test_cli_bad_input_is_one_line_exit_2(tmp_path: Path, survey_file: Path) -> None:
    code, err = _cli("fly", str(tmp_path / "missing.json"), "--run-dir", str(tmp_path / "r1"))
    assert code == 2 and "missing.json" in err and "Traceback" not in err
    broken = tmp_path / "broken.json"
    broken.write_text(survey_file.read_text().replace('"max_altitude_m": 60.0', '"max_altitude_m": -1'))
    code, err = _cli("fly", str(broken), "--run-dir", str(tmp_path / "r2"))
    assert code == 2 and "max_altitude_m" in err and "Traceback" not in err
    code, err = _cli("fly", "--resume", str(tmp_path), "--connect", "udpin://0.0.0.0:9")
    assert code == 2 and "not a run directory" in err
    code, err = _cli("fly", str(survey_file), "--run-dir", str(tmp_path / "r3"), "--connect", "nonsense")
    assert code == 2 and "connect" in err and "Traceback" not in err
    code, err = _cli("fly", str(survey_file), "--run-dir", str(tmp_path / "r4"), "--mqtt", "http://x")
    assert code == 2 and "mqtt" in err


def test_cli_no_autopilot_is_exit_5(tmp_path: Path, survey_file: Path) -> None:
    from executor_fixtures import free_port

    port = free_port()
    code, err = _cli(
        "fly",
        str(survey_file),
        "--run-dir",
        str(tmp_path / "r"),
        "--connect",
        f"udpin://127.0.0.1:{port}",
        env={"ARCHCAPTURE_CONNECT_TIMEOUT_S": "1.5"},
    )
    assert code == 5 and "no autopilot answered" in err and "Traceback" not in err


def test_vehicle_limits_refuse_what_px4_would() -> None:
    from executor.preflight import VehicleLimits, check_vehicle_limits

    survey = make_survey()
    raw = _raw(survey)
    assert check_vehicle_limits(survey, raw, VehicleLimits()) == []
    with pytest.raises(SafetyError, match="GF_MAX_VER_DIST"):
        check_vehicle_limits(survey, raw, VehicleLimits(max_vertical_m=5.0))
    with pytest.raises(SafetyError, match="GF_MAX_HOR_DIST"):
        check_vehicle_limits(survey, raw, VehicleLimits(max_horizontal_m=20.0))
    # PX4 1.17 only warns about MIS_DIST_1WP ("Has no effect on mission validity"): a warning, no refusal
    warned = check_vehicle_limits(survey, raw, VehicleLimits(max_first_waypoint_m=1.0))
    assert len(warned) == 1 and "MIS_DIST_1WP" in warned[0]
    assert "MPC_XY_VEL_MAX" in check_vehicle_limits(survey, raw, VehicleLimits(max_speed_m_s=2.0))[0]


def _nadir_quaternion(heading_deg: float) -> list[float]:
    """MAVLink (w, x, y, z) of a camera looking straight down with its image top at a heading."""
    half_yaw, half_pitch = math.radians(heading_deg) / 2, math.radians(-90.0) / 2
    qz = (math.cos(half_yaw), 0.0, 0.0, math.sin(half_yaw))
    qy = (math.cos(half_pitch), 0.0, math.sin(half_pitch), 0.0)
    w1, x1, y1, z1 = qz
    w2, x2, y2, z2 = qy
    return [
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ]


@pytest.mark.parametrize("true_heading", [0.0, 93.0, 266.0, 359.0])
def test_nadir_capture_heading_comes_from_the_quaternion_not_lagging_telemetry(true_heading: float) -> None:
    """Roof photos: Euler yaw is degenerate at -90 deg pitch, and the telemetry heading lags a
    lawnmower turn; the image-top heading of q is exact (a 24 deg lag retook a roof photo for ever)."""
    from executor.flight_captures import _camera_attitude
    from executor.link import Snapshot

    lagging = Snapshot(heading_deg=(true_heading - 24.0) % 360.0)
    _, pitch, yaw = _camera_attitude(_nadir_quaternion(true_heading), lagging)
    assert pitch == pytest.approx(-90.0, abs=0.01)
    assert abs((yaw - true_heading + 180.0) % 360.0 - 180.0) < 0.01


@pytest.mark.parametrize("telemetry_gimbal_yaw", [-130.0, -90.0, 0.0, 60.0])
def test_an_oblique_capture_keeps_the_quaternions_earth_yaw_whatever_lagging_telemetry_says(
    telemetry_gimbal_yaw: float,
) -> None:
    """A wall photo taken at 270 deg while the heading telemetry still says 349 (a turn, read late
    under load) and the gimbal telemetry is stale: q is earth-frame on PX4 (CameraFeedback), so
    the geotag's yaw is q's 270, not the heading plus q's yaw (259 deg, seen in CI)."""
    from executor.flight_captures import _camera_attitude
    from executor.link import Snapshot
    from simulator.gimbal_camera import euler_to_quaternion

    q = [float(v) for v in euler_to_quaternion(0.0, math.radians(-10.0), math.radians(270.0))]
    lagging = Snapshot(heading_deg=349.0, gimbal_yaw_deg=telemetry_gimbal_yaw)
    _, pitch, yaw = _camera_attitude(q, lagging)
    assert pitch == pytest.approx(-10.0, abs=0.01)
    assert abs((yaw - 270.0 + 180.0) % 360.0 - 180.0) < 0.01


def test_one_position_read_before_its_reached_message_does_not_send_a_flight_home() -> None:
    """At the simulator's 20x a position read before MISSION_ITEM_REACHED puts the vehicle 10 m
    past a waypoint it has reached; one such sample must not count as a runaway (a flight in CI
    on 2 cores was sent home as stalled). A runaway that goes on (PX4 run 3) is still caught,
    once the confirmation window has passed."""
    from executor.watchdog import StallWatch

    watch = StallWatch(growth_m=5.0, min_s=30.0, confirm_s=2.0)
    assert watch.update(now=0.0, vehicle_s=0.0, target_seq=4, distance_m=12.0, leg_time_s=3.0) is None
    assert watch.update(now=0.4, vehicle_s=8.0, target_seq=4, distance_m=0.8, leg_time_s=3.0) is None
    assert watch.update(now=0.5, vehicle_s=10.0, target_seq=4, distance_m=10.0, leg_time_s=3.0) is None
    assert watch.update(now=0.6, vehicle_s=12.0, target_seq=5, distance_m=6.0, leg_time_s=3.0) is None
    for k in range(1, 30):  # a real runaway from item 5, at the wall's pace
        t = 0.1 * k
        why = watch.update(now=0.6 + t, vehicle_s=12.0 + t, target_seq=5, distance_m=6.0 + k, leg_time_s=30.0)
        if why is not None:
            break
    assert why is not None and why.startswith("moving away from item 5"), why
    first_away = 6  # 6 + k m is the first distance beyond the closest 6 m plus 5 m
    assert 2.0 <= 0.1 * (k - first_away) < 2.2, k


@pytest.mark.parametrize(("wall_per_vehicle_s", "limit_on"), [(0.05, "wall"), (3.0, "vehicle")])
def test_no_progress_needs_the_leg_overrun_on_the_executors_and_the_vehicles_clock(
    wall_per_vehicle_s: float, limit_on: str
) -> None:
    """The simulator at 20x (0.05 wall s per vehicle s) and PX4 SITL in lockstep on a loaded
    machine (3 wall s per vehicle s): an item not reached for 30 s counts as stalled only once 30 s
    have passed on both clocks, as they would for a real vehicle."""
    from executor.watchdog import StallWatch

    watch = StallWatch(growth_m=5.0, min_s=30.0, confirm_s=2.0)
    assert watch.update(now=0.0, vehicle_s=0.0, target_seq=3, distance_m=9.0, leg_time_s=4.0) is None
    stalled_at = None
    for k in range(1, 1000):  # 0.1 s steps of the slower clock
        slow = 0.1 * k
        if limit_on == "wall":
            wall, vehicle = slow, slow / wall_per_vehicle_s
        else:
            wall, vehicle = slow * wall_per_vehicle_s, slow
        if watch.update(now=wall, vehicle_s=vehicle, target_seq=3, distance_m=9.0, leg_time_s=4.0):
            stalled_at = (wall, vehicle)
            break
    assert stalled_at is not None
    slower = stalled_at[0] if limit_on == "wall" else stalled_at[1]
    assert 30.0 < slower < 30.5, stalled_at


def test_run_survey_json_keeps_the_site_file_relative(tmp_path: Path) -> None:
    """A run's survey.json names its site relative to the run folder (missions' writer), not absolute.

    Moving the runs and the site together (another machine, an archive) must keep the site found.
    """
    from executor.survey_run import SurveyRunner
    from missions.io import load_survey, save_survey

    site = tmp_path / "sites" / "box" / "site.yaml"
    site.parent.mkdir(parents=True)
    site.write_text("name: box\n", encoding="utf-8")
    planned = make_survey().model_copy(update={"site_file": str(site)})
    survey_path = save_survey(planned, tmp_path / "out" / "survey.json")
    survey = load_survey(survey_path)
    run_dir = tmp_path / "runs" / "r1"
    run_dir.mkdir(parents=True)
    runner = SurveyRunner(survey=survey, run_dir=run_dir, hub=Hub(), survey_path=survey_path)
    runner.close()
    written = (run_dir / "survey.json").read_text(encoding="utf-8")
    assert json.loads(written)["site_file"] == "../../sites/box/site.yaml"
    moved = tmp_path / "moved"
    moved.mkdir()
    (tmp_path / "runs").rename(moved / "runs")
    (tmp_path / "sites").rename(moved / "sites")
    assert load_survey(moved / "runs" / "r1" / "survey.json").site_path() == moved / "sites" / "box" / "site.yaml"


# -- photos where they were planned (executor.precision) -------------------------------------------
def _slot_and_frame() -> tuple[PhotoSlot, LocalFrame]:
    frame = LocalFrame(47.397742, 8.545594, 488.0)
    lat, lon = frame.to_wgs84(0.0, 0.0)
    slot = PhotoSlot("P0", waypoint_seq=3, capture_seq=4, latitude_deg=float(lat), longitude_deg=float(lon),
                     relative_altitude_m=10.0, camera_yaw_deg=0.0)  # fmt: skip
    return slot, frame


def _holding(frame: LocalFrame, *, north_m: float, north_m_s: float, age_s: float, now: float) -> Snapshot:
    """The vehicle ``north_m`` north of the pose, moving north at ``north_m_s``, its position ``age_s`` old."""
    lat, lon = frame.to_wgs84(0.0, north_m)
    return Snapshot(
        latitude_deg=float(lat), longitude_deg=float(lon), relative_altitude_m=10.0, heading_deg=0.0,
        ground_speed_m_s=abs(north_m_s), climb_rate_m_s=0.0, north_m_s=north_m_s, east_m_s=0.0,
        position_t=now - age_s, clock_rate=1.0, mission_current=3,
    )  # fmt: skip


def test_the_gate_shoots_where_the_vehicle_will_be_when_the_shutter_fires() -> None:
    """Gusts move a holding vehicle by decimetres a second: a sample 0.05 s old plus 0.2 s to the
    shutter is a quarter of a second of motion. 0.2 m short of the pose and closing at 0.4 m/s it
    will be 0.1 m off; 0.1 m off and leaving at 0.4 m/s it will be 0.2 m off. Judging the sample
    itself gets both wrong. Faster, or with a longer lag, the prediction is not trusted at all."""
    slot, frame = _slot_and_frame()
    now = 1000.0
    kwargs = {"now_s": now, "vehicle_s": 50.0, "hold_s": {3: 6.0}}
    closing = _holding(frame, north_m=-0.2, north_m_s=0.4, age_s=0.05, now=now)
    leaving = _holding(frame, north_m=0.1, north_m_s=0.4, age_s=0.05, now=now)
    shot = CaptureGate(PoseTolerance(shutter_lag_s=0.2)).due(closing, [slot], {3: 0.0}, **kwargs)
    assert shot is not None and shot.why == "pose" and abs(shot.ahead_s - 0.25) < 1e-9
    assert abs(shot.error.horizontal_m - 0.1) < 0.01  # where it will be at the shutter
    gate = CaptureGate(PoseTolerance(shutter_lag_s=0.2))
    assert gate.due(leaving, [slot], {3: 0.0}, **kwargs) is None
    assert gate.refused[3] == {"off": 1}
    # the same samples judged as they are (fresh, an instant shutter): both wrong
    now_samples = [dataclasses.replace(s, position_t=now) for s in (closing, leaving)]
    assert CaptureGate(PoseTolerance(shutter_lag_s=0.0)).due(now_samples[0], [slot], {3: 0.0}, **kwargs) is None
    assert CaptureGate(PoseTolerance(shutter_lag_s=0.0)).due(now_samples[1], [slot], {3: 0.0}, **kwargs) is not None
    # 0.4 m/s over a 0.65 s lag is 0.26 m of motion: no prediction is trusted that far
    slow_link = CaptureGate(PoseTolerance(shutter_lag_s=0.6))
    assert slow_link.due(closing, [slot], {3: 0.0}, **kwargs) is None
    assert slow_link.refused[3] == {"moving": 1}


def test_the_gate_waits_no_longer_than_its_limit_and_never_past_px4s_own_hold() -> None:
    """Off the pose for the whole wait, the photo is held at anew ("re-approach", a fresh upload:
    the wire's hold never grows) ``reapproaches`` times, then taken where the vehicle is ("hold
    over"); always before the wire's hold would make PX4 shoot by itself (2 s left for the pause)."""
    slot, frame = _slot_and_frame()
    tol = PoseTolerance()
    gate = CaptureGate(tol)
    off = _holding(frame, north_m=1.2, north_m_s=0.0, age_s=0.05, now=100.0)
    hold = {3: 1.0 + tol.expected_wait_s}  # a planned 1 s hold with the budgeted wait
    whys = []
    for upload in range(tol.reapproaches + 1):
        t0 = 100.0 * upload
        assert gate.due(off, [slot], {3: 0.0}, now_s=100.0, vehicle_s=t0 + 10.0, hold_s=hold) is None
        just_before = t0 + 10.0 + tol.max_wait_s
        assert gate.due(off, [slot], {3: 0.0}, now_s=100.0, vehicle_s=just_before, hold_s=hold) is None
        shot = gate.due(off, [slot], {3: 0.0}, now_s=100.0, vehicle_s=just_before + 1.0, hold_s=hold)
        assert shot is not None and shot.refused == {"off": 2}
        whys.append(shot.why)
        gate.reset()  # the re-approach's upload
    assert whys == ["re-approach"] * tol.reapproaches + ["hold over"]
    low_battery = CaptureGate(tol)  # no time for another hold: the photo is taken as it is
    assert low_battery.due(off, [slot], {3: 0.0}, now_s=100.0, vehicle_s=0.0, hold_s=hold) is None
    late = low_battery.due(
        off, [slot], {3: 0.0}, now_s=100.0, vehicle_s=13.0, hold_s=hold, may_reapproach=False
    )
    assert late is not None and late.why == "hold over"
    long_hold = CaptureGate(tol)
    assert long_hold.due(off, [slot], {3: 0.0}, now_s=100.0, vehicle_s=0.0, hold_s={3: 30.0}) is None
    last_moment = tol.unattended_hold_s - 2.0
    late = long_hold.due(off, [slot], {3: 0.0}, now_s=100.0, vehicle_s=last_moment, hold_s={3: 30.0})
    assert late is not None and late.why == "re-approach"


def test_the_shutter_lag_is_learned_from_the_captures_time_boot_ms() -> None:
    """The decision-to-shutter time is measured in the vehicle's clock per shot; a capture PX4 took
    by itself at the end of its hold (seconds later) is no measurement of it."""
    lag = ShutterLag(0.1)
    lag.shot_sent("P0", 100.0)
    lag.captured("P0", 100.5)
    assert abs(lag.seconds - (0.1 + lag.weight * 0.4)) < 1e-9
    lag.shot_sent("P1", 200.0)
    lag.captured("P1", 209.0)  # PX4's own shot after the hold
    lag.captured("P2", 300.0)  # never sent
    assert abs(lag.seconds - (0.1 + lag.weight * 0.4)) < 1e-9


def test_a_vehicle_pushed_about_by_a_long_gust_is_held_at_its_pose_anew_not_shot_moving() -> None:
    """A vehicle swinging through its pose at 1.1 m/s is refused for the whole wait, however long
    (a shot predicted along that velocity landed 0.42 m from its prediction late in a gust in the
    benchmark), and re-approached when the wait runs out; slowed to 0.5 m/s at the pose it is taken."""
    slot, frame = _slot_and_frame()
    swinging = _holding(frame, north_m=-0.1, north_m_s=1.1, age_s=0.0, now=100.0)
    gate = CaptureGate(PoseTolerance(shutter_lag_s=0.1))
    hold = {3: 1.0 + gate.tolerance.expected_wait_s}
    for t in (0.0, 5.0, 11.0, 12.5):
        assert gate.due(swinging, [slot], {3: 0.0}, now_s=100.0, vehicle_s=t, hold_s=hold) is None
    assert gate.refused[3] == {"moving": 4}
    again = gate.due(swinging, [slot], {3: 0.0}, now_s=100.0, vehicle_s=13.0, hold_s=hold)
    assert again is not None and again.why == "re-approach"
    gate.reset()
    settled = _holding(frame, north_m=-0.1, north_m_s=0.5, age_s=0.0, now=100.0)
    shot = gate.due(settled, [slot], {3: 0.0}, now_s=100.0, vehicle_s=20.0, hold_s=hold)
    assert shot is not None and shot.why == "pose"
    assert abs(shot.error.horizontal_m - 0.05) < 0.005  # where it will be at the shutter: 0.05 m on


def test_camera_images_take_a_geotag_recorded_without_its_event_as_geotagged(tmp_path: Path) -> None:
    """kill -9 between a geotag's row and its journal event; after the resume the same image, asked
    for again, was recorded a duplicate and camera_images.csv listed the geotagged image as one."""
    from executor.capture_accounting import camera_images
    from executor.journal import Journal
    from missions.geotag import Geotag

    journal = Journal.create(tmp_path / "run", survey_json="{}", survey_name="s")
    tag = Geotag(photo_id="w1", image_number=3, file_name="IMG_0003.JPG", image_index=2, flight=1,
                 utc="2026-01-01T00:00:00Z", latitude_deg=47.0, longitude_deg=8.0, altitude_amsl_m=510.0,
                 relative_altitude_m=20.0, camera_yaw_deg=90.0, camera_pitch_deg=-10.0, camera_roll_deg=0.0)  # fmt: skip
    assert journal.record_geotag(tag)
    journal.record_event("capture_duplicate", {"photo_id": "w1", "index": 2})
    rows = camera_images(journal)
    journal.close()
    assert [(r["image_index"], r["status"], r["photo_id"], r["file_name"]) for r in rows] == [
        (2, "geotag", "w1", "IMG_0003.JPG")
    ]


def test_a_vehicle_still_closing_on_its_pose_is_waited_for_while_the_wait_allows() -> None:
    """PX4 overshoots a photo waypoint and creeps back at a few centimetres a second (its velocity
    integrator; run1_flightA): 0.3 m past the pose after 7 s, coming back at 0.06 m/s, the widened
    tolerance (0.33 m by then) would take it there; it is waited for, since it reaches 0.15 m in
    about 2.5 s with 6 s of the wait left. With too little of the wait left it is taken at once, and
    a vehicle standing still 0.3 m off is taken too (waiting would not bring it closer)."""
    slot, frame = _slot_and_frame()
    hold = {3: 1.0 + PoseTolerance().expected_wait_s}
    creeping = _holding(frame, north_m=0.3, north_m_s=-0.06, age_s=0.0, now=100.0)
    standing = _holding(frame, north_m=0.3, north_m_s=0.0, age_s=0.0, now=100.0)
    whys = {}
    for name, snap, at in (("creeping", creeping, 7.0), ("late", creeping, 11.0), ("standing", standing, 7.0)):
        gate = CaptureGate(PoseTolerance(shutter_lag_s=0.1))
        assert gate.due(snap, [slot], {3: 0.0}, now_s=100.0, vehicle_s=0.0, hold_s=hold) is None  # arrived
        shot = gate.due(snap, [slot], {3: 0.0}, now_s=100.0, vehicle_s=at, hold_s=hold)
        whys[name] = shot.why if shot is not None else dict(gate.refused[3])
    assert whys == {"creeping": {"off": 1, "closing": 1}, "late": "pose", "standing": "pose"}, whys
