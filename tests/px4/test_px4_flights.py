"""The project's flights against real PX4 SITL (SIH quadrotor), through the CLI a user runs.

Opt-in (``pytest -m px4``, docs/px4.md): each test starts a fresh PX4 SITL 1.17 process at the
planned take-off of the box survey and drives the executor only through ``archcapture fly`` and
``archcapture serve`` (no executor internals). The results are judged from the run directory's
files: geotags.csv and geo.txt must hold every planned photo exactly once, and each photo's
position (as PX4 reported it in CAMERA_IMAGE_CAPTURED) is compared with the plan here, not by the
executor's own error fields. PX4 runs in lockstep at real time: the 49-photo survey takes minutes.

SIH has no wind model and no GNSS drift parameter in this PX4 (its simulated GPS adds fixed white
noise, 0.2 m horizontal and 0.5 m vertical, sensor_gps_sim): the windy/drifting cases stay with
the built-in simulator (tests/executor), see docs/px4.md.
"""

from __future__ import annotations

import asyncio
import csv
import json
import os
import re
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import aiomqtt
import pytest
from px4_runs import REPO, PlannedSurvey, judge_run
from px4_sitl import running_px4, stop_group

pytestmark = pytest.mark.px4

FLY_TIMEOUT_S = 1500
MIDFLIGHT_S = 45.0  # after "flight 1 started": the vehicle is in the air, photos taken and to come


def fly_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "archcapture", "fly", *args]


def report(name: str, figures: dict[str, Any]) -> None:
    """Print the figures (docs/px4.md records them) and keep them beside the test run."""
    line = json.dumps({"test": name, **{k: round(v, 2) if isinstance(v, float) else v for k, v in figures.items()}})
    print(f"\nPX4 figures: {line}")
    out = os.environ.get("ARCHCAPTURE_PX4_FIGURES")
    if out:
        with Path(out).open("a", encoding="utf-8") as handle:
            handle.write(line + "\n")


def start_fly(command: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("ab") as out:
        return subprocess.Popen(
            command, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True
        )


def wait_for(log: Path, pattern: str, process: subprocess.Popen[bytes], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not re.search(pattern, log.read_text(errors="replace")):
        assert process.poll() is None, log.read_text(errors="replace")[-3000:]
        assert time.monotonic() < deadline, f"no {pattern!r} in {log}:\n{log.read_text(errors='replace')[-3000:]}"
        time.sleep(0.2)


def battery_s(survey: PlannedSurvey) -> float:
    """SIH's battery lasts what the survey's drone is planned to fly on one battery."""
    return float(survey.data["drone"]["flight_time_s"])


@pytest.mark.timeout(FLY_TIMEOUT_S + 120)
def test_box_survey_over_every_battery(px4_build: Path, box_survey: PlannedSurvey, tmp_path: Path) -> None:
    """``archcapture fly --auto-continue`` flies the whole survey, one battery per flight, on PX4."""
    run_dir = tmp_path / "run"
    with running_px4(px4_build, tmp_path / "px4", box_survey.home, battery_s(box_survey)) as px4:
        started = time.monotonic()
        done = subprocess.run(
            fly_command(str(box_survey.path), "--connect", px4.connect, "--run-dir", str(run_dir), "--auto-continue"),
            capture_output=True, text=True, timeout=FLY_TIMEOUT_S,
        )  # fmt: skip
        took = time.monotonic() - started
        assert done.returncode == 0, (done.stdout[-3000:], done.stderr[-3000:], px4.log()[-2000:])
        takeoffs = px4.log().count("Takeoff detected")
    figures = judge_run(run_dir, box_survey)
    assert figures["flights"] >= 2, "the box survey is planned as two flights (two batteries)"
    assert takeoffs == figures["flights"], f"PX4 took off {takeoffs} times for {figures['flights']} flights"
    report("survey", {**figures, "wall_s": took})


@pytest.mark.timeout(FLY_TIMEOUT_S + 120)
def test_precise_capture_shoots_at_the_pose_on_px4(
    px4_build: Path, box_survey: PlannedSurvey, tmp_path: Path
) -> None:
    """``fly --precise-capture`` on PX4: every photo is the executor's own shot (DO_DIGICAM_CONTROL
    during the hold, then the jump past the mission's capture item), PX4 confirms it (each photo
    once, no duplicate from the mission's own capture item), and the photos are closer to their
    poses than PX4's own trigger at the end of the hold puts them (horizontal median 0.87-0.94 m in
    the runs without it, docs/px4.md): at most half that. The outsider's bounds of judge_run hold
    too, AMSL height included (failed on 2026-12-24, 2.18 m, when the waypoints flew heights above
    PX4's home, whose AMSL altitude moved with EKF2; they now fly AMSL: docs/px4.md)."""
    run_dir = tmp_path / "run"
    with running_px4(px4_build, tmp_path / "px4", box_survey.home, battery_s(box_survey)) as px4:
        started = time.monotonic()
        done = subprocess.run(
            fly_command(str(box_survey.path), "--connect", px4.connect, "--run-dir", str(run_dir), "--auto-continue",
                        "--precise-capture"),
            capture_output=True, text=True, timeout=FLY_TIMEOUT_S,
        )  # fmt: skip
        took = time.monotonic() - started
        assert done.returncode == 0, (done.stdout[-3000:], done.stderr[-3000:], px4.log()[-2000:])
    figures = judge_run(run_dir, box_survey)
    with (run_dir / "camera_images.csv").open(encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    db = sqlite3.connect(run_dir / "journal.sqlite")
    shots = {json.loads(d)["photo_id"]: json.loads(d)["why"] for (d,) in db.execute(
        "SELECT detail FROM events WHERE kind = 'shutter'")}  # fmt: skip
    db.close()
    assert set(shots) == set(box_survey.photos), "every photo is the executor's own shot"
    planned = len(box_survey.photos)
    assert len(rows) == planned, f"the camera took {len(rows)} images for {planned} photos"
    at_pose = sum(w == "pose" for w in shots.values())
    report("precise_capture", {**figures, "wall_s": took, "at_pose": at_pose})
    assert figures["horizontal_median_m"] <= 0.45, figures


def _interrupted_then_resumed(
    px4_build: Path, survey: PlannedSurvey, tmp_path: Path, stop: signal.Signals
) -> tuple[str, str, float, dict[str, float]]:
    """Fly, stop ``fly`` with ``stop`` mid-flight 1, then ``fly --resume``: (outputs, stop time, figures)."""
    run_dir = tmp_path / "run"
    first_log, resume_log = tmp_path / "fly-1.log", tmp_path / "fly-2.log"
    with running_px4(px4_build, tmp_path / "px4", survey.home, battery_s(survey)) as px4:
        started = time.monotonic()
        process = start_fly(
            fly_command(str(survey.path), "--connect", px4.connect, "--run-dir", str(run_dir), "--auto-continue"),
            first_log,
        )
        try:
            wait_for(first_log, r"flight 1 started", process, timeout_s=180)
            time.sleep(MIDFLIGHT_S)
            assert process.poll() is None, first_log.read_text(errors="replace")[-3000:]
            stopped = time.monotonic()
            process.send_signal(stop)
            process.wait(timeout=60)
            stop_s = time.monotonic() - stopped
        finally:
            stop_group(process)
        resumed = start_fly(
            fly_command("--resume", str(run_dir), "--connect", px4.connect, "--auto-continue"), resume_log
        )
        try:
            resumed.wait(timeout=FLY_TIMEOUT_S)
        finally:
            stop_group(resumed)
        assert resumed.returncode == 0, (resume_log.read_text(errors="replace")[-3000:], px4.log()[-2000:])
        took = time.monotonic() - started
    figures = judge_run(run_dir, survey)
    return first_log.read_text(errors="replace"), resume_log.read_text(errors="replace"), stop_s, {
        **figures, "wall_s": took, "stop_s": stop_s,
    }  # fmt: skip


@pytest.mark.timeout(FLY_TIMEOUT_S + 600)
def test_kill9_mid_flight_and_resume(px4_build: Path, box_survey: PlannedSurvey, tmp_path: Path) -> None:
    """kill -9 of ``fly`` with PX4 in the air; ``fly --resume`` re-attaches and finishes: no photo
    lost (those PX4 took while no executor listened included), none doubled."""
    first, resumed, _, figures = _interrupted_then_resumed(px4_build, box_survey, tmp_path, signal.SIGKILL)
    assert "re-attached" in resumed or "reattached" in resumed, resumed[-3000:]
    report("kill9_resume", figures)


@pytest.mark.timeout(FLY_TIMEOUT_S + 600)
def test_sigterm_hands_the_armed_vehicle_over_then_resume_finishes(
    px4_build: Path, box_survey: PlannedSurvey, tmp_path: Path
) -> None:
    """SIGTERM mid-flight: ``fly`` stops within 5 s and says it hands the ARMED vehicle over to the
    autopilot; a later ``fly --resume`` takes it back and completes the survey."""
    first, _, stop_s, figures = _interrupted_then_resumed(px4_build, box_survey, tmp_path, signal.SIGTERM)
    assert stop_s < 5.0, f"SIGTERM took {stop_s:.1f} s"
    assert "handed over" in first and "ARMED" in first, first[-3000:]
    report("sigterm_handover_resume", figures)


MOSQUITTO = Path("/usr/sbin/mosquitto")


def _broker(tmp_path: Path) -> tuple[subprocess.Popen[bytes], int]:
    """mosquitto with the compose stack's own config (password, ACL) on a free loopback port."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    conf = (REPO / "deploy/mosquitto/mosquitto.conf").read_text(encoding="utf-8")
    conf = conf.replace("/mosquitto/config/", f"{REPO}/deploy/mosquitto/").replace("/mosquitto/data/", f"{tmp_path}/")
    conf = re.sub(r"^listener 1883$", f"listener {port} 127.0.0.1", conf, flags=re.M)
    # Started as root, mosquitto drops to its own user, which may not write tmp_path: its log goes to
    # our file through stdout, and nothing needs to persist.
    conf = re.sub(r"^persistence true$", "persistence false", conf, flags=re.M)
    (tmp_path / "mosquitto.conf").write_text(conf, encoding="utf-8")
    with (tmp_path / "mosquitto.log").open("wb") as log:
        process = subprocess.Popen(
            [str(MOSQUITTO), "-c", str(tmp_path / "mosquitto.conf")], stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True,
        )  # fmt: skip
    deadline = time.monotonic() + 10
    while True:
        with socket.socket() as probe:
            if probe.connect_ex(("127.0.0.1", port)) == 0:
                return process, port
        assert process.poll() is None and time.monotonic() < deadline, "mosquitto did not start"
        time.sleep(0.1)


async def _operate(port: int, survey_file: str, deadline_s: float) -> list[str]:
    """The operator of docs/deployment.md: ``start`` once the daemon is idle, ``continue`` after a swap."""
    events: list[str] = []
    async with aiomqtt.Client("127.0.0.1", port, username="archcapture", password="archcapture-demo") as client:
        await client.subscribe("archcapture/v1/drone1/#")
        started = False
        async with asyncio.timeout(deadline_s):
            async for message in client.messages:
                leaf = str(message.topic).removeprefix("archcapture/v1/drone1/")
                body = json.loads(message.payload)
                if leaf == "status" and body.get("state") == "online" and body.get("phase") == "idle" and not started:
                    start = {"command": "start", "survey": survey_file, "id": "1"}
                    await client.publish("archcapture/v1/drone1/cmd", json.dumps(start), qos=1)
                    started = True
                elif leaf == "event":
                    events.append(body["kind"])
                    if body["kind"] == "battery_swap":
                        await client.publish("archcapture/v1/drone1/cmd", '{"command": "continue", "id": "2"}', qos=1)
                    if body["kind"] in {"survey_done", "error"}:
                        return events
    return events


@pytest.mark.timeout(FLY_TIMEOUT_S + 300)
def test_serve_flies_the_survey_started_over_mqtt(px4_build: Path, box_survey: PlannedSurvey, tmp_path: Path) -> None:
    """The ground-station daemon on PX4: the survey dropped in its folder, ``start`` and ``continue``
    over MQTT with the broker's password, every photo geotagged once."""
    if not MOSQUITTO.exists():
        pytest.skip("mosquitto is not installed (make mosquitto)")
    surveys, runs = tmp_path / "surveys", tmp_path / "runs"
    surveys.mkdir()
    (surveys / "box.json").write_text(box_survey.path.read_text(encoding="utf-8"), encoding="utf-8")
    broker, port = _broker(tmp_path)
    log = tmp_path / "serve.log"
    try:
        with running_px4(px4_build, tmp_path / "px4", box_survey.home, battery_s(box_survey)) as px4:
            started = time.monotonic()
            with log.open("wb") as out:
                daemon = subprocess.Popen(
                    [sys.executable, "-m", "archcapture", "serve", "--missions", str(surveys), "--runs", str(runs),
                     "--connect", px4.connect, "--mqtt", f"mqtt://archcapture:archcapture-demo@127.0.0.1:{port}",
                     "--vehicle-id", "drone1"],
                    stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
                )  # fmt: skip
            try:
                events = asyncio.run(_operate(port, "box.json", deadline_s=FLY_TIMEOUT_S))
                took = time.monotonic() - started
                assert "survey_done" in events, (events, log.read_text(errors="replace")[-3000:], px4.log()[-2000:])
                assert "battery_swap" in events
                daemon.send_signal(signal.SIGINT)
                assert daemon.wait(timeout=30) == 0
            finally:
                stop_group(daemon)
    finally:
        stop_group(broker)
    (run_dir,) = [p for p in runs.iterdir() if p.is_dir() and p.name.startswith("box-")]
    assert (run_dir / "COMPLETE").is_file()  # the daemon marks a run whose every photo is geotagged
    report("serve_mqtt", {**judge_run(run_dir, box_survey), "wall_s": took})

