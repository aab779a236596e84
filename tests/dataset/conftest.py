"""Fixtures of the dataset tests: one real run flown once per session, and cards of image files made for it.

The run is the executor's small box survey (16 photos in two or more flights,
tests/executor/executor_fixtures.py), flown by the
real ``archcapture fly`` through the native mavsdk binding against the simulator started as a
process with its MAVLink camera (``--camera mavlink``: CAMERA_IMAGE_CAPTURED carries the file
name), in realistic conditions: 2 m GPS noise and wind. The simulator's truth log says which
file the camera wrote at which moment; the cards are made from it, as a camera would have
written them, with EXIF times set by the real exiftool.
"""

from __future__ import annotations

import sqlite3
import subprocess
import sys
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "executor"))

from executor_fixtures import make_survey

from simulator.testing import running_simulator

SPEED = 20.0


@dataclass(frozen=True)
class Capture:
    """A photo the simulated camera really took: its file name, its flight's geotag id, its UTC time."""

    file: str
    utc_s: float


@dataclass(frozen=True)
class FlownRun:
    """The run folder and every file the simulator's camera really wrote (re-takes and strays included)."""

    run_dir: Path
    captures: tuple[Capture, ...]


def _fly(tmp: Path) -> FlownRun:
    survey = make_survey(levels=(6.0, 10.0), flight_time_s=200.0)  # 16 photos in 2 flights
    survey_file = tmp / "survey.json"
    survey_file.write_text(survey.model_dump_json(indent=1), encoding="utf-8")
    home = (survey.takeoff.latitude_deg, survey.takeoff.longitude_deg, survey.takeoff.altitude_amsl_m)
    run_dir = tmp / "run"
    with running_simulator(
        home=home,
        speed=SPEED,
        battery_s=survey.drone.flight_time_s,
        camera="mavlink",
        gps_noise_m=2.0,
        wind="1.5,-1.0",
        seed=3,
    ) as sim:
        command = [
            sys.executable,
            "-m",
            "archcapture",
            "fly",
            str(survey_file),
            "--connect",
            sim.connection_url,
        ]
        command += ["--run-dir", str(run_dir), "--auto-continue"]
        done = subprocess.run(command, capture_output=True, text=True, timeout=240)
        # 6: some poses given up after repeated misses (the executor left captures it could not place
        # unmatched); still a run to hand over, and its card holds images no geotag claims
        assert done.returncode in (0, 6), done.stderr[-2000:]
        captures = tuple(
            Capture(str(r["file"]), float(r["time_utc_us"]) / 1e6)
            for r in sim.truth()
            if r["event"] == "capture"
        )
    return FlownRun(run_dir, captures)


@pytest.fixture(scope="session")
def flown(tmp_path_factory: pytest.TempPathFactory) -> FlownRun:
    """One real run of the box survey with the MAVLink camera (several flights)."""
    return _fly(tmp_path_factory.mktemp("dataset-run"))


def journal_rows(run_dir: Path) -> list[tuple[str, int, str]]:
    """(photo_id, flight, record JSON) of every geotag, read with sqlite3 directly."""
    with sqlite3.connect(f"file:{run_dir / 'journal.sqlite'}?mode=ro", uri=True) as db:
        return [
            (str(p), int(f), str(r))
            for p, f, r in db.execute("SELECT photo_id, flight, record FROM geotags ORDER BY image_number")
        ]


def exif_time(utc_s: float) -> tuple[str, str]:
    """(DateTimeOriginal, SubSecTimeOriginal) of a camera clock reading."""
    stamp = datetime.fromtimestamp(utc_s, UTC)
    return stamp.strftime("%Y:%m:%d %H:%M:%S"), f"{stamp.microsecond // 1000:03d}"


def write_card(folder: Path, files: dict[str, float | None], *, subseconds: bool = True) -> Path:
    """Small JPEGs named as given, each with its EXIF capture time (None: no time) written by exiftool."""
    import exiftool

    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(len(files))
    for name in files:
        Image.fromarray(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)).save(folder / name, quality=90)
    with exiftool.ExifToolHelper() as et:
        for name, clock_s in files.items():
            if clock_s is None:
                continue
            original, subsec = exif_time(clock_s)
            tags = {"EXIF:DateTimeOriginal": original}
            if subseconds:
                tags["EXIF:SubSecTimeOriginal"] = subsec
            et.set_tags([str(folder / name)], tags, params=["-overwrite_original"])
    return folder


def run_dataset(*args: str | Path) -> subprocess.CompletedProcess[str]:
    """The real CLI as a subprocess."""
    return subprocess.run(
        [sys.executable, "-m", "archcapture", "dataset", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
    )
