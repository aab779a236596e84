"""A safe end to every flight (issue 19): any exception in the air, any stop, ends with the vehicle
home and disarmed or holding, said in one line, never a traceback with the vehicle airborne.

The exception is injected into the real executor (a method of the flight loop raising once the
vehicle is up); the vehicle is the simulator over UDP through the real mavsdk binding, in ideal
and in realistic conditions (2 m GNSS drift, 5 m/s wind with gusts).
"""

from __future__ import annotations

import asyncio
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from executor_fixtures import make_survey, run_async
from test_flights import NOISE_M, fly_command, realistic, simulator_for, truth_captures, write_survey

from executor import run_survey
from executor.flight import FlightOptions, FlightRunner
from executor.journal import Journal
from missions.geodesy import distance_m

pytestmark = pytest.mark.timeout(180)

CONDITIONS = pytest.mark.parametrize("noise_m", [0.0, NOISE_M], ids=["ideal", "gnss-drift-and-gusts"])


def _inject_after_photos(monkeypatch: pytest.MonkeyPatch, photos: int) -> dict[str, int]:
    """FlightRunner._maybe_progress raises (a bug, not a FlightError) once ``photos`` are taken."""
    raised = {"n": 0}
    original = FlightRunner._maybe_progress

    def broken(self: FlightRunner) -> None:
        if self.captured_this_flight >= photos and not raised["n"]:
            raised["n"] += 1
            raise ZeroDivisionError("injected: division by zero in the progress report")
        original(self)

    monkeypatch.setattr(FlightRunner, "_maybe_progress", broken)
    return raised


@CONDITIONS
@run_async
async def test_an_exception_in_the_air_flies_the_vehicle_home_and_says_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], noise_m: float
) -> None:
    survey = make_survey(levels=(6.0, 10.0), flight_time_s=400.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    raised = _inject_after_photos(monkeypatch, 2)
    with simulator_for(survey, speed=10.0, **realistic(noise_m)) as sim:
        summary = await asyncio.wait_for(
            run_survey(survey_file, sim.connection_url, run_dir, auto_continue=True, console=True), 150
        )
        state = sim.state()
        landed = [r for r in sim.truth() if r["event"] == "landed"]
    assert raised["n"] == 1
    assert not state["armed"] and state["landed"]
    first = landed[0]  # the flight the exception hit landed at home, not where it was
    assert distance_m(first["lat"], first["lon"], survey.takeoff.latitude_deg, survey.takeoff.longitude_deg) < 3.0
    out = capsys.readouterr()
    text = out.out + out.err
    assert "Traceback" not in text
    lines = [ln for ln in text.splitlines() if "injected: division by zero" in ln]
    assert len(lines) == 1 and "the vehicle is in the air: flying it home" in lines[0], text[-2000:]
    with Journal.open(run_dir) as journal:
        failed = [d for _, _, d in journal.events("failed_in_air") if "action" in d]
        outcomes = [o for _, o in journal.flight_outcomes()]
    assert failed and failed[0]["action"] == "return" and "ZeroDivisionError" in failed[0]["error"]
    assert outcomes[0] == "failed"
    # the rest of the survey was flown in the next flight(s): nothing lost
    assert summary.complete, outcomes


@run_async
async def test_an_exception_in_the_air_holds_the_vehicle_when_so_chosen(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    survey = make_survey(levels=(6.0,), flight_time_s=400.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    _inject_after_photos(monkeypatch, 2)
    options = FlightOptions(on_failure="hold")
    with simulator_for(survey, speed=10.0, **realistic(NOISE_M)) as sim:
        flying = asyncio.create_task(
            run_survey(survey_file, sim.connection_url, run_dir, console=False, options=options)
        )
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if (run_dir / "journal.sqlite").exists():
                with Journal.open(run_dir) as journal:
                    if journal.events("failed_in_air"):
                        break
            await asyncio.sleep(0.1)
        await asyncio.sleep(1.0)
        state = sim.state()
        flying.cancel()
        with pytest.raises(asyncio.CancelledError):
            await flying
    assert state["armed"] and not state["landed"] and state["mode"] == "AUTO.LOITER", state
    with Journal.open(run_dir) as journal:
        assert [d["action"] for _, _, d in journal.events("failed_in_air") if "action" in d] == ["hold"]


@pytest.mark.parametrize(("on_stop", "mode"), [("hold", "AUTO.LOITER"), ("return", "AUTO.MISSION")])
def test_sigterm_with_on_stop_holds_or_sends_the_vehicle_home(tmp_path: Path, on_stop: str, mode: str) -> None:
    """--on-stop hold: PX4 holds where it is; --on-stop return: the safe way home is uploaded and
    flown by the autopilot alone (it lands at the take-off point). Exit within 5 s either way."""
    survey = make_survey(levels=(6.0,), flight_time_s=400.0)
    survey_file = write_survey(tmp_path, survey)
    run_dir = tmp_path / "run"
    with simulator_for(survey, speed=4.0, **realistic(NOISE_M)) as sim:
        process = subprocess.Popen(
            fly_command(survey_file, sim, run_dir, "--on-stop", on_stop),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        deadline = time.monotonic() + 60
        while len(truth_captures(sim)) < 2 and time.monotonic() < deadline and process.poll() is None:
            time.sleep(0.05)
        stopped = time.monotonic()
        process.send_signal(signal.SIGTERM)
        output, _ = process.communicate(timeout=20)
        took = time.monotonic() - stopped
        state: dict[str, Any] = sim.state()
        assert state["mode"] == mode, (state, output[-1500:])
        if on_stop == "return":
            deadline = time.monotonic() + 90
            while sim.state()["armed"] and time.monotonic() < deadline:
                time.sleep(0.2)
            landed = [r for r in sim.truth() if r["event"] == "landed"][-1]
            home = (survey.takeoff.latitude_deg, survey.takeoff.longitude_deg)
            assert distance_m(landed["lat"], landed["lon"], *home) < 3.0
    assert took < 5.0, f"SIGTERM took {took:.1f} s"
    assert "Traceback" not in output
    expected = "HOLD where it is" if on_stop == "hold" else "sent the safe way home"
    assert expected in output, output[-2000:]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))
