"""The demo, run for real as a user runs it (shortened: the small synthetic site, high speed-up).

Real planner, real simulator process, real executor over UDP through the mavsdk binding; the
outputs are checked against the survey it planned, and no process may outlive it.
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from e2e_helpers import REPO, stop

# one pytest-xdist worker for the module (make test): the demo run its tests read is one module fixture
pytestmark = pytest.mark.xdist_group("test_e2e_demo")

SITE = "synthetic-box"  # examples/sites/synthetic-box: small, so the CI run takes well under a minute
SPEED = "20"
PNG = b"\x89PNG\r\n\x1a\n"


def _ready() -> str | None:
    """Why the demo cannot run yet (a part it integrates has not landed), or None."""
    needed = {
        "simulator": REPO / "simulator" / "__main__.py",
        "planner": REPO / "planning" / "report.py",
        "exports": REPO / "missions" / "export",
        "example site": REPO / "examples" / "sites" / SITE,
    }
    missing = [name for name, path in needed.items() if not path.exists()]
    return f"waiting for: {', '.join(missing)}" if missing else None


def _processes_mentioning(text: str) -> list[str]:
    """Command lines of live processes that mention ``text`` (our out dir is in every child's)."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit() or int(proc.name) == os.getpid():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmdline:
            found.append(f"{proc.name}: {cmdline}")
    return found


def _demo(out: Path, log: Path) -> subprocess.Popen[bytes]:
    """Start the demo as a user would; its console output goes to ``log`` (a pipe could fill up)."""
    with log.open("wb") as handle:
        return subprocess.Popen(
            [
                sys.executable,
                "-m",
                "archcapture",
                "demo",
                "--site",
                SITE,
                "--out",
                str(out),
                "--speed",
                SPEED,
            ],
            stdout=handle,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            cwd=REPO,
        )


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, str]:
    """One shortened demo run shared by the checks below."""
    if (why := _ready()) is not None:
        pytest.skip(why)
    base = tmp_path_factory.mktemp("demo")
    out, log = base / "run", base / "demo.log"
    process = _demo(out, log)
    try:
        process.wait(timeout=300)
    finally:
        stop(process)
    return out, process.returncode, log.read_text(errors="replace")


def test_demo_succeeds_and_prints_where_the_files_are(demo_run: tuple[Path, int, str]) -> None:
    out, code, output = demo_run
    assert code == 0, output[-3000:]
    for name in ("report.md", "survey.json", "geo.txt", "journal.sqlite", "geotags.csv"):
        assert name in output
    assert str(out / "report.md") in output


def test_one_geotag_per_planned_photo(demo_run: tuple[Path, int, str]) -> None:
    out, code, output = demo_run
    assert code == 0, output[-3000:]
    survey = json.loads((out / "plan" / "survey.json").read_text())
    planned = [item["id"] for m in survey["missions"] for item in m["items"] if item["kind"] == "photo"]
    assert planned
    with (out / "run" / "geotags.csv").open(newline="") as handle:
        tagged = [row["photo_id"] for row in csv.DictReader(handle)]
    assert sorted(tagged) == sorted(planned), "exactly one geotag per planned photo"
    geo = (out / "run" / "geo.txt").read_text().splitlines()
    assert geo[0] == "EPSG:4326"
    assert len(geo) == 1 + len(planned)
    for row in geo[1:]:
        fields = row.split()
        assert len(fields) == 7
        [float(v) for v in fields[1:]]


def test_several_batteries_were_flown(demo_run: tuple[Path, int, str]) -> None:
    out, code, output = demo_run
    assert code == 0, output[-3000:]
    plans = sorted((out / "plan" / "plans").glob("flight-*.plan"))
    assert len(plans) >= 2
    samples = [json.loads(line) for line in (out / "track.jsonl").read_text().splitlines()]
    armed_runs = sum(1 for a, b in itertools.pairwise(samples) if b["armed"] and not a["armed"])
    armed_runs += 1 if samples and samples[0]["armed"] else 0
    assert armed_runs >= len(plans), "one take-off per planned flight"
    assert (out / "run" / "journal.sqlite").stat().st_size > 0


def test_the_demo_flies_in_gnss_drift_and_gusts_and_its_console_is_readable(
    demo_run: tuple[Path, int, str],
) -> None:
    """Issue 10: the demo flies in realistic conditions and says so; issue 12: no libmavsdk debug
    lines on the console by default, the autopilot's messages readable, progress as plain lines
    when the output is not a terminal."""
    out, code, output = demo_run
    assert code == 0, output[-3000:]
    assert "GNSS error drifting about 2 m" in output and "with gusts" in output
    assert "GNSS error drifting about 2 m" in (out / "report.md").read_text()
    assert "|Debug]" not in output and "\x1b[" not in output
    assert "autopilot: Takeoff detected" in output
    assert "progress: photo" in output
    sim_args = (out / "simulator.log").read_text(errors="replace")
    assert "simulator ready" in sim_args


def test_report_and_pictures_are_written(demo_run: tuple[Path, int, str]) -> None:
    out, code, output = demo_run
    assert code == 0, output[-3000:]
    report = (out / "report.md").read_text()
    assert report.startswith("# archcapture demo")
    pictures = [
        out / line.split("](")[1].rstrip(")") for line in report.splitlines() if line.startswith("![")
    ]
    names = {p.name for p in pictures}
    assert {"photo-errors.png", "coverage.png", "battery.png"} <= names
    assert any(n.startswith("path-") for n in names)
    for picture in pictures:
        data = picture.read_bytes()
        assert data.startswith(PNG) and len(data) > 5000, picture


def test_no_process_is_left_running(demo_run: tuple[Path, int, str]) -> None:
    out, _, _ = demo_run
    assert _processes_mentioning(str(out)) == []


def test_an_interrupted_demo_stops_everything(tmp_path: Path) -> None:
    """SIGTERM mid-flight (what timeout/kill send): the simulator and the executor go with it."""
    if (why := _ready()) is not None:
        pytest.skip(why)
    out, log = tmp_path / "interrupted", tmp_path / "demo.log"
    process = _demo(out, log)
    try:
        deadline = time.monotonic() + 120
        track = out / "track.jsonl"
        while not (track.is_file() and '"armed": true' in track.read_text()):
            assert process.poll() is None, log.read_text(errors="replace")[-3000:]
            assert time.monotonic() < deadline, "the demo never took off"
            time.sleep(0.2)
        assert _processes_mentioning(str(out)), "the children should be running now"
        process.send_signal(signal.SIGTERM)
        process.wait(timeout=30)
        assert process.returncode != 0
    finally:
        stop(process)
    time.sleep(0.5)
    assert _processes_mentioning(str(out)) == []


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["--site", "no-such-site"], "--site"),
        (["--site", "synthetic-box", "--speed", "0"], "--speed"),
        (["--site", "synthetic-box", "--speed", "nan"], "--speed"),
        (["--site", "synthetic-box", "--wind", "north"], "--wind"),
        (["--site", "synthetic-box", "--gps-noise-m", "-1"], "--gps-noise-m"),
    ],
)
def test_bad_demo_input_is_one_line_exit_2(args: list[str], field: str, tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "archcapture", "demo", "--out", str(tmp_path / "out"), *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in result.stderr
    assert not (tmp_path / "out").exists()


def test_a_non_empty_out_folder_is_refused(tmp_path: Path) -> None:
    (tmp_path / "keep.txt").write_text("mine")
    result = subprocess.run(
        [sys.executable, "-m", "archcapture", "demo", "--site", SITE, "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert result.returncode == 2 and str(tmp_path) in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]


def test_demo_limits_give_several_flights_for_a_one_battery_site() -> None:
    """A site that one battery and one upload would fly still shows swaps, with real endurance."""
    from archcapture.demo_plan import choose_drone_limits
    from missions.split import split_survey
    from planning import plan_survey
    from planning.scene import load_scene

    survey = plan_survey(load_scene(str(REPO / "examples" / "sites" / SITE / "site.yaml")))
    roomy = survey.drone.model_copy(update={"max_mission_items": 1000, "flight_time_s": 3600.0})
    survey = survey.model_copy(update={"drone": roomy})
    assert len(split_survey(survey, roomy)) == 1
    chosen = choose_drone_limits(survey)
    flights = split_survey(survey, chosen)
    assert len(flights) >= 2
    assert chosen.flight_time_s == roomy.flight_time_s  # the battery keeps its margin
    assert all(f.mavlink_item_count <= chosen.max_mission_items for f in flights)
    assert sorted(pid for f in flights for pid in f.photo_ids) == sorted(survey.photo_ids)
