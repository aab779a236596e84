"""A whole survey, flight after flight: split, fly, land, swap the battery, resume, until every
photo pose has its geotag.

Why re-split before every flight: the photos still to take are "every planned photo minus the
geotagged ones", whatever happened before (a low-battery return, a failsafe, a camera miss, a
``kill -9`` of the executor). ``missions.split.split_survey(survey, done=...)`` cuts exactly
those into battery-sized flights on safe routes, so a resumed survey continues at the first photo
not taken and never repeats one. After a kill, the journal's open flight is re-attached when
the vehicle is still flying it (its mission, downloaded, matches one of the uploads recorded).
"""

from __future__ import annotations

import asyncio
import logging
import math
import shutil
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from mavsdk.plugins.mission_raw import MissionItem as MavItem

from executor.capture_accounting import write_camera_images
from executor.control import Hub
from executor.flight import FlightOptions, FlightRunner, Phase
from executor.geotags import export_all
from executor.journal import Journal
from executor.link import Link, PxMode
from executor.messages import Status
from executor.precision import with_pose_wait
from executor.preflight import flight_battery_need
from executor.upload import items_match, to_mavsdk
from missions.errors import ArchcaptureError, FlightError, SurveyFileError
from missions.io import save_survey
from missions.mavlink_items import RawItem, flight_items
from missions.model import Flight, Survey

__all__ = ["RunSummary", "SurveyRunner", "load_survey"]

log = logging.getLogger("executor.survey")

SwapCallback = Callable[[int, float], Awaitable[bool] | bool]

# A flight that ends without a new geotag or miss (say the battery check turned it home at
# once) would be split and flown again identically: after this many, stop instead of looping.
MAX_FLIGHTS_WITHOUT_PROGRESS = 2
STOP_ACTION_S = 4.0  # what --on-stop does must be done within this (SIGTERM exits within 5 s)


def load_survey(path: Path) -> Survey:
    """A survey file, through ``missions.io`` when present; SurveyFileError naming the field otherwise."""
    try:
        from missions import io as missions_io

        loader = getattr(missions_io, "load_survey", None)
    except ImportError:
        loader = None
    if loader is not None:
        return loader(path)  # type: ignore[no-any-return]
    from pydantic import ValidationError

    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SurveyFileError(f"cannot read: {exc.strerror or exc}", source=str(path)) from exc
    try:
        return Survey.model_validate_json(text)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first.get("loc", ())) or None
        raise SurveyFileError(first.get("msg", "invalid"), source=str(path), field=where) from exc


def _split(survey: Survey, done: set[str]) -> list[Flight]:
    from missions.split import split_survey

    return split_survey(survey, survey.drone, done=done)


@dataclass(frozen=True)
class RunSummary:
    """How a survey run ended."""

    run_dir: Path
    photos_planned: int
    photos_geotagged: int
    photos_given_up: list[str]
    flights: int
    outputs: dict[str, Path]
    aborted: bool = False

    @property
    def complete(self) -> bool:
        """Every planned photo has a geotag."""
        return self.photos_geotagged == self.photos_planned


class SurveyRunner:
    """Runs one survey in ``run_dir``: ``await SurveyRunner(...).run(link)``.

    ``auto_continue`` continues after a battery swap without an operator (once the battery is
    good); otherwise a ``continue`` command (MQTT, control socket, console prompt) or
    ``on_swap(next_flight, battery) -> True`` does. ``camera_miss`` = ``retake`` flies a pose
    the camera did not confirm again in a later flight (up to ``max_attempts`` times);
    ``record`` only notes the miss.
    """

    def __init__(
        self,
        *,
        survey: Survey,
        run_dir: Path,
        hub: Hub,
        survey_path: Path | None = None,
        resume: bool = False,
        auto_continue: bool = False,
        on_swap: SwapCallback | None = None,
        options: FlightOptions | None = None,
        max_attempts: int = 3,
        swap_timeout_s: float | None = None,
        battery_wait_s: float = 600.0,
        on_stop: Literal["continue", "hold", "return"] = "continue",
    ) -> None:
        if max_attempts < 1:
            raise ValueError("max_attempts must be >= 1")
        self.options = options or FlightOptions()
        # Flights are split and timed with the wait for the pose in every photo's hold (the journal
        # keeps the survey as planned).
        self.survey = with_pose_wait(survey, self.options) if self.options.precise_capture else survey
        self.run_dir = run_dir
        self.hub = hub
        self.auto_continue = auto_continue
        self.on_swap = on_swap
        self.give_up_after = 1 if self.options.camera_miss == "record" else max_attempts
        self.swap_timeout_s = swap_timeout_s
        self.battery_wait_s = battery_wait_s
        self._aborted = False
        self.on_stop = on_stop
        self._runner: FlightRunner | None = None  # the flight in progress, if any
        if resume:
            self.journal = Journal.open(run_dir)
        else:
            self.journal = Journal.create(
                run_dir, survey_json=survey.model_dump_json(), survey_name=survey.name
            )
            # missions' writer: the site file stays relative to the run's folder, so a run moved or
            # read from another directory still finds its site.
            save_survey(survey, run_dir / "survey.json")
            if survey_path is not None and survey_path.parent.joinpath("plans").is_dir():
                shutil.copytree(survey_path.parent / "plans", run_dir / "plans", dirs_exist_ok=True)
        self.hub.listen(self._journal_listener)

    def close(self) -> None:
        """Stop reporting into this run's journal and close it."""
        self.hub.unlisten(self._journal_listener)
        self.journal.close()

    def _journal_listener(self, kind: str, payload: object) -> None:
        if kind == "event":
            from executor.messages import Event

            if isinstance(payload, Event):
                self.journal.record_event(payload.kind, {"message": payload.message, **payload.detail})

    def _raw(self, flight: Flight) -> list[RawItem]:
        drone = self.survey.drone
        return flight_items(
            flight, cruise_speed_m_s=drone.cruise_speed_m_s, acceptance_radius_m=drone.acceptance_radius_m
        )

    def _status(self, phase: str) -> None:
        self.hub.set_phase(phase)
        self.hub.report(
            "status",
            Status(
                state="online", vehicle_id="", phase=phase, survey=self.survey.name, run_dir=str(self.run_dir)
            ),
        )

    async def run(self, link: Link) -> RunSummary:
        """Fly until every photo is geotagged (or given up after repeated misses)."""
        try:
            await self._reattach(link)
            stalled = 0
            while not self._aborted:
                done = self.journal.done_ids(give_up_after=self.give_up_after)
                flights = _split(self.survey, done)
                if not flights:
                    break
                flight = flights[0]
                if self.journal.flight_count() > 0 or not self._battery_ok(link, flight):
                    await self._swap_wait(link, flight, remaining=len(flights))
                before = self._progress_mark()
                self._flights_total = self.journal.flight_count() + len(flights)
                outcome = await self._fly(link, flight)
                stalled = stalled + 1 if self._progress_mark() == before else 0
                if stalled >= MAX_FLIGHTS_WITHOUT_PROGRESS:
                    raise FlightError(
                        f"{stalled} flights in a row took no photo and recorded no miss (the battery "
                        "or the vehicle cannot fly even the first pose of the remainder): stopping",
                        field="battery",
                    )
                export_all(self.journal.geotags(), self.run_dir)
                if outcome == "aborted":
                    self._aborted = True
                    self.hub.event(
                        "survey_aborted",
                        f"survey {self.survey.name} aborted by the operator; resume the run to continue",
                        run_dir=str(self.run_dir),
                    )
                    break
            if not self._aborted:
                self._status(Phase.DONE.value)
                self.hub.event(
                    "survey_done",
                    f"survey {self.survey.name} complete",
                    geotags=len(self.journal.geotagged_ids()),
                )
        except ArchcaptureError as exc:
            self._status(Phase.FAILED.value)
            self.journal.record_event("failed", {"error": exc.one_line()})
            self.hub.event("error", exc.one_line())
            self._handed_over(link, exc.one_line())
            raise
        except asyncio.CancelledError:  # SIGTERM, Ctrl-C: the operator stops the executor
            done = await self._stop_vehicle(link)
            self._handed_over(link, f"the executor was stopped{done}")
            raise
        finally:
            outputs = export_all(self.journal.geotags(), self.run_dir)
            outputs["camera_images.csv"] = write_camera_images(self.journal, self.run_dir)
        return self._summary(outputs)

    async def _stop_vehicle(self, link: Link) -> str:
        """``on_stop`` for a vehicle in the air: leave it flying the mission, make it hold, or send
        it home (the safe way home uploaded, PX4's RTL if that cannot be done within seconds).
        Bounded: a stop never waits long. Returns what was done, for the hand-over line."""
        snap = link.snapshot
        if self.on_stop == "continue" or not (snap.armed and snap.in_air) or not snap.link_alive():
            return ""
        try:
            async with asyncio.timeout(STOP_ACTION_S):
                if self.on_stop == "hold":
                    await link.call("hold", link.mission.pause_mission)
                    return "; the vehicle was told to HOLD where it is"
                if self._runner is not None and await self._runner.start_safe_home():
                    return "; the vehicle was sent the safe way home"
                await link.call("return to launch", link.action.return_to_launch)
                return "; the vehicle was told to return (autopilot RTL)"
        except (FlightError, TimeoutError) as exc:
            why = exc.message if isinstance(exc, FlightError) else f"no answer within {STOP_ACTION_S:.0f} s"
            return f"; telling it to {self.on_stop} failed ({why})"
        return ""

    def _handed_over(self, link: Link, why: str) -> None:
        """Never leave an armed vehicle without saying so: it is handed over, explicitly."""
        snap = link.snapshot
        if not snap.armed:
            return
        where = "in the air" if snap.in_air else "on the ground"
        message = (
            f"{why} with the vehicle ARMED {where} ({snap.mode.value}): it is handed over to the pilot "
            "and the autopilot's failsafes; resume the run to take it back"
        )
        self.journal.record_event(
            "handed_over", {"reason": why, "mode": snap.mode.value, "in_air": snap.in_air}
        )
        self.hub.event("handed_over", message)
        log.warning("%s", message)

    def _progress_mark(self) -> tuple[int, int]:
        """What a flight can change: photos geotagged and misses recorded (a retake counts)."""
        return len(self.journal.geotagged_ids()), sum(self.journal.misses().values())

    def _summary(self, outputs: dict[str, Path]) -> RunSummary:
        tagged = self.journal.geotagged_ids()
        planned = set(self.survey.photo_ids)
        given_up = sorted(self.journal.done_ids(give_up_after=self.give_up_after) - tagged)
        return RunSummary(
            self.run_dir,
            len(planned),
            len(tagged & planned),
            given_up,
            self.journal.flight_count(),
            outputs,
            aborted=self._aborted,
        )

    def _battery_ok(self, link: Link, flight: Flight) -> bool:
        battery = link.snapshot.battery_remaining
        return (
            not self.options.check_battery
            or not math.isfinite(battery)
            or battery >= flight_battery_need(flight, self.survey)
        )

    def _make_runner(
        self,
        link: Link,
        flight: Flight,
        raw: list[RawItem],
        *,
        number: int | None = None,
        attach_phase: Phase | None = None,
    ) -> FlightRunner:
        return FlightRunner(
            link=link,
            journal=self.journal,
            hub=self.hub,
            survey=self.survey,
            flight=flight,
            raw=raw,
            options=self.options,
            number=number,
            attach_phase=attach_phase,
            flights_total=getattr(self, "_flights_total", None),
        )

    async def _fly(
        self, link: Link, flight: Flight, *, attach: tuple[int, list[RawItem], Phase] | None = None
    ) -> str:
        raw = attach[1] if attach else self._raw(flight)
        number, phase = (attach[0], attach[2]) if attach else (None, None)
        runner = self._make_runner(link, flight, raw, number=number, attach_phase=phase)
        self._status(runner.phase.value)
        self._runner = runner
        try:
            outcome = await runner.run()
        except FlightError:
            if runner.number is not None and not link.snapshot.in_air:
                self.journal.end_flight(runner.number, "failed")
            raise
        log.info("flight %s ended: %s", runner.number, outcome)
        self._status(Phase.LANDED.value)
        return outcome

    async def _swap_wait(self, link: Link, flight: Flight, *, remaining: int) -> None:
        """Announce the battery swap and wait for the operator's go and a battery good enough."""
        self._status(Phase.SWAP_WAIT.value)
        need = flight_battery_need(flight, self.survey)
        self.hub.event(
            "battery_swap",
            f"battery swap: next flight needs {need:.0%} "
            f"({remaining} flight(s) to go); send 'continue' when ready",
            next_photos=len(flight.photo_ids),
            need=need,
            flights_left=remaining,
        )
        self.journal.set_meta("phase", Phase.SWAP_WAIT.value)
        async with asyncio.timeout(self.swap_timeout_s):
            if not self.auto_continue:
                await self._wait_for_go(link)
            await self._wait_for_battery(link, flight, need)
        self.hub.event("swap_done", "battery swap done: continuing")

    async def _wait_for_go(self, link: Link) -> None:
        while True:
            if self.hub.take({"continue"}) is not None:
                return
            if self.on_swap is not None:
                answer = self.on_swap(self.journal.flight_count() + 1, link.snapshot.battery_remaining)
                if asyncio.iscoroutine(answer) or isinstance(answer, Awaitable):
                    answer = await answer
                if answer:
                    return
            await asyncio.sleep(0.1)

    async def _wait_for_battery(self, link: Link, flight: Flight, need: float) -> None:
        try:
            await link.wait_for(
                lambda s: (
                    not s.armed
                    and (
                        not self.options.check_battery
                        or not math.isfinite(s.battery_remaining)
                        or s.battery_remaining >= need
                    )
                ),
                timeout_s=self.battery_wait_s,
                what=f"a battery of at least {need:.0%}",
                poll_s=0.1,
            )
        except FlightError as exc:
            raise FlightError(f"{exc.message} (is the battery swapped?)", field="battery") from exc

    async def _reattach(self, link: Link) -> None:
        """After a kill: follow the open flight if the vehicle still flies it, else close it."""
        opened = self.journal.open_flight()
        if opened is None:
            return
        number, uploads, flight_json = opened
        await link.wait_for(lambda s: s.link_alive(), timeout_s=30.0, what="the vehicle's heartbeat")
        await asyncio.sleep(1.5)  # let armed/in-air/mode telemetry arrive
        snap = link.snapshot
        if not (snap.armed or snap.in_air):
            if uploads:
                last = [RawItem.model_validate(d) for d in uploads[-1]]
                flight = Flight.model_validate_json(flight_json)
                await self._make_runner(link, flight, last, number=number).recover_on_ground()
            self.journal.end_flight(number, "interrupted")
            self.journal.record_event("resume", {"flight": number, "vehicle": "on the ground"})
            return
        got = await link.call("mission download", link.mission.download_mission, timeout_s=30.0)
        raw = _matching_upload(uploads, got)
        if raw is None:
            raise FlightError(
                f"the vehicle is flying a mission this run did not upload (flight {number}); "
                "land it manually, then --resume"
            )
        phase = {PxMode.HOLD: Phase.PAUSED, PxMode.RTL: Phase.RETURNING, PxMode.LAND: Phase.RETURNING}.get(
            snap.mode, Phase.SURVEYING
        )
        if not any(it.photo_id for it in raw):  # the safe way home was flying
            phase = Phase.RETURNING
        self.journal.record_event("resume", {"flight": number, "vehicle": "in the air", "phase": phase.value})
        outcome = await self._fly(link, Flight.model_validate_json(flight_json), attach=(number, raw, phase))
        export_all(self.journal.geotags(), self.run_dir)
        self._aborted = outcome == "aborted"


def _matching_upload(uploads: list[list[dict[str, object]]], got: list[MavItem]) -> list[RawItem] | None:
    for dumped in reversed(uploads):
        raw = [RawItem.model_validate(d) for d in dumped]
        if items_match(to_mavsdk(raw), got) is None:
            return raw
    return None
