"""Precise capture at a corner photo, flown by the real executor (mavsdk native binding) against the
simulator over UDP: the wait for the pose must end before PX4 ends the wire's hold by itself.

PX4 SITL 1.17 (docs/px4.md, "differences seen"): PX4 starts a waypoint's hold the moment the
vehicle is inside the acceptance radius (MissionBlock ``_time_wp_reached``), so at a corner photo (the
next pose at the same spot, another heading) its hold runs from the executor's jump past the previous
photo's capture item. The executor saw the new waypoint only after that jump's confirmation, up to
2.05 s later, and its wait (2 s short of the wire's 15 s hold) then ran past PX4's: PX4 shot
wall-01-p007 itself, wherever the gusts had put the vehicle (0.58 m off).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from executor_fixtures import make_survey, run_async

from executor import run_survey
from executor.flight import FlightOptions
from executor.journal import Journal
from executor.precision import PoseTolerance
from executor.survey_run import RunSummary
from missions.model import Survey
from simulator.testing import running_simulator

SPEED = 2.0
LATE_S = 2.5  # wall seconds the jump's MISSION_CURRENT comes late: 5 vehicle seconds at SPEED


def corner_survey() -> Survey:
    """Two photos at one spot, 20 deg apart in heading (a corner of a wall's path)."""
    survey = make_survey(levels=(6.0,), per_side=1, flight_time_s=400.0)
    mission = survey.missions[0]
    first = mission.items[0]
    corner = first.model_copy(
        update={"id": "L0-P01", "heading_deg": first.heading_deg + 20.0, "path_s_m": first.path_s_m + 0.01}
    )
    return survey.model_copy(update={"missions": [mission.model_copy(update={"items": [first, corner]})]})


async def _fly_never_at_pose(
    survey: Survey, tmp_path: Path, *, reapproaches: int, **sim: object
) -> tuple[RunSummary, list[dict[str, Any]], Path]:
    """Fly ``survey`` with precise capture and a pose tolerance no vehicle meets, so every photo
    waits out its hold (and re-approaches ``reapproaches`` times): (summary, simulator truth, run dir)."""
    survey_file = tmp_path / "survey.json"
    survey_file.write_text(survey.model_dump_json(indent=1), encoding="utf-8")
    run_dir = tmp_path / "run"
    never = PoseTolerance(position_m=0.0, settled_m=0.0, widest_m=0.0, reapproaches=reapproaches)
    home = (survey.takeoff.latitude_deg, survey.takeoff.longitude_deg, survey.takeoff.altitude_amsl_m)
    with running_simulator(home=home, battery_s=survey.drone.flight_time_s, sysid=2, **sim) as running:
        summary = await run_survey(
            survey_file,
            running.connection_url,
            run_dir,
            auto_continue=True,
            console=False,
            precise_capture=True,
            options=FlightOptions(precise_capture=True, pose=never),
        )
        truth = running.truth()
    return summary, truth, run_dir


@run_async
async def test_the_wait_at_a_corner_photo_ends_before_px4s_hold_does(tmp_path: Path) -> None:
    """The jump past the first photo's capture item is seen LATE_S late (its MISSION_CURRENT held
    back), while PX4 (the simulator) holds at the corner waypoint from the jump on. A pose the
    vehicle never meets (zero tolerance, no re-approach) makes every photo wait to the end: the
    executor must still shoot the corner photo itself ("hold over"), before PX4's hold ends and it
    shoots by itself; one capture per photo."""
    survey = corner_survey()
    summary, truth, run_dir = await _fly_never_at_pose(
        survey, tmp_path, reapproaches=0, speed=SPEED, faults=[f"late_current:seconds={LATE_S},count=1"]
    )
    assert summary.complete
    late = [r for r in truth if r["event"] == "fault" and r.get("kind") == "late_current"]
    assert len(late) == 1, "the jump past the first capture item was not made late"
    captures = [r for r in truth if r["event"] == "capture"]
    assert len(captures) == 2, captures
    with Journal.open(run_dir) as journal:
        why = {d["photo_id"]: d["why"] for _, _, d in journal.events("shutter")}
        tagged = journal.geotagged_ids()
    assert tagged == {"L0-P00", "L0-P01"}
    assert why == {"L0-P00": "hold over", "L0-P01": "hold over"}, why  # the executor's own shots


@run_async
async def test_a_reapproach_keeps_a_nadir_photos_gimbal(tmp_path: Path) -> None:
    """PX4 SITL (roof-p015): a re-approach paused, uploaded and started again within 116 ms; PX4's
    gimbal-neutral timer (250 ms from the pause, never cancelled) went off after the new mission had
    replayed the -90 deg pitch, and the photo was taken at 0 deg and refused. A pose never met makes
    the only photo (nadir) wait out its hold and re-approach once: its capture must have the planned
    pitch at once (no refusal, no retake, one capture)."""
    survey = make_survey(levels=(6.0,), per_side=1, flight_time_s=400.0, gimbal_pitch_deg=-90.0)
    mission = survey.missions[0]
    survey = survey.model_copy(update={"missions": [mission.model_copy(update={"items": mission.items[:1]})]})
    # At 1x with no refused start after an upload: pause to start about as fast as on PX4 SITL
    summary, truth, run_dir = await _fly_never_at_pose(survey, tmp_path, reapproaches=1, speed=1.0, upload_window_s=0)
    with Journal.open(run_dir) as journal:
        refused = journal.events("capture_refused")
        assert refused == [], refused  # without the wait: "gimbal pitch 0 deg, planned -90 deg"
        assert len(journal.events("reapproach")) == 1
        assert journal.events("retake") == []
    assert summary.complete
    captures = [r for r in truth if r["event"] == "capture"]
    assert len(captures) == 1, captures
    assert abs(captures[0]["gimbal_pitch"] - -90.0) <= 2.0, captures[0]
