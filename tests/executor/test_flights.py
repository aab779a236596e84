"""Whole surveys flown by the real executor (mavsdk native binding) against the simulator over UDP.

The simulator behaves like PX4 SITL (FINDINGS.md): a start right after an upload is rejected,
PX4 repeats MISSION_ITEM_REACHED, the battery drains in flight and is swapped on the ground.
Its truth log says what really happened; every check compares the executor's journal with it.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import json
import math
import os
import random
import signal
import sqlite3
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import aiomqtt
import pytest
from executor_fixtures import Broker, angle_close, make_survey, run_async

from executor import run_survey
from executor.flight import FlightOptions
from executor.journal import Journal
from missions.errors import FlightError
from missions.geodesy import distance_m
from missions.geotag import Geotag
from missions.model import Survey
from simulator.testing import RunningSimulator, running_simulator

pytestmark = pytest.mark.timeout(180)

SPEED = 20.0
# PX4 1.17 defaults, which the simulator uses: what PX4 guarantees about a photo's pose and view.
MIS_YAW_ERR_DEG = 12.0
NAV_MC_ALT_RAD_M = 0.8
# Realistic conditions (issue 10): GNSS error drifting about 2 m, 5 m/s wind with gusts.
NOISE_M = 2.0
WIND = (4.0, 3.0)


@contextlib.contextmanager
def simulator_for(survey: Survey, **options: Any) -> Iterator[RunningSimulator]:
    """A simulator standing at the survey's take-off point with the survey's battery."""
    home = (survey.takeoff.latitude_deg, survey.takeoff.longitude_deg, survey.takeoff.altitude_amsl_m)
    options.setdefault("speed", SPEED)
    options.setdefault("battery_s", survey.drone.flight_time_s)
    with running_simulator(home=home, **options) as sim:
        yield sim


def write_survey(tmp_path: Path, survey: Survey) -> Path:
    path = tmp_path / "survey.json"
    path.write_text(survey.model_dump_json(indent=1), encoding="utf-8")
    return path


def fly_command(survey_file: Path | None, sim: RunningSimulator, run_dir: Path, *extra: str) -> list[str]:
    base = [sys.executable, "-m", "archcapture", "fly"]
    if survey_file is not None:
        base.append(str(survey_file))
    return [*base, "--connect", sim.connection_url, "--run-dir", str(run_dir), "--auto-continue", *extra]


def geotags(run_dir: Path) -> list[Geotag]:
    with Journal.open(run_dir) as journal:
        return journal.geotags()


def truth_captures(sim: RunningSimulator) -> list[dict[str, Any]]:
    return [r for r in sim.truth() if r["event"] == "capture"]


async def fault_after_captures(sim: RunningSimulator, captures: int, fault: dict[str, Any]) -> float:
    """Inject ``fault`` once the simulator has taken ``captures`` photos; the time it was sent."""
    while len(truth_captures(sim)) < captures:  # noqa: ASYNC110 (the simulator's truth log, polled)
        await asyncio.sleep(0.05)
    await asyncio.to_thread(sim.control, fault)
    return time.monotonic()


def assert_one_good_geotag_per_photo(
    survey: Survey, run_dir: Path, sim: RunningSimulator, noise_m: float = 0.0
) -> list[Geotag]:
    """Exactly one geotag per planned photo, each near its pose, each a real capture of the simulator."""
    tags = geotags(run_dir)
    ids = [t.photo_id for t in tags]
    assert sorted(ids) == sorted(survey.photo_ids), "missing or doubled photos"
    planned = {item.id: item for m in survey.missions for item in m.photos}
    truth = truth_captures(sim)
    for tag in tags:
        pose = planned[tag.photo_id]
        # PX4's guarantees at a photo: accepted inside the acceptance radius (then held on the pose),
        # within NAV_MC_ALT_RAD vertically, heading within MIS_YAW_ERR; reported positions carry the
        # GNSS drift on top when the flight has noise.
        assert tag.error_horizontal_m is not None, tag
        assert tag.error_horizontal_m < survey.drone.acceptance_radius_m + noise_m / 2, tag
        assert tag.mission_id == next(m.id for m in survey.missions if pose in m.items)
        assert abs(tag.relative_altitude_m - pose.relative_altitude_m) < NAV_MC_ALT_RAD_M + noise_m, tag
        assert angle_close(tag.camera_yaw_deg, pose.heading_deg + pose.gimbal_yaw_deg, MIS_YAW_ERR_DEG + 1), (
            tag
        )
        assert abs(tag.camera_pitch_deg - pose.gimbal_pitch_deg) < 5.0, tag
        same = [
            c
            for c in truth
            if abs(c["reported_lat"] - tag.latitude_deg) < 2e-7
            and abs(c["reported_lon"] - tag.longitude_deg) < 2e-7
        ]
        assert same, f"geotag {tag.photo_id} matches no capture of the simulator"
        assert angle_close(same[0]["camera_yaw"], tag.camera_yaw_deg, 5.0)
    return tags


def realistic(noise_m: float, seed: int = 1) -> dict[str, Any]:
    """Simulator options of a flight in realistic conditions (none for the ideal case)."""
    if noise_m == 0:
        return {}
    return {"gps_noise_m": noise_m, "wind": f"{WIND[0]},{WIND[1]}", "seed": seed}


@pytest.fixture(params=[0.0, NOISE_M], ids=["ideal", "gnss-drift-and-gusts"])
def noise_m(request: pytest.FixtureRequest) -> float:
    """Every flight test runs in ideal conditions and in 2 m GNSS drift with 5 m/s wind and gusts."""
    return float(request.param)


def test_multi_flight_survey_cli(tmp_path: Path, noise_m: float) -> None:
    """The whole survey over several batteries with automatic swaps; geo.txt for ODM; in ideal and
    in realistic conditions every planned photo is taken exactly once, at its pose and view."""
    survey = make_survey(levels=(6.0, 10.0), flight_time_s=200.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    with simulator_for(survey, **realistic(noise_m)) as sim:
        done = subprocess.run(
            fly_command(survey_file, sim, run_dir), capture_output=True, text=True, timeout=150
        )
        assert done.returncode == 0, done.stderr[-2000:]
        assert "geotags: 16 of 16 planned photos" in done.stdout
        tags = assert_one_good_geotag_per_photo(survey, run_dir, sim, noise_m)
        with Journal.open(run_dir) as journal:
            outcomes = journal.flight_outcomes()
            assert len(outcomes) >= 2 and all(o == "completed" for _, o in outcomes)
            assert len(journal.events("battery_swap")) == len(outcomes) - 1
        arms = [r for r in sim.truth() if r["event"] == "arm"]
        assert len(arms) >= len(outcomes)
    lines = (run_dir / "geo.txt").read_text().splitlines()
    assert lines[0] == "EPSG:4326" and len(lines) == len(tags) + 1
    for line, tag in zip(lines[1:], tags, strict=True):
        name, lon, lat, alt, _yaw, pitch, _roll = line.split()
        assert name == tag.file_name and abs(float(lon) - tag.longitude_deg) < 1e-8
        assert abs(float(lat) - tag.latitude_deg) < 1e-8 and abs(float(alt) - tag.altitude_amsl_m) < 1e-3
        assert abs(float(pitch) - tag.camera_pitch_deg) < 0.01
    assert (run_dir / "geotags.csv").read_text().count("\n") == len(tags) + 1


def _distance_3d_m(survey: Survey, tag: Geotag) -> float:
    """Geotag (the vehicle's estimate at the shutter) to its planned pose, in the plan's AMSL frame."""
    pose = next(item for m in survey.missions for item in m.photos if item.id == tag.photo_id)
    horizontal = distance_m(tag.latitude_deg, tag.longitude_deg, pose.latitude_deg, pose.longitude_deg)
    vertical = tag.altitude_amsl_m - (survey.takeoff.altitude_amsl_m + pose.relative_altitude_m)
    return math.hypot(horizontal, vertical)


@pytest.mark.timeout(420)  # in drift and gusts at 1x: a vehicle's own pace
def test_precise_capture_photographs_at_the_planned_pose(tmp_path: Path, noise_m: float) -> None:
    """Issue 19: with --precise-capture the shutter fires when the vehicle is at the planned pose,
    not when PX4's hold ends wherever gusts have pushed it (PX4's way: 1.04 m median in 2 m drift and
    5 m/s wind). Judged from the camera's own positions against the plan: in ideal conditions every
    photo within 0.3 m; with drift and gusts the median at most half PX4's 1.04 m (8 photos on a
    loaded machine; the issue's 0.3 m over 116 photos is bench_executor.py's to show), every photo
    taken at the pose (not because the wait ran out) within the issue's 0.8 m, and most taken at
    the pose (a long gust can outlast the wait: then the photo is taken where the vehicle is)."""
    survey = make_survey(levels=(6.0,), flight_time_s=400.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    # In drift and gusts at 1x, as the benchmark and a vehicle fly: the gate predicts the pose at the
    # shutter from the executor's wall-clock reaction, which fast time multiplies; at 2x on a loaded
    # machine (load 6 on 2 cores) one shot landed 0.82 m off, 0.44 m from its prediction.
    # System 2, as PX4 SITL instance 1: a message addressed to system 1 never left MAVSDK there.
    with simulator_for(survey, speed=1.0 if noise_m else 4.0, sysid=2, **realistic(noise_m, seed=4)) as sim:
        done = subprocess.run(
            fly_command(survey_file, sim, run_dir, "--precise-capture"),
            capture_output=True,
            text=True,
            timeout=400,
        )
        assert done.returncode == 0, done.stderr[-2000:]
        tags = assert_one_good_geotag_per_photo(survey, run_dir, sim, noise_m)
        # one image per photo: the executor's shot ends the hold past the mission's own capture
        # item, which would otherwise shoot the same photo again when the hold runs out
        assert len(truth_captures(sim)) == len(tags), [c.get("source") for c in truth_captures(sim)]
    errors = {tag.photo_id: _distance_3d_m(survey, tag) for tag in tags}
    with Journal.open(run_dir) as journal:
        why = {d["photo_id"]: d["why"] for _, _, d in journal.events("shutter")}
    assert set(why) == set(errors)  # every photo was the executor's own shot
    if noise_m == 0:
        assert max(errors.values()) <= 0.3, errors
        return
    assert statistics.median(errors.values()) <= 0.5, errors
    assert all(errors[p] <= 0.8 for p, w in why.items() if w == "pose"), (errors, why)
    assert sum(w == "pose" for w in why.values()) > len(why) / 2, why


@run_async
async def test_photos_keep_their_amsl_height_when_px4s_home_moves_in_flight(
    tmp_path: Path, noise_m: float
) -> None:
    """PX4 SITL: PX4's home altitude follows EKF2's height resets in flight (486.5-488.5 m within one
    flight, 488.0 m set at the ground), and items relative to home follow it: photos were up to 2.2 m
    off the plan in AMSL. With home aligned the waypoints fly AMSL, so after home moves by 2 m in
    the air every photo is still within PX4's altitude acceptance (NAV_MC_ALT_RAD 0.8 m) of its
    planned AMSL height, judged from the capture's own AMSL altitude (and, in ideal conditions, the
    simulator's true altitude)."""
    survey = make_survey(levels=(6.0,), flight_time_s=400.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    with simulator_for(survey, **realistic(noise_m)) as sim:

        shifter = asyncio.create_task(fault_after_captures(sim, 1, {"fault": "home_shift", "by": 2.0}))
        summary = await run_survey(
            survey_file, sim.connection_url, run_dir, auto_continue=True, console=False
        )
        await shifter
        assert summary.complete
        tags = assert_one_good_geotag_per_photo(survey, run_dir, sim, noise_m)
        truth = sim.truth()
    assert [r["by_m"] for r in truth if r["event"] == "home_shift"] == [2.0]
    takeoff = survey.takeoff.altitude_amsl_m
    planned = {it.id: takeoff + it.relative_altitude_m for m in survey.missions for it in m.photos}
    off = {t.photo_id: round(t.altitude_amsl_m - planned[t.photo_id], 2) for t in tags}
    assert all(abs(v) <= NAV_MC_ALT_RAD_M for v in off.values()), off
    if noise_m == 0:
        shots = [r for r in truth if r["event"] == "capture"]
        assert all(abs(r["alt_amsl"] - min(planned.values())) <= NAV_MC_ALT_RAD_M for r in shots), shots


def test_a_vehicle_left_in_mission_mode_is_no_proof_of_a_start_or_a_landing(tmp_path: Path, noise_m: float) -> None:
    """PX4 run 3: after 'Mission finished, landed' PX4 stays in MISSION mode, disarmed, and its armed
    flag shows only with a later heartbeat than the arm ack. A stale MISSION heartbeat once made
    'flight 2 started' and 'flight 2 landed (completed)' fall in the same second, and the run ended
    with PX4 armed and taking off, nobody watching. Here PX4's heartbeat lag is a full second and
    starts are never refused: every flight must really take off, fly and land, and only then count."""
    survey = make_survey(levels=(6.0, 10.0), flight_time_s=200.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    lagging = {"armed_lag_s": 1.0, "upload_window_s": 0, "params": {"COM_DISARM_PRFLT": 200}}
    with simulator_for(survey, **lagging, **realistic(noise_m)) as sim:
        done = subprocess.run(
            fly_command(survey_file, sim, run_dir), capture_output=True, text=True, timeout=150
        )
        assert done.returncode == 0, done.stderr[-2000:]
        assert_one_good_geotag_per_photo(survey, run_dir, sim, noise_m)
        truth = sim.truth()
        state = sim.state()
    with Journal.open(run_dir) as journal:
        outcomes = journal.flight_outcomes()
        photos = [d["photos"] for _, _, d in journal.events("landed") if "photos" in d]
    takeoffs = [r for r in truth if r["event"] == "takeoff"]
    assert len(outcomes) >= 2 and all(o == "completed" for _, o in outcomes), outcomes
    assert len(takeoffs) == len(outcomes) and all(n > 0 for n in photos), (takeoffs, photos)
    assert not state["armed"] and state["landed"]  # nobody left flying


def test_plan_outside_geofence_refused_before_takeoff(tmp_path: Path) -> None:
    survey = make_survey(fence_half_m=10.0)  # the 13 m path leaves the fence
    survey_file = write_survey(tmp_path, survey)
    with simulator_for(survey) as sim:
        done = subprocess.run(
            fly_command(survey_file, sim, tmp_path / "run"), capture_output=True, text=True, timeout=60
        )
        assert done.returncode == 4, done.stderr
        assert "outside the geofence" in done.stderr and "Traceback" not in done.stderr
        events = {r["event"] for r in sim.truth()}
        assert "mission_upload" not in events and "arm" not in events and "takeoff" not in events


@run_async
async def test_a_stalled_mission_is_detected_and_the_vehicle_flown_home(tmp_path: Path) -> None:
    """PX4 run 3: with too small an acceptance radius the vehicle overshoots a waypoint and creeps
    away for ever while the mission never advances. The executor notices, pauses, flies the safe
    way home and lands at the take-off point; the run ends with the vehicle disarmed on the ground."""
    base = make_survey(levels=(6.0,), flight_time_s=400.0)
    survey = base.model_copy(update={"drone": base.drone.model_copy(update={"acceptance_radius_m": 0.3})})
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    # 5 m/s wind blowing along the first leg (the access route runs north): PX4's overshoot
    with simulator_for(survey, wind="5.0,0.0") as sim:
        # each flight stalls somewhere; the run ends complete or after flights without progress
        with contextlib.suppress(FlightError):
            await run_survey(survey_file, sim.connection_url, run_dir, auto_continue=True, console=False)
        truth = sim.truth()
        state = sim.state()
    assert [r for r in truth if r["event"] == "runaway"], "the simulator did not overshoot"
    with Journal.open(run_dir) as journal:
        stalls = [d for _, _, d in journal.events("mission_stalled") if "reason" in d]
        outcomes = [o for _, o in journal.flight_outcomes()]
        uploads = [d["what"] for _, _, d in journal.events("uploaded")]
    assert stalls and outcomes.count("stalled") == len(stalls), (stalls, outcomes)
    assert sum(w.startswith("safe way home") for w in uploads) == len(stalls)
    landings = [r for r in truth if r["event"] == "landed"]
    assert len(landings) == len(outcomes)
    home = (survey.takeoff.latitude_deg, survey.takeoff.longitude_deg)
    for landing in landings:  # every time back at the take-off point, not where it ran off to
        assert distance_m(landing["lat"], landing["lon"], *home) < 3.0, landing
    assert not state["armed"] and state["landed"]
    assert not [r for r in truth if r["event"] == "mode" and "RTL" in json.dumps(r)]


@run_async
async def test_low_battery_return_and_resume(tmp_path: Path, noise_m: float) -> None:
    """The battery falls mid-flight: pause, safe way home, land, swap, re-split, nothing lost or doubled."""
    survey = make_survey(levels=(6.0, 10.0), flight_time_s=400.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    with simulator_for(survey, **realistic(noise_m)) as sim:

        async def drop_battery() -> None:
            while (
                not any(r["event"] == "capture" for r in sim.truth()[-200:]) or len(truth_captures(sim)) < 4
            ):
                await asyncio.sleep(0.1)
            await asyncio.to_thread(sim.control, {"fault": "battery_drop", "to": 0.45})

        dropper = asyncio.create_task(drop_battery())
        summary = await run_survey(
            survey_file, sim.connection_url, run_dir, auto_continue=True, console=False
        )
        await dropper
        assert summary.complete
        assert_one_good_geotag_per_photo(survey, run_dir, sim, noise_m)
        with Journal.open(run_dir) as journal:
            outcomes = [o for _, o in journal.flight_outcomes()]
            assert outcomes[0] == "low_battery" and outcomes[-1] == "completed"
            uploads = [d for _, _, d in journal.events("uploaded")]
            assert any(d["what"].startswith("safe way home") for d in uploads)
            retaken = sum(journal.misses().values())
            refused = [d for _, _, d in journal.events("capture_duplicate")]
            unmatched = [d for _, _, d in journal.events("capture_unmatched")]
        # No picture taken on the way home: every capture of the simulator has its geotag, or is
        # one the executor refused and retook (a shot caught mid-pause, off its planned view), or a
        # second shot of a pose it marked as such (the shutter at the pose racing PX4's hold end).
        extra = retaken + len(refused)
        assert len(survey.photo_ids) <= len(truth_captures(sim)) <= len(survey.photo_ids) + extra, (
            refused,
            unmatched,
            [(c["index"], c["source"]) for c in truth_captures(sim)],
        )
        assert not [r for r in sim.truth() if r["event"] == "mode" and "RTL" in json.dumps(r)]


def _survey_with_a_full_flight(min_fill: float = 0.97) -> Survey:
    """A two-level survey whose battery makes the splitter fill a flight to its budget."""
    from missions.split import split_survey

    for flight_time_s in range(150, 600, 5):
        survey = make_survey(levels=(6.0, 10.0), flight_time_s=float(flight_time_s))
        flights = split_survey(survey, survey.drone)
        if len(flights) >= 2 and max(f.estimated_time_s / f.budget_s for f in flights) >= min_fill:
            return survey
    raise AssertionError("no battery fills a flight to its budget")


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_a_full_flight_is_not_turned_home_while_it_takes_off(tmp_path: Path, seed: int) -> None:
    """A flight filled to the battery budget, in 2 m GNSS drift and gusts: on the ground and in the
    climb the rest of the flight still counts the whole take-off (arming, spool-up) while the battery
    already pays for it, and the drifting position adds a leg. The return-home check waits for the
    take-off to be reached (the pre-flight check has just judged the same battery), so the vehicle
    gets to its first photo instead of turning home at once, flight after flight."""
    survey = _survey_with_a_full_flight(min_fill=0.99)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    with simulator_for(survey, speed=2.0, **realistic(NOISE_M, seed=seed)) as sim:
        process = subprocess.Popen(
            fly_command(survey_file, sim, run_dir), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        try:
            deadline = time.monotonic() + 90
            while not truth_captures(sim) and process.poll() is None and time.monotonic() < deadline:
                time.sleep(0.1)
            photos = len(truth_captures(sim))
        finally:
            process.kill()
            _, err = process.communicate()
    with Journal.open(run_dir) as journal:
        turned = journal.events("low_battery")
    assert photos >= 1 and not turned, (turned, err.decode()[-1500:])


@run_async
async def test_flights_filled_to_the_budget_are_flown_without_turning_home(tmp_path: Path, noise_m: float) -> None:
    """The splitter fills flights up to flight_time x (1 - reserve): at take-off the battery is
    exactly 'rest plus reserve'. Such flights must be flown whole, not turned home at once and
    re-flown for ever (the in-flight check may spend part of the reserve on estimate error)."""
    survey = _survey_with_a_full_flight()
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    with simulator_for(survey, **realistic(noise_m)) as sim:
        summary = await run_survey(
            survey_file, sim.connection_url, run_dir, auto_continue=True, console=False
        )
        assert summary.complete
        assert_one_good_geotag_per_photo(survey, run_dir, sim, noise_m)
    with Journal.open(run_dir) as journal:
        outcomes = [o for _, o in journal.flight_outcomes()]
        assert outcomes and set(outcomes) == {"completed"}, outcomes
        assert not journal.events("low_battery")


def test_sigterm_mid_flight_stops_at_once_and_hands_the_armed_vehicle_over_explicitly(tmp_path: Path) -> None:
    """PX4 run 3: serve ignored SIGTERM for 25 s after swap_done, and a run once ended with PX4
    armed and nobody watching. A stop is quick, and an armed vehicle is handed over out loud."""
    survey = make_survey(levels=(6.0,), flight_time_s=400.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    with simulator_for(survey, speed=4.0) as sim:
        process = subprocess.Popen(
            fly_command(survey_file, sim, run_dir),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        deadline = time.monotonic() + 60
        while len(truth_captures(sim)) < 1 and time.monotonic() < deadline and process.poll() is None:
            time.sleep(0.05)
        stopped = time.monotonic()
        process.send_signal(signal.SIGTERM)
        output, _ = process.communicate(timeout=20)
        took = time.monotonic() - stopped
        assert sim.state()["armed"]
    assert took < 5.0, f"SIGTERM took {took:.1f} s"
    assert "handed over" in output and "ARMED in the air" in output, output[-2000:]
    with Journal.open(run_dir) as journal:
        assert [d for _, _, d in journal.events("handed_over") if d.get("in_air")]


def test_kill9_and_resume(tmp_path: Path, noise_m: float) -> None:
    """kill -9 of the executor at random moments (start-up, mid-flight, during the swap), then
    --resume each time, ideal and in GNSS drift and gusts: exactly one geotag per planned photo, none lost,
    none doubled. Once, the vehicle takes two photos while no executor listens: PX4 does not send
    them again by itself, so the resumed executor asks for them by image index."""
    survey = make_survey(levels=(6.0, 10.0), flight_time_s=200.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    rng = random.Random(5)
    # (captures the simulator must have taken, then a random extra delay): 0 = during start-up
    # (captures the simulator must have taken, then a random extra delay, captures taken while down)
    kill_after = [
        (0, rng.uniform(0.3, 1.5), 0),
        (3, rng.uniform(0.0, 0.4), 2),
        (9, rng.uniform(0.0, 0.4), 0),
        (12, rng.uniform(0.0, 0.4), 0),
    ]
    kills = 0
    ended_alone: list[str] = []  # attempts that ended before their kill: why, for the assertion
    # slower than the other tests, so that a restarted executor (2-6 s on a loaded machine: start-up,
    # connect, 1.5 s of telemetry) finds the vehicle still flying
    with simulator_for(survey, speed=5.0, **realistic(noise_m, seed=5)) as sim:
        command = fly_command(survey_file, sim, run_dir)
        for attempt, (captures, extra, while_down) in enumerate(kill_after):
            log = tmp_path / f"attempt{attempt}.log"
            with log.open("wb") as err:
                process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=err)
            deadline = time.monotonic() + 60
            while (
                len(truth_captures(sim)) < captures and process.poll() is None and time.monotonic() < deadline
            ):
                time.sleep(0.02)
            time.sleep(extra)
            if process.poll() is None:
                os.kill(process.pid, signal.SIGKILL)
                kills += 1
            else:
                ended_alone.append(f"attempt {attempt}: rc {process.returncode}: {log.read_text()[-1500:]}")
            process.wait()
            down_from = len(truth_captures(sim))
            while len(truth_captures(sim)) < down_from + while_down and time.monotonic() < deadline:
                time.sleep(0.02)
            if (run_dir / "journal.sqlite").exists():  # killed before it existed: start again
                command = fly_command(None, sim, run_dir, "--resume", str(run_dir))
        done = subprocess.run(command, capture_output=True, text=True, timeout=150)
        assert done.returncode == 0, done.stderr[-2000:]
        assert kills >= 3, ended_alone
        assert_one_good_geotag_per_photo(survey, run_dir, sim, noise_m)
        with Journal.open(run_dir) as journal:
            resumed = [d for _, _, d in journal.events("resume")]
            asked = {i for _, _, d in journal.events("captures_requested") for i in d["indices"]}
            tagged = {d.get("index") for _, _, d in journal.events("geotag") if "photo_id" in d}
        assert any(d["vehicle"] == "in the air" for d in resumed), resumed
        assert len(asked) >= 2 and asked <= tagged, (asked, tagged)  # recovered, not re-flown
    db = sqlite3.connect(run_dir / "journal.sqlite")
    assert db.execute("SELECT COUNT(*), COUNT(DISTINCT photo_id) FROM geotags").fetchone() == (16, 16)
    db.close()


def test_kill9_then_the_vehicle_lands_unattended_and_resume_recovers_its_captures(
    tmp_path: Path, noise_m: float
) -> None:
    """kill -9 mid-flight, the vehicle flies its mission on and lands with nobody listening: --resume
    asks for the images taken meanwhile by index and ties them to their photos before planning the
    rest, so nothing is flown again (the camera took exactly one image per photo)."""
    survey = make_survey(levels=(6.0,), flight_time_s=400.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    with simulator_for(survey, speed=8.0, **realistic(noise_m, seed=7)) as sim:
        process = subprocess.Popen(
            fly_command(survey_file, sim, run_dir), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        deadline = time.monotonic() + 60
        while len(truth_captures(sim)) < 2 and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        os.kill(process.pid, signal.SIGKILL)
        process.wait()
        while (sim.state()["armed"] or not sim.state()["landed"]) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not sim.state()["armed"], "the vehicle should have landed unattended"
        taken_while_down = len(truth_captures(sim))
        resume = fly_command(None, sim, run_dir, "--resume", str(run_dir))
        done = subprocess.run(resume, capture_output=True, text=True, timeout=150)
        assert done.returncode == 0, done.stderr[-2000:]
        assert_one_good_geotag_per_photo(survey, run_dir, sim, noise_m)
        assert len(truth_captures(sim)) == taken_while_down == len(survey.photo_ids)  # none re-flown
        with Journal.open(run_dir) as journal:
            resumed = [d for _, _, d in journal.events("resume")]
            asked = {i for _, _, d in journal.events("captures_requested") for i in d["indices"]}
        # every index asked for ends tied to a photo in the run's camera accounting (the kill lands as
        # the second capture arrives: its geotag may be written and its journal event not)
        with (run_dir / "camera_images.csv").open(newline="") as f:
            tagged = {int(r["image_index"]) for r in csv.DictReader(f) if r["status"] == "geotag"}
        assert resumed and resumed[0]["vehicle"] == "on the ground", resumed
        assert len(asked) >= 4 and asked <= tagged, (asked, tagged)


def _card_of(sim: RunningSimulator, folder: Path, first_number: int) -> dict[int, str]:
    """Every image the simulator's camera wrote, as small JPEGs numbered from ``first_number`` as a
    card does (its own numbering, not the executor's); camera index -> file name."""
    from PIL import Image

    folder.mkdir(parents=True)
    names = {}
    for record in truth_captures(sim):
        index = int(record["index"])
        names[index] = f"DSC{first_number + index:05d}.JPG"
        Image.new("RGB", (32, 24), (index % 255, 80, 160)).save(folder / names[index], quality=80)
    return names


def test_kill9_resume_accounts_for_every_camera_image_and_dataset_ties_every_file(
    tmp_path: Path, noise_m: float
) -> None:
    """Issue 19: kill -9 mid-flight while the camera goes on shooting, then --resume, with precise
    capture. Judged from the simulator's own record of every image its camera wrote: the geotags
    hold every planned photo once, each with the camera index of the image shot at it (the one whose
    reported position it carries), no index twice; camera_images.csv lists every index the camera
    used exactly once; and 'archcapture dataset' on a card numbered its own way ties every photo to
    the file the camera wrote at that photo."""
    survey = make_survey(levels=(6.0, 10.0), flight_time_s=400.0)  # precise capture waits for the pose: 250 s ran flat under drift
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    # 5x: a restarted executor (2-6 s on a loaded machine) still finds the vehicle in the air
    with simulator_for(survey, speed=5.0, **realistic(noise_m, seed=11)) as sim:
        process = subprocess.Popen(
            fly_command(survey_file, sim, run_dir, "--precise-capture"),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 90
        while len(truth_captures(sim)) < 3 and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert process.poll() is None, (run_dir / "executor.log").read_text()[-3000:]
        os.kill(process.pid, signal.SIGKILL)
        process.wait()
        while len(truth_captures(sim)) < 5 and time.monotonic() < deadline:  # two images while down
            time.sleep(0.02)
        resume = fly_command(None, sim, run_dir, "--resume", str(run_dir), "--precise-capture")
        done = subprocess.run(resume, capture_output=True, text=True, timeout=200)
        assert done.returncode == 0, done.stderr[-2000:]
        tags = assert_one_good_geotag_per_photo(survey, run_dir, sim, noise_m)
        truth = truth_captures(sim)
        card = _card_of(sim, tmp_path / "card" / "DCIM", first_number=117)
    shot_at = {
        tag.photo_id: next(
            int(r["index"])
            for r in truth
            if abs(r["reported_lat"] - tag.latitude_deg) < 2e-7
            and abs(r["reported_lon"] - tag.longitude_deg) < 2e-7
            # the levels share x, y; the geotag's height is the capture's AMSL `alt` (its
            # relative_alt is PX4's height over the ground, off the estimate by GNSS drift)
            and abs(r["reported_alt_amsl"] - tag.altitude_amsl_m) < 0.01
        )
        for tag in tags
    }
    assert {t.photo_id: t.image_index for t in tags} == shot_at  # each geotag names its own image
    assert len(set(shot_at.values())) == len(tags)  # no image counted twice
    with (run_dir / "camera_images.csv").open(newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    listed = [int(r["image_index"]) for r in rows]
    assert sorted(listed) == sorted(int(r["index"]) for r in truth)  # every image the camera wrote, once
    geotagged = {int(r["image_index"]): r["photo_id"] for r in rows if r["status"] == "geotag"}
    assert geotagged == {index: photo for photo, index in shot_at.items()}
    out = tmp_path / "project"
    report = subprocess.run(
        [sys.executable, "-m", "archcapture", "dataset", str(run_dir), str(tmp_path / "card"), "-o", str(out), "--json"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert report.returncode == 0, report.stderr
    pairs = {m["photo_id"]: m["image"] for m in json.loads(report.stdout)["matches"]}
    assert pairs == {photo: card[index] for photo, index in shot_at.items()}


@run_async
async def test_link_loss_10s_mid_flight(tmp_path: Path) -> None:
    """10 s without MAVLink in flight: logged, waited out, the survey completes."""
    survey = make_survey(levels=(6.0,), per_side=3, flight_time_s=600.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    with simulator_for(survey, speed=5.0) as sim:

        cutter = asyncio.create_task(fault_after_captures(sim, 2, {"fault": "link_drop", "seconds": 10}))
        summary = await run_survey(
            survey_file, sim.connection_url, run_dir, auto_continue=True, console=False
        )
        await cutter
        assert summary.complete
        assert_one_good_geotag_per_photo(survey, run_dir, sim)
        with Journal.open(run_dir) as journal:
            lost = journal.events("link_lost")
            restored = journal.events("link_restored")
            assert len(lost) >= 1 and len(restored) >= 1
            # lost is noticed after the 3 s heartbeat time-out, so about 7 s of the 10 s show
            assert 5.0 < restored[0][0] - lost[0][0] < 14.0


@run_async
async def test_a_vehicle_silent_for_longer_than_its_battery_ends_the_flight_with_one_line(tmp_path: Path) -> None:
    """The link dies in the air for good (on PX4 SITL its sensors stopped and its log with them):
    once the vehicle has been silent for longer than its battery could keep it up, the flight ends
    with a FlightError that says so and where it was last seen, in the journal too, instead of
    "waiting for touchdown" for ever. The limit is set short here; by default it is the charge at
    the last word times the battery's flight time, plus a minute."""
    survey = make_survey(levels=(6.0,), per_side=3, flight_time_s=600.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    limit_s = 8.0
    with simulator_for(survey, speed=5.0) as sim:

        cutter = asyncio.create_task(fault_after_captures(sim, 2, {"fault": "link_drop", "seconds": 3600}))
        with pytest.raises(FlightError, match="no word from the vehicle for") as raised:
            await asyncio.wait_for(
                run_survey(
                    survey_file,
                    sim.connection_url,
                    run_dir,
                    auto_continue=True,
                    console=False,
                    options=FlightOptions(silent_limit_s=limit_s),
                ),
                timeout=120.0,
            )
        ended = time.monotonic() - await cutter
    assert "last seen at 4" in raised.value.message and "--resume" in raised.value.message
    # not before the limit (counted from the last 1 Hz heartbeat, up to 1 s before the cut), nor long after
    assert limit_s - 1.0 <= ended < limit_s + 10.0
    with Journal.open(run_dir) as journal:
        [silent] = [d for _, _, d in journal.events("vehicle_silent") if "silent_s" in d]
        assert silent["silent_s"] >= limit_s


@run_async
async def test_link_lost_during_an_upload_is_waited_out_and_the_upload_done_again(tmp_path: Path) -> None:
    """The link goes down the moment the mission upload starts (mid-transfer): the executor waits,
    uploads again, verifies it, and flies; nothing is flown from a half-uploaded mission."""
    survey = make_survey(levels=(6.0,), flight_time_s=400.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    with simulator_for(survey, faults=["upload_link_drop:seconds=4"]) as sim:
        summary = await run_survey(
            survey_file, sim.connection_url, run_dir, auto_continue=True, console=False
        )
        assert summary.complete
        assert_one_good_geotag_per_photo(survey, run_dir, sim)
        truth = sim.truth()
    drops = [r for r in truth if r["event"] == "fault" and r.get("kind") == "upload_link_drop"]
    uploads = [r for r in truth if r["event"] == "mission_upload"]
    arms = [r for r in truth if r["event"] == "arm"]
    assert drops and arms and drops[0]["t"] < arms[0]["t"]  # the drop hit the first upload, before arming
    assert not uploads or uploads[-1]["t"] >= drops[0]["t"]


@run_async
async def test_an_autopilot_restarting_mid_flight_ends_the_flight_as_interrupted_and_the_rest_is_reflown(
    tmp_path: Path,
) -> None:
    """The vehicle reboots in the air (a SITL restart, a brown-out): the link goes silent and the
    autopilot comes back disarmed at home with its image index at 0. That flight is not 'completed';
    the photos it did not take are flown in the next one, each exactly once."""
    survey = make_survey(levels=(6.0,), flight_time_s=400.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    with simulator_for(survey) as sim:

        async def reboot_after_three_photos() -> None:
            while len(truth_captures(sim)) < 3:
                await asyncio.sleep(0.05)
            await asyncio.to_thread(sim.control, {"fault": "reboot", "seconds": 4})

        rebooter = asyncio.create_task(reboot_after_three_photos())
        summary = await run_survey(
            survey_file, sim.connection_url, run_dir, auto_continue=True, console=False
        )
        await rebooter
        assert summary.complete and summary.flights == 2
        assert_one_good_geotag_per_photo(survey, run_dir, sim)
    with Journal.open(run_dir) as journal:
        outcomes = [o for _, o in journal.flight_outcomes()]
        assert outcomes == ["interrupted", "completed"], outcomes
        assert journal.events("vehicle_restarted")


@run_async
async def test_camera_miss_is_retaken(tmp_path: Path) -> None:
    """A capture the camera never confirms is noticed in flight and retaken at once (pause, back to
    the pose, shoot, go on), not left for a later battery."""
    survey = make_survey(levels=(6.0,), flight_time_s=400.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    with simulator_for(survey, faults=["miss_capture:index=3"]) as sim:
        summary = await run_survey(
            survey_file, sim.connection_url, run_dir, auto_continue=True, console=False
        )
        assert summary.complete and summary.flights == 1
        assert_one_good_geotag_per_photo(survey, run_dir, sim)
        with Journal.open(run_dir) as journal:
            assert sum(journal.misses().values()) == 1
            retakes = [d for _, _, d in journal.events("retake")]
            assert len(retakes) == 1 and retakes[0]["photo_id"] == survey.photo_ids[3]


# -- operators over MQTT -------------------------------------------------------------------------
async def _mqtt_events(op: aiomqtt.Client, seen: list[dict[str, Any]]) -> None:
    async for message in op.messages:
        data = json.loads(message.payload)  # type: ignore[arg-type]
        seen.append({"topic": str(message.topic), **data})


@run_async
async def test_swap_waits_for_mqtt_continue_and_pause_resume(tmp_path: Path, broker: Broker, noise_m: float) -> None:
    """Without --auto-continue the swap waits for an authorised 'continue'; pause/resume mid-flight."""
    survey = make_survey(levels=(6.0, 10.0), flight_time_s=200.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    root = "archcapture/v1/d9"
    seen: list[dict[str, Any]] = []
    # The pack outlasts the survey's conservative 200 s: the flights are planned to the budget, and
    # a pause of a second (20 s simulated) would otherwise rightly send the vehicle home.
    with simulator_for(survey, battery_s=500.0, **realistic(noise_m)) as sim:
        async with aiomqtt.Client("127.0.0.1", broker.port, username="op", password="s3cret") as op:
            await op.subscribe(f"{root}/#", qos=1)
            listener = asyncio.create_task(_mqtt_events(op, seen))
            flying = asyncio.create_task(
                run_survey(
                    survey_file,
                    sim.connection_url,
                    run_dir,
                    broker.url,
                    vehicle_id="d9",
                    command_token="k",
                    console=False,
                    auto_continue=False,
                )
            )

            async def wait_for(pred: Any, timeout_s: float = 60.0) -> dict[str, Any]:
                async with asyncio.timeout(timeout_s):
                    while True:
                        for m in seen:
                            if pred(m):
                                return m
                        if flying.done():
                            flying.result()
                        await asyncio.sleep(0.05)

            async def command(payload: dict[str, Any]) -> dict[str, Any]:
                mark = len(seen)
                await op.publish(f"{root}/cmd", json.dumps(payload), qos=1)
                return await wait_for(
                    lambda m: (
                        m["topic"].endswith("cmd/reply")
                        and seen.index(m) >= mark
                        and m.get("id") == payload.get("id")
                    )
                )

            await wait_for(lambda m: m["topic"].endswith("/geotag"))
            assert not (await command({"command": "continue", "token": "k", "id": "c0"}))["accepted"]
            paused = await command({"command": "pause", "token": "k", "id": "p1"})
            assert paused["accepted"], paused
            await wait_for(lambda m: m.get("kind") == "paused")
            tags_at_pause = len(geotags(run_dir))
            await asyncio.sleep(1.0)
            assert len(geotags(run_dir)) == tags_at_pause  # paused: no new photos
            assert (await command({"command": "resume", "token": "k", "id": "r1"}))["accepted"]
            await wait_for(lambda m: m.get("kind") == "battery_swap", 90)
            await asyncio.sleep(1.0)
            with Journal.open(run_dir) as journal:
                assert journal.flight_count() == 1  # still waiting for the operator
            assert not (await command({"command": "continue", "id": "c1"}))["accepted"]  # no token
            assert (await command({"command": "continue", "token": "k", "id": "c2"}))["accepted"]
            summary = await asyncio.wait_for(flying, 120)
            # the broker hands the last messages on after the executor has returned: wait for them
            # (the retained 'offline' is the executor's last word) rather than race the listener
            await wait_for(lambda m: m["topic"].endswith("/status") and m["state"] == "offline", 10)
            listener.cancel()
        assert summary.complete and summary.flights >= 2
        assert_one_good_geotag_per_photo(survey, run_dir, sim, noise_m)
    status = [m for m in seen if m["topic"].endswith("/status")]
    assert status[0]["state"] == "online" and status[-1]["state"] == "offline"
    assert any(m["topic"].endswith("/telemetry") and m["armed"] for m in seen)
    assert sum(m["topic"].endswith("/geotag") for m in seen) == len(survey.photo_ids)


@run_async
async def test_broker_restart_mid_flight_does_not_affect_it(tmp_path: Path, broker: Broker) -> None:
    survey = make_survey(levels=(6.0,), flight_time_s=400.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    with simulator_for(survey) as sim:
        flying = asyncio.create_task(
            run_survey(
                survey_file,
                sim.connection_url,
                run_dir,
                broker.url,
                vehicle_id="d8",
                console=False,
                auto_continue=True,
            )
        )
        while len(truth_captures(sim)) < 2:
            await asyncio.sleep(0.05)
        broker.stop()
        await asyncio.sleep(1.5)
        broker.start()
        async with aiomqtt.Client("127.0.0.1", broker.port, username="op", password="s3cret") as op:
            await op.subscribe("archcapture/v1/d8/status", qos=1)
            async with asyncio.timeout(20):
                async for message in op.messages:
                    if json.loads(message.payload)["state"] == "online":  # type: ignore[arg-type]
                        break
        summary = await asyncio.wait_for(flying, 120)
        assert summary.complete
        assert_one_good_geotag_per_photo(survey, run_dir, sim)


def test_options_are_checked() -> None:
    with pytest.raises(ValueError, match="max_attempts"):
        from executor.control import Hub
        from executor.survey_run import SurveyRunner

        SurveyRunner(survey=make_survey(), run_dir=Path("/nonexistent"), hub=Hub(), max_attempts=0)
    assert FlightOptions().camera_miss == "retake"


# -- the local control socket and the daemon ---------------------------------------------------
@run_async
async def test_abort_over_the_control_socket_flies_home_and_resume_finishes(tmp_path: Path, noise_m: float) -> None:
    """'archcapture control abort': the safe way home, land, the run stops; --resume completes it."""
    survey = make_survey(levels=(6.0, 10.0), flight_time_s=400.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    sock = tmp_path / "ctl.sock"
    # 8x: the abort goes through a fresh 'archcapture control' process (a second or two to start
    # on a loaded machine), which at 20x would be most of the flight
    with simulator_for(survey, speed=8.0, **realistic(noise_m)) as sim:
        flying = asyncio.create_task(
            run_survey(
                survey_file,
                sim.connection_url,
                run_dir,
                control_socket=sock,
                console=False,
                auto_continue=True,
            )
        )
        while len(truth_captures(sim)) < 3:
            await asyncio.sleep(0.05)
        control = [sys.executable, "-m", "archcapture", "control", "abort", "--socket", str(sock)]
        done = await asyncio.to_thread(subprocess.run, control, capture_output=True, text=True, timeout=30)
        assert done.returncode == 0 and '"accepted":true' in done.stdout, done.stdout + done.stderr
        summary = await asyncio.wait_for(flying, 90)
        assert summary.aborted and not summary.complete
        with Journal.open(run_dir) as journal:
            assert [o for _, o in journal.flight_outcomes()] == ["aborted"]
            assert any(d["what"].startswith("safe way home") for _, _, d in journal.events("uploaded"))
        landed = [r for r in sim.truth() if r["event"] == "landed"][-1]
        home = (survey.takeoff.latitude_deg, survey.takeoff.longitude_deg)
        assert distance_m(landed["lat"], landed["lon"], *home) < 2.0 + 2 * noise_m  # home (truth: plus the drift)
        assert not sock.exists()
        again = await run_survey(
            survey_file, sim.connection_url, run_dir, resume=True, console=False, auto_continue=True
        )
        assert again.complete
        assert_one_good_geotag_per_photo(survey, run_dir, sim, noise_m)


def _start_serve(missions: Path, runs: Path, sim: RunningSimulator) -> subprocess.Popen[str]:
    command = [sys.executable, "-m", "archcapture", "serve", "--missions", str(missions), "--runs", str(runs)]
    return subprocess.Popen(
        [*command, "--connect", sim.connection_url, "--auto-continue"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def _control(sock: Path, *args: str) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-m", "archcapture", "control", args[0], "--socket", str(sock), *args[1:]]
    return subprocess.run(command, capture_output=True, text=True, timeout=20)


def _wait_idle(sock: Path, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not sock.exists() or '"phase":"idle"' not in _control(sock, "status").stdout:
        assert time.monotonic() < deadline, "the daemon never became idle"
        time.sleep(0.2)


def test_serve_flies_a_survey_on_start_and_survives_kill_9(tmp_path: Path, noise_m: float) -> None:
    """The daemon: a survey dropped in the missions folder flies on a 'start' from the control
    socket; killed with -9 mid-flight and started again, 'start' re-attaches to the flight in the
    air and finishes it (every photo once, ideal and in GNSS drift and gusts); SIGTERM stops it at once."""
    survey = make_survey(levels=(6.0,), flight_time_s=400.0)
    missions, runs = tmp_path / "missions", tmp_path / "runs"
    missions.mkdir()
    sock = runs / "control.sock"
    # slow enough that the restarted daemon finds the vehicle still flying: start-up, connect, the
    # status polls and the 'start' took ~15 s here on a loaded 2-core machine (the flight ~14 s at 4x)
    with simulator_for(survey, speed=2.0, **realistic(noise_m, seed=3)) as sim:
        serve = _start_serve(missions, runs, sim)
        try:
            _wait_idle(sock)
            refused = _control(sock, "start", "--survey", "nope.json")
            assert refused.returncode == 1 and "no survey" in refused.stdout
            write_survey(missions, survey)
            started = _control(sock, "start", "--survey", "survey.json")
            assert started.returncode == 0, started.stdout
            deadline = time.monotonic() + 60
            while len(truth_captures(sim)) < 2 and time.monotonic() < deadline:
                time.sleep(0.05)
            os.kill(serve.pid, signal.SIGKILL)  # mid-flight
            serve.wait(10)
            if serve.stderr:
                serve.stderr.close()
            assert sim.state()["armed"], "the vehicle should still be flying"
            serve = _start_serve(missions, runs, sim)
            _wait_idle(sock)
            assert _control(sock, "start", "--survey", "survey.json").returncode == 0
            deadline = time.monotonic() + 90
            while not list(runs.glob("survey-*/COMPLETE")) and time.monotonic() < deadline:
                time.sleep(0.2)
            run_dirs = list(runs.glob("survey-*"))
            assert len(run_dirs) == 1 and (run_dirs[0] / "COMPLETE").exists()  # resumed, not restarted
            assert_one_good_geotag_per_photo(survey, run_dirs[0], sim, noise_m)
            with Journal.open(run_dirs[0]) as journal:
                resumed = [d for _, _, d in journal.events("resume")]
            assert any(d["vehicle"] == "in the air" for d in resumed), resumed
        finally:
            code, stop_s, stderr = _stop_serve(serve, signal.SIGTERM, 20)
        assert code == 0, stderr
        assert stop_s < 5.0, f"SIGTERM took {stop_s:.1f} s"
        assert "Traceback" not in stderr


def _stop_serve(serve: subprocess.Popen[str], sig: int, wait_s: float) -> tuple[int, float, str]:
    """Send ``sig`` to ``serve`` and wait up to ``wait_s``: its exit code, how long it took and its
    stderr (killed if it outlives the wait, so no daemon is left behind; then TimeoutExpired)."""
    stopped = time.monotonic()
    serve.send_signal(sig)
    try:
        code = serve.wait(wait_s)
    finally:
        stop_s = time.monotonic() - stopped
        if serve.poll() is None:
            serve.kill()
            serve.wait()
        stderr = serve.stderr.read() if serve.stderr else ""
        if serve.stderr:
            serve.stderr.close()
    return code, stop_s, stderr


def test_serve_stops_on_ctrl_c_even_when_started_with_sigint_ignored(tmp_path: Path) -> None:
    """PX4 serve test: SIGINT left ``serve`` running (killed after 30 s). A process started in the
    background of a script inherits SIGINT ignored; serve's stop contract (SIGTERM or Ctrl-C) must
    hold there too: it exits at once with 0."""
    survey = make_survey(levels=(6.0,), flight_time_s=400.0)
    missions, runs = tmp_path / "missions", tmp_path / "runs"
    missions.mkdir()
    with simulator_for(survey) as sim:
        inherited = signal.signal(signal.SIGINT, signal.SIG_IGN)  # what `serve &` in a script gets
        try:
            serve = _start_serve(missions, runs, sim)
        finally:
            signal.signal(signal.SIGINT, inherited)
        try:
            _wait_idle(runs / "control.sock")
        finally:
            code, stop_s, stderr = _stop_serve(serve, signal.SIGINT, 15)
    assert code == 0, stderr
    assert stop_s < 5.0, f"SIGINT took {stop_s:.1f} s"
    assert "Traceback" not in stderr


@run_async
async def test_refused_commands_are_retried_then_stop_safely(tmp_path: Path) -> None:
    """A denied arm and a failed upload are retried; an upload that keeps failing stops on the ground."""
    survey = make_survey(levels=(6.0,), flight_time_s=400.0)
    survey_file = write_survey(tmp_path, survey)
    with simulator_for(
        survey, faults=["deny:cmd=400,count=1", "fail_upload:count=1"], camera="mavlink"
    ) as sim:
        summary = await run_survey(
            survey_file, sim.connection_url, tmp_path / "ok", auto_continue=True, console=False
        )
        assert summary.complete
        tags = assert_one_good_geotag_per_photo(survey, tmp_path / "ok", sim)
        files = {c["file"] for c in truth_captures(sim)}
        assert {t.file_name for t in tags} <= files  # the camera component's own file names
    with simulator_for(survey, faults=["fail_upload:count=99"]) as sim:
        with pytest.raises(FlightError, match="upload failed after 4 attempts"):
            await run_survey(
                survey_file, sim.connection_url, tmp_path / "bad", auto_continue=True, console=False
            )
        assert not [r for r in sim.truth() if r["event"] in ("arm", "takeoff")]
