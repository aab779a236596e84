"""Executor figures: photo pose precision, upload time of a 99-item mission, per-photo overhead.

``--precision`` (issue 19): the box survey (``--survey``, default: a 116-photo box built here)
flown in the simulator with 2 m GNSS drift and 5 m/s wind with gusts, once straight and once
with ``kill -9`` of ``archcapture fly`` mid-flight and ``--resume``; per photo, the geotag
(the vehicle's own estimate at the shutter) against the planned pose in the plan's frame:
horizontal, vertical AMSL, 3-D, heading, gimbal pitch; and, for honesty, the simulator's true
position against the plan (what GNSS drift does to the photo, which no executor can remove).
Writes ``docs/img/executor-pose-errors.png``.

Run: ``.venv/bin/python benchmarks/bench_executor.py``. Starts the built-in simulator (real
MAVLink over UDP, the native mavsdk binding) and prints:

* the time to upload a 99-item raw mission, with and without the download-and-compare check
  (FINDINGS.md: PX4 SITL took 33-54 ms for 99 items);
* per photo, the simulated seconds the vehicle spends at a photo pose beyond the planned hold
  (the yaw/gimbal settle is inside the hold), from the simulator's truth log, and the wall time
  from CAMERA_IMAGE_CAPTURED arriving to its geotag being committed in the journal.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "executor"))

from executor_fixtures import make_survey

from executor import run_survey
from executor.journal import Journal
from executor.link import Link
from executor.upload import upload_verified
from missions.geodesy import LocalFrame
from missions.mavlink_items import Command, RawItem, flight_items
from missions.model import Survey
from missions.split import split_survey
from simulator.testing import running_simulator


def mission_of(n: int) -> list[RawItem]:
    """Exactly ``n`` raw items: a real flight's items, cut and closed with its LAND."""
    survey = make_survey(levels=(6.0, 10.0, 14.0), per_side=4, flight_time_s=5000.0)
    flight = split_survey(survey, survey.drone.model_copy(update={"max_mission_items": 10000}))[0]
    raw = flight_items(flight, cruise_speed_m_s=survey.drone.cruise_speed_m_s)
    land = next(it for it in raw if it.command == Command.NAV_LAND)
    items = [*raw[: n - 1], land]
    return [it.model_copy(update={"seq": k}) for k, it in enumerate(items)]


async def bench_upload(repeats: int = 10) -> None:
    items = mission_of(99)
    survey = make_survey()
    home = (survey.takeoff.latitude_deg, survey.takeoff.longitude_deg, survey.takeoff.altitude_amsl_m)
    with running_simulator(speed=1.0, home=home) as sim:
        async with Link(url=sim.connection_url) as link:
            await link.wait_for(lambda s: s.link_alive(), timeout_s=20, what="heartbeat")
            for verify in (False, True):
                times = [await upload_verified(link, items, verify=verify) for _ in range(repeats)]
                label = "upload + download + compare" if verify else "upload only"
                print(
                    f"99-item mission, {label}: median {1000 * statistics.median(times):.1f} ms, "
                    f"min {1000 * min(times):.1f} ms, max {1000 * max(times):.1f} ms ({repeats} runs)"
                )


async def bench_photos(speed: float = 20.0) -> None:
    survey = make_survey(levels=(6.0,), per_side=3, flight_time_s=1200.0)
    home = (survey.takeoff.latitude_deg, survey.takeoff.longitude_deg, survey.takeoff.altitude_amsl_m)
    with tempfile.TemporaryDirectory() as tmp, running_simulator(speed=speed, home=home) as sim:
        path = Path(tmp) / "survey.json"
        path.write_text(survey.model_dump_json())
        started = time.monotonic()
        summary = await run_survey(
            path, sim.connection_url, Path(tmp) / "run", auto_continue=True, console=False
        )
        wall = time.monotonic() - started
        truth = sim.truth()
        with Journal.open(Path(tmp) / "run") as journal:
            latencies = [d["latency_ms"] for _, _, d in journal.events("geotag")]
            uploaded = journal.events("uploaded")
        raw = [RawItem.model_validate(d) for d in _first_upload(Path(tmp) / "run")]
    hold = {it.seq: (it.param1 or 0.0) for it in raw if it.command == Command.NAV_WAYPOINT and it.photo_id}
    reached = {r["seq"]: r["t"] for r in truth if r["event"] == "waypoint_reached" and r["seq"] in hold}
    captures = [r["t"] for r in truth if r["event"] == "capture"]
    extra = []
    for seq, t_reached in sorted(reached.items()):
        shot = min((t for t in captures if t >= t_reached), default=None)
        if shot is not None:
            extra.append(shot - t_reached - hold[seq])
    print(
        f"survey of {summary.photos_planned} photos at {speed:.0f}x: {wall:.1f} s wall, {len(uploaded)} upload(s)"
    )
    print(
        f"per photo, simulated time from reaching the pose to the shot beyond the planned hold: "
        f"median {statistics.median(extra):+.2f} s, max {max(extra):+.2f} s"
    )
    print(
        f"per photo, CAMERA_IMAGE_CAPTURED -> geotag committed (wall): median {statistics.median(latencies):.2f} ms, "
        f"max {max(latencies):.2f} ms"
    )


def _first_upload(run_dir: Path) -> list[dict[str, object]]:
    import json
    import sqlite3

    db = sqlite3.connect(run_dir / "journal.sqlite")
    try:
        return json.loads(db.execute("SELECT raw_items FROM flights ORDER BY number LIMIT 1").fetchone()[0])[
            0
        ]
    finally:
        db.close()


# -- precision ---------------------------------------------------------------------------------
NOISE_M = 2.0
WIND = "4.0,3.0"  # 5 m/s
PRECISE: list[str] = ["--precise-capture"]  # --baseline: [] (PX4 shoots when its hold ends)
PLOT = Path(__file__).resolve().parents[1] / "docs" / "img" / "executor-pose-errors.png"


def box_116() -> Survey:
    """116 wall photos around the test box: four layers of 7 per side, plus 4 (a fifth layer of
    one per side) - the size of the survey the issue measured."""
    survey = make_survey(levels=(5.0, 8.0, 11.0, 14.0, 17.0), per_side=7, flight_time_s=900.0)
    missions = list(survey.missions)
    last = missions[-1]
    keep = [it for n, it in enumerate(last.items) if n % 7 == 3]
    missions[-1] = last.model_copy(update={"items": keep})
    return survey.model_copy(update={"missions": missions})


def _fly(survey_file: Path, url: str, run_dir: Path, *extra: str) -> list[str]:
    return [
        sys.executable, "-m", "archcapture", "fly", *([str(survey_file)] if survey_file else []),
        "--connect", url, "--run-dir", str(run_dir), "--auto-continue", *PRECISE, *extra,
    ]  # fmt: skip


def fly_precision(survey: Survey, tmp: Path, *, speed: float, kill_after: int | None) -> dict[str, list[float]]:
    """Fly the survey (kill -9 after ``kill_after`` captures, then resume); the per-photo errors."""
    survey_file = tmp / "survey.json"
    survey_file.write_text(survey.model_dump_json())
    run_dir = tmp / "run"
    home = (survey.takeoff.latitude_deg, survey.takeoff.longitude_deg, survey.takeoff.altitude_amsl_m)
    options = {"gps_noise_m": NOISE_M, "wind": WIND, "seed": 3, "battery_s": survey.drone.flight_time_s}
    with running_simulator(speed=speed, home=home, **options) as sim:
        command = _fly(survey_file, sim.connection_url, run_dir)
        if kill_after is not None:
            process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            while sum(r["event"] == "capture" for r in sim.truth()) < kill_after and process.poll() is None:
                time.sleep(0.05)
            os.kill(process.pid, signal.SIGKILL)
            process.wait()
            command = _fly(None, sim.connection_url, run_dir, "--resume", str(run_dir))  # type: ignore[arg-type]
        done = subprocess.run(command, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise SystemExit(f"fly failed ({done.returncode}): {done.stderr[-1500:]}")
        truth = [r for r in sim.truth() if r["event"] == "capture"]
    with Journal.open(run_dir) as journal:
        tags = journal.geotags()
        shutters = [d for _, _, d in journal.events("shutter")]
        reapproaches = [d for _, _, d in journal.events("reapproach") if "why" in d]
    planned = {it.id: it for m in survey.missions for it in m.photos}
    frame = LocalFrame(survey.origin.latitude_deg, survey.origin.longitude_deg, survey.origin.altitude_amsl_m)
    out: dict[str, list[float]] = {k: [] for k in ("h", "v", "d3", "yaw", "pitch", "true_d3")}
    for tag in tags:
        out["h"].append(tag.error_horizontal_m or 0.0)
        out["v"].append(tag.error_vertical_m or 0.0)
        out["d3"].append(tag.error_3d_m or 0.0)
        out["yaw"].append(tag.error_heading_deg or 0.0)
        out["pitch"].append(tag.error_gimbal_pitch_deg or 0.0)
        shot = next(
            (r for r in truth if abs(r["reported_lat"] - tag.latitude_deg) < 2e-7
             and abs(r["reported_lon"] - tag.longitude_deg) < 2e-7), None,
        )  # fmt: skip
        if shot is not None:
            pose = planned[tag.photo_id]
            x, y = frame.to_local(shot["lat"], shot["lon"])
            px, py = frame.to_local(pose.latitude_deg, pose.longitude_deg)
            dz = shot["alt_amsl"] - (survey.takeoff.altitude_amsl_m + pose.relative_altitude_m)
            out["true_d3"].append(float(np.sqrt((x - px) ** 2 + (y - py) ** 2 + dz**2)))
    out["photos"] = [float(len(tags)), float(len(planned)), float(len({t.photo_id for t in tags}))]
    # why each shutter fired: at the pose, or the wait for it ran out ("hold over")
    out["at_pose"] = [float(sum(d["why"] == "pose" for d in shutters)), float(len(shutters))]
    out["waited_s"] = [float(d.get("waited_s", 0.0)) for d in shutters if d["why"] == "pose"]
    out["reapproach"] = [float(len(reapproaches)), float(len({d["photo_id"] for d in reapproaches}))]
    return out


def _line(name: str, values: list[float], unit: str, absolute: bool = False) -> str:
    vals = np.abs(values) if absolute else np.asarray(values)
    return f"  {name:<34} median {np.median(np.abs(vals)):.2f} {unit}, max {np.max(np.abs(vals)):.2f} {unit}"


def bench_precision(survey: Survey, speed: float, keep: Path | None = None) -> None:
    runs = {}
    for label, kill in (("straight", None), ("kill -9 + resume", len(survey.photo_ids) // 3)):
        with tempfile.TemporaryDirectory() as tmp:
            started = time.monotonic()
            runs[label] = fly_precision(survey, Path(tmp), speed=speed, kill_after=kill)
            wall = time.monotonic() - started
            if keep is not None:  # the run directories (journal, geotags) for a closer look
                name = label.replace(" ", "").replace("+", "-")
                shutil.copytree(Path(tmp) / "run", keep / name, dirs_exist_ok=True)
        r = runs[label]
        n, planned, distinct = (int(x) for x in r["photos"])
        print(f"{label}: {n} geotags for {planned} planned photos ({distinct} distinct), {wall:.0f} s wall at {speed:g}x")
        print(_line("geotag vs plan, horizontal", r["h"], "m"))
        print(_line("geotag vs plan, vertical (AMSL)", r["v"], "m"))
        print(_line("geotag vs plan, 3-D", r["d3"], "m"))
        print(_line("heading error", r["yaw"], "deg"))
        print(_line("gimbal pitch error", r["pitch"], "deg"))
        print(_line("true position vs plan, 3-D (drift)", r["true_d3"], "m"))
        pose, fired = (int(x) for x in r["at_pose"])
        if fired:
            print(f"  shutter at the pose {pose} of {fired} (others: the wait ran out); "
                  f"wait for the pose median {np.median(r['waited_s'] or [0.0]):.1f} s, max {max(r['waited_s'] or [0.0]):.1f} s")
        holds, photos = (int(x) for x in r["reapproach"])
        print(f"  re-approached (the wait ran out, held at the pose anew): {holds} times, {photos} photos")
    _plot(runs)


def _plot(runs: dict[str, dict[str, list[float]]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    top = max(1.0, *(max(r["d3"], default=0.0) for r in runs.values()))  # never clip the worst photo
    for label, r in runs.items():
        axes[0].hist(r["d3"], bins=30, range=(0, top), histtype="step", label=label, linewidth=1.5)
        axes[1].scatter(r["h"], r["v"], s=8, label=label)
        axes[2].scatter(r["yaw"], r["pitch"], s=8, label=label)
    axes[0].axvline(0.3, color="grey", linestyle="--", linewidth=1)
    axes[0].axvline(0.8, color="grey", linestyle=":", linewidth=1)
    axes[0].set(xlabel="3-D geotag - planned (m)", ylabel="photos", title="3-D error (target median 0.3, max 0.8)")
    axes[1].set(xlabel="horizontal (m)", ylabel="vertical AMSL (m)", title="position error")
    axes[2].set(xlabel="heading (deg)", ylabel="gimbal pitch (deg)", title="view error (target 3 deg)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("116-photo box, simulator with 2 m GNSS drift, 5 m/s wind + gusts (benchmarks/bench_executor.py)")
    fig.tight_layout()
    PLOT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(PLOT, dpi=110)
    print(f"plot: {PLOT}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--precision", action="store_true", help="only the pose-precision runs")
    parser.add_argument("--survey", type=Path, help="survey.json to fly (default: the 116-photo box)")
    parser.add_argument(
        "--speed", type=float, default=1.0,
        help="simulator speed; 1 = real time, as on a vehicle (faster, the executor's wall-clock latency "
        "is that many times longer in the vehicle's time)",
    )  # fmt: skip
    parser.add_argument("--keep-runs", type=Path, help="copy the precision runs' directories here")
    parser.add_argument("--baseline", action="store_true", help="without --precise-capture (PX4's hold, then the shot)")
    args = parser.parse_args()
    if args.baseline:
        PRECISE.clear()
    survey = Survey.model_validate_json(args.survey.read_text()) if args.survey else box_116()
    bench_precision(survey, args.speed, args.keep_runs)
    if not args.precision:
        asyncio.run(bench_upload())
        asyncio.run(bench_photos())


if __name__ == "__main__":
    main()
