"""Executor figures: upload time of a 99-item mission, and the per-photo overhead.

Run: ``.venv/bin/python benchmarks/bench_executor.py``. Starts the built-in simulator (real
MAVLink over UDP, the native mavsdk binding) and prints:

* the time to upload a 99-item raw mission, with and without the download-and-compare check
  (FINDINGS.md: PX4 SITL took 33-54 ms for 99 items);
* per photo, the simulated seconds the vehicle spends at a photo pose beyond the planned hold
  (the yaw/gimbal settle is inside the hold), from the simulator's truth log, and the wall time
  from CAMERA_IMAGE_CAPTURED arriving to its geotag being committed in the journal.
"""

from __future__ import annotations

import asyncio
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "executor"))

from executor_fixtures import make_survey

from executor import run_survey
from executor.journal import Journal
from executor.link import Link
from executor.upload import upload_verified
from missions.mavlink_items import Command, RawItem, flight_items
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


if __name__ == "__main__":
    asyncio.run(bench_upload())
    asyncio.run(bench_photos())
