"""One battery's flight as a small explicit state machine (after PX4's navigator modes).

::

    PREFLIGHT ─► UPLOADING ─► ARMING ─► STARTING ─► SURVEYING ◄──► PAUSED
                                           │            │   ╲         │
                                           └──abort──►  RETURNING ◄───┘  (abort, low battery,
                                                           │              autopilot failsafe)
                                                        LANDED  (disarmed on the ground: the flight is over)

Each phase has ``on_enter`` / ``on_tick`` / ``on_exit``; :func:`select_phase` is the one function
that picks the next phase, from a telemetry snapshot and the operator's command, and it selects
nothing while the link is down (the autopilot's own failsafe acts meanwhile). A start counts only on
fresh evidence (a heartbeat after the command, armed, in MISSION mode, and a mode change, the
vehicle in the air or MISSION_CURRENT active): PX4 stays in MISSION mode after landing, so a stale
heartbeat proves nothing. A flight is over only once the vehicle left the ground *in this flight*
and is down and disarmed again. Photos are mapped to survey ids by the mission sequence PX4 reports
(REACHED names the IMAGE_START_CAPTURE item after the hold) checked in 3-D and by view
(:mod:`executor.attribution`); a second capture of a pose (PX4 re-triggers the current photo on
resume) is refused by the journal; a photo missed or off its view is retaken at once, while the
vehicle is still there. A mission that stops advancing (PX4's runaway past a waypoint) is detected
(:mod:`executor.watchdog`) and the vehicle paused and flown the safe way home; so is any failure
while it is in the air: no flight ends with the vehicle armed and nobody watching it. The
resume point is kept so a pause, a failsafe or a battery swap continues at the first photo not
taken "to not lose images", by uploading the remainder (PX4 resets the mission on disarm and
sets the gimbal neutral in HOLD, so the remainder re-sends CONFIGURE and PITCHYAW).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from enum import StrEnum
from pathlib import PurePosixPath
from typing import Literal

from executor.abort import gimbal_state_before, remainder_items, safe_home_items
from executor.attribution import CaptureView, PhotoSlot, match_capture, nearest_photo, photo_slots
from executor.control import Hub
from executor.geotags import (
    angle_diff_deg,
    capture_fields,
    image_top_heading_deg,
    local_position,
    planned_error,
    quaternion_to_euler_deg,
)
from executor.journal import Journal
from executor.link import Capture, Link, PxMode, Reached, Snapshot
from executor.mavsdk_log import EXPECTED_REFUSALS
from executor.messages import Progress
from executor.preflight import check_vehicle_limits, read_vehicle_limits, run_preflight
from executor.timing import leg_time_s, remaining_time_s
from executor.upload import upload_verified
from executor.watchdog import StallWatch
from missions.errors import FlightError
from missions.geodesy import distance_m
from missions.geotag import Geotag
from missions.mavlink_items import Command as Cmd
from missions.mavlink_items import RawItem, flight_items
from missions.model import Flight, Survey

__all__ = ["FlightOptions", "FlightRunner", "Inputs", "Phase", "select_phase"]

log = logging.getLogger("executor.flight")


class Phase(StrEnum):
    """The phases of a flight (and, SWAP_WAIT/DONE/FAILED, of the survey around it)."""

    CONNECTING = "connecting"
    PREFLIGHT = "preflight"
    UPLOADING = "uploading"
    ARMING = "arming"
    STARTING = "starting"
    SURVEYING = "surveying"
    PAUSED = "paused"
    RETURNING = "returning"
    LANDED = "landed"
    SWAP_WAIT = "swap_wait"
    DONE = "done"
    FAILED = "failed"


# A vehicle this close to a waypoint (acceptance radius plus GNSS drift) is holding at it.
_SAME_POSE_M = 4.0
# MISSION_CURRENT.mission_state of a running and of a finished mission.
_MISSION_ACTIVE = 3
_MISSION_COMPLETE = 5

_GATES = {
    Phase.PREFLIGHT: Phase.UPLOADING,
    Phase.UPLOADING: Phase.ARMING,
    Phase.ARMING: Phase.STARTING,
    Phase.STARTING: Phase.SURVEYING,
}
_AIRBORNE = {Phase.SURVEYING, Phase.PAUSED, Phase.RETURNING}


@dataclass(frozen=True)
class Inputs:
    """Everything :func:`select_phase` decides from."""

    armed: bool
    in_air: bool
    link_alive: bool
    gate_done: bool = False
    command: str | None = None
    low_battery: bool = False
    autopilot_mode: PxMode | None = None  # a mode the autopilot chose itself (debounced)
    left_ground: bool = True  # the vehicle was in the air during this flight
    stalled: bool = False  # the mission stopped advancing (executor.watchdog)


def select_phase(phase: Phase, inputs: Inputs) -> Phase:
    """The next phase; pure, so every rule is tested on its own.

    >>> i = Inputs(armed=True, in_air=True, link_alive=True)
    >>> pause = Inputs(armed=True, in_air=True, link_alive=True, command="pause")
    >>> select_phase(Phase.SURVEYING, i), select_phase(Phase.SURVEYING, pause)
    (<Phase.SURVEYING: 'surveying'>, <Phase.PAUSED: 'paused'>)
    >>> select_phase(Phase.SURVEYING, Inputs(armed=False, in_air=False, link_alive=False))  # link down: wait
    <Phase.SURVEYING: 'surveying'>
    """
    if phase in _GATES:
        if phase is Phase.STARTING and inputs.command == "abort":
            return Phase.RETURNING
        return _GATES[phase] if inputs.gate_done else phase
    if phase not in _AIRBORNE or not inputs.link_alive:
        return phase
    if not inputs.armed and not inputs.in_air:
        # Down and disarmed ends a flight only if it left the ground in it (PX4 sits in MISSION
        # mode, disarmed, after the previous flight: that is no flight of ours).
        return Phase.LANDED if inputs.left_ground or phase is Phase.RETURNING else phase
    if phase is Phase.RETURNING:
        return phase
    if (
        inputs.command == "abort"
        or inputs.low_battery
        or inputs.stalled
        or inputs.autopilot_mode in (PxMode.RTL, PxMode.LAND)
    ):
        return Phase.RETURNING
    if phase is Phase.SURVEYING and (inputs.command == "pause" or inputs.autopilot_mode is PxMode.HOLD):
        return Phase.PAUSED
    if phase is Phase.PAUSED and inputs.command == "resume":
        return Phase.SURVEYING
    return phase


@dataclass(frozen=True)
class FlightOptions:
    """Tunables of a flight, with units."""

    camera_miss: Literal["retake", "record"] = "retake"
    # Wall photos: the larger of this and the vehicle's MIS_YAW_ERR plus yaw_margin_deg. PX4 starts
    # a waypoint's hold once the heading is within MIS_YAW_ERR and photographs after the hold
    # without turning further: that is what it guarantees, and a stricter check only retakes
    # photos that the next try gets just as wrong.
    heading_tolerance_deg: float = 10.0
    yaw_margin_deg: float = 3.0
    # A nadir photo's heading only turns its footprint about its centre: the lawnmower's
    # overlaps absorb a large error, so such a photo is not retaken for it.
    nadir_heading_tolerance_deg: float = 45.0
    gimbal_tolerance_deg: float = 5.0
    miss_grace_s: float = 2.0
    start_attempts: int = 5
    mode_confirm_s: float = 5.0
    upload_settle_s: float = 1.0  # between an upload and arming for its start (PX4 needs ~1-2 s)
    arm_timeout_s: float = 60.0
    tick_s: float = 0.05
    failsafe_debounce_s: float = 1.0
    takeoff_tolerance_m: float = 15.0
    check_battery: bool = True
    auto_resume: bool = False  # resume by itself a flight found paused after a restart (scripted runs)
    immediate_retakes: int = 1  # per photo and flight: fly back to a missed pose at once
    takeoff_timeout_s: float = 30.0  # started, but not in the air after this: start again
    stall_growth_m: float = 5.0  # the target this much further away than it came closest: stalled
    stall_min_s: float = 30.0  # no item progress for this long (or twice the leg's time): stalled


@dataclass
class _PhotoWatch:
    """A photo whose capture item PX4 reported done: its capture is due before ``deadline``."""

    photo_id: str
    deadline: float


@dataclass
class _Track:
    """What this flight has seen of the current upload (reset whenever a new mission goes up)."""

    reached: set[int] = field(default_factory=set)
    last_reached: int = -1
    watches: dict[str, _PhotoWatch] = field(default_factory=dict)
    captured: set[str] = field(default_factory=set)
    uploaded_t: float = 0.0
    mission_id: int = 0  # PX4's id of this upload, from the first MISSION_CURRENT after it
    double_ok: str | None = None  # the first photo of an upload resumed in the air (PX4 re-triggers it)


class FlightRunner:
    """Flies one :class:`~missions.model.Flight`; ``await runner.run()`` returns how it ended."""

    def __init__(
        self,
        *,
        link: Link,
        journal: Journal,
        hub: Hub,
        survey: Survey,
        flight: Flight,
        raw: list[RawItem],
        options: FlightOptions | None = None,
        number: int | None = None,
        attach_phase: Phase | None = None,
        photos_total: int | None = None,
        flights_total: int | None = None,
    ) -> None:
        self.link, self.journal, self.hub, self.survey, self.flight = link, journal, hub, survey, flight
        self.raw = raw
        self.options = options or FlightOptions()
        self.number = number
        self.attach_phase = attach_phase
        self.photos_total = photos_total if photos_total is not None else len(survey.photo_ids)
        self.flights_total = flights_total
        self.phase = Phase.PREFLIGHT
        self.outcome = "completed"
        self._track = _Track()
        self._gate_done = False
        self._command: str | None = None
        self._low_battery_ticks = 0
        self._low_battery = False
        self._expect: set[PxMode] = {PxMode.MISSION, PxMode.TAKEOFF}
        self._odd_mode_since: float | None = None
        self._autopilot_mode: PxMode | None = None
        self._previous = Phase.PREFLIGHT
        self._link_events_seen = 0
        self._last_progress = 0.0
        self._flight_photo_ids = set(flight.photo_ids)
        self.captured_this_flight = 0
        self._slots: list[PhotoSlot] = photo_slots(raw)
        # The whole flight as first uploaded, and how far along it the vehicle got (as an index into
        # flight.items): the safe way home retraces it across every remainder uploaded since.
        drone = survey.drone
        self._flight_raw = flight_items(
            flight, cruise_speed_m_s=drone.cruise_speed_m_s, acceptance_radius_m=drone.acceptance_radius_m
        )
        self._flown_item = -1
        self._left_ground = attach_phase is not None
        self._started_t = 0.0
        self._start_retries = 0
        self._stall = StallWatch(growth_m=self.options.stall_growth_m, min_s=self.options.stall_min_s)
        self._stalled: str | None = None
        self._retakes: dict[str, int] = {}
        self._retake_queue: list[str] = []
        self._recovering: set[int] = set()
        self._safe_home_pending = False
        self._return_stalled = False
        self._was_in_air = attach_phase is not None  # at the last tick with the link up
        self._lost_in_air = False  # the link went down while the vehicle was flying

    # -- the loop ---------------------------------------------------------------------------
    async def run(self) -> str:
        """Fly until landed and disarmed; FlightError when the flight could not be started."""
        self.phase = self.attach_phase or Phase.PREFLIGHT
        if self.attach_phase is not None:
            self._gate_done = True
            await self._track_from_current()
            await self._recover_captures()
            if self.attach_phase is Phase.PAUSED and self.options.auto_resume:
                self._command = "resume"
            self._expect = (
                {PxMode.MISSION, PxMode.TAKEOFF}
                if self.attach_phase is Phase.SURVEYING
                else {PxMode.HOLD, PxMode.MISSION, PxMode.RTL, PxMode.LAND}
            )
            self.hub.event(
                "reattached", f"re-attached to flight {self.number} in the air", phase=self.phase.value
            )
        else:
            await self._enter(self.phase)
        self.hub.set_phase(self.phase.value)
        while self.phase is not Phase.LANDED:
            try:
                await self._step()
            except FlightError as exc:
                if not self._in_the_air():
                    raise
                await self._fail_in_the_air(exc)
        return self.outcome

    async def _step(self) -> None:
        await self._tick()
        nxt = select_phase(self.phase, self._inputs())
        self._command = None
        if nxt is not self.phase:
            await self._switch(nxt)
        await self._idle()

    def _in_the_air(self) -> bool:
        snap = self.link.snapshot
        return snap.in_air or (snap.armed and self._left_ground)

    async def _fail_in_the_air(self, exc: FlightError) -> None:
        """Something failed with the vehicle flying: never leave it so; fly the safe way home."""
        self.journal.record_event("failed_in_air", {"phase": self.phase.value, "error": exc.message})
        self.hub.event(
            "warning", f"flight {self.number}: {exc.message}; the vehicle is in the air: flying it home"
        )
        if self.phase is Phase.RETURNING:
            await asyncio.sleep(1.0)  # the return itself failed: try it again
            return
        self.outcome = "failed"
        self._previous, self.phase = self.phase, Phase.RETURNING
        self.hub.set_phase(self.phase.value)
        self._safe_home_pending = True

    async def _idle(self) -> None:
        """Wait one tick, but handle a capture or reached item the moment it arrives (latency)."""
        if self.phase not in _AIRBORNE and self.phase is not Phase.STARTING:
            await asyncio.sleep(self.options.tick_s)
            return
        try:
            async with asyncio.timeout(self.options.tick_s):
                event = await self.link.events.get()
        except TimeoutError:
            return
        self._handle_event(event)

    async def _track_from_current(self) -> None:
        """After a restart: the position item last passed, from MISSION_CURRENT (PX4 sends it at 1 Hz)."""
        try:
            snap = await self.link.wait_for(
                lambda s: 0 <= s.mission_current < len(self.raw), timeout_s=5.0, what="MISSION_CURRENT"
            )
        except FlightError:
            return
        # Everything before the current item is done (PX4 keeps a waypoint current while holding at
        # it, and its capture item is not done until after the hold).
        self._track.last_reached = snap.mission_current - 1
        self._track.reached.update(range(snap.mission_current))
        self._note_flown(snap.mission_current - 1)
        self._track.uploaded_t = time.monotonic()
        # Photos passed while no executor listened are no live capture's: theirs are asked for by
        # image index (_recover_captures) and tied by 3-D view, or the photos are retaken later.
        done = self.journal.geotagged_ids()
        passed = self._track.last_reached
        self._track.captured.update(
            s.photo_id for s in self._slots if s.photo_id in done or s.capture_seq <= passed
        )

    async def _recover_captures(self) -> None:
        """Captures taken while no executor listened are not sent again by PX4: ask for them by image
        index (MAV_CMD_REQUEST_MESSAGE); a pose whose capture cannot be had is retaken later."""
        try:
            last = int(self.journal.meta("last_capture_index"))
        except (KeyError, ValueError):
            last = -1
        index = last + 1
        recovered: list[int] = []
        while index - last <= 200 and await self.link.request_capture(index):
            self._recovering.add(index)
            recovered.append(index)
            index += 1
        if recovered:
            self.journal.record_event("captures_requested", {"indices": recovered})
            self.hub.event(
                "captures_recovered",
                f"flight {self.number}: asked the vehicle again for {len(recovered)} capture(s) taken "
                f"while the executor was down (image index {recovered[0]}-{recovered[-1]})",
            )
        else:
            self.journal.record_event("captures_requested", {"indices": [], "after": last})

    async def _switch(self, nxt: Phase) -> None:
        """Leave the phase, enter ``nxt``; in the air a refused pause/resume keeps the old phase."""
        log.info("phase %s -> %s", self.phase.value, nxt.value)
        self._previous = self.phase
        self.phase = nxt
        self.hub.set_phase(nxt.value)
        self._gate_done = False
        try:
            await self._enter(nxt)
        except FlightError as exc:
            if nxt not in (Phase.PAUSED, Phase.SURVEYING) or self._previous not in _AIRBORNE:
                raise
            # The vehicle flies on (or holds) as it was: stay where we were and say so.
            self.journal.record_event("command_failed", {"phase": nxt.value, "error": exc.message})
            self.hub.event(
                "command_failed", f"could not enter {nxt.value}: {exc.message}; still {self._previous.value}"
            )
            self.phase = self._previous
            self.hub.set_phase(self.phase.value)
            self._expect = {PxMode.HOLD} if self.phase is Phase.PAUSED else {PxMode.MISSION, PxMode.TAKEOFF}

    def _inputs(self) -> Inputs:
        snap = self.link.snapshot
        cmd = self._command
        if cmd is None:
            taken = self.hub.take({"pause", "resume", "abort"})
            cmd = taken.command if taken else None
        return Inputs(
            armed=snap.armed,
            in_air=snap.in_air,
            link_alive=snap.link_alive(),
            gate_done=self._gate_done,
            command=cmd,
            low_battery=self._low_battery,
            autopilot_mode=self._autopilot_mode,
            left_ground=self._left_ground,
            stalled=self._stalled is not None,
        )

    async def _enter(self, phase: Phase) -> None:
        handler = {
            Phase.PREFLIGHT: self._enter_preflight,
            Phase.UPLOADING: self._enter_uploading,
            Phase.ARMING: self._enter_arming,
            Phase.STARTING: self._enter_starting,
            Phase.SURVEYING: self._enter_surveying,
            Phase.PAUSED: self._enter_paused,
            Phase.RETURNING: self._enter_returning,
            Phase.LANDED: self._enter_landed,
        }[phase]
        await handler()

    async def _tick(self) -> None:
        self._forward_link_events()
        snap = self.link.snapshot
        if snap.in_air and self.phase in (*_AIRBORNE, Phase.STARTING):
            self._left_ground = True
        if snap.link_alive():
            self._was_in_air = snap.in_air
        elif self._was_in_air:
            self._lost_in_air = True
        self._note_mission_id(snap)
        if self.phase in _AIRBORNE or self.phase is Phase.STARTING:
            self._drain_events()
            self._check_watches(time.monotonic())
        if self.phase in (Phase.SURVEYING, Phase.PAUSED):  # hovering drains too
            self._check_battery()
        if self.phase in (Phase.SURVEYING, Phase.PAUSED):
            self._check_autopilot_mode()
        if self.phase is Phase.SURVEYING:
            await self._check_takeoff()
            self._check_stall()
            await self._retake_now()
        if self.phase is Phase.RETURNING:
            await self._tick_returning()
            await self._check_return_stall()
        self._maybe_progress()

    def _note_mission_id(self, snap: Snapshot) -> None:
        """PX4's id of the mission now stored, from the first MISSION_CURRENT after our upload."""
        track = self._track
        if not track.mission_id and snap.mission_id and snap.mission_current_t > track.uploaded_t > 0:
            track.mission_id = snap.mission_id

    def _ours(self, snap: Snapshot) -> bool:
        """Whether mission progress in ``snap`` refers to this upload (when PX4 sends a mission id)."""
        return not (self._track.mission_id and snap.mission_id and snap.mission_id != self._track.mission_id)

    async def _check_takeoff(self) -> None:
        """Started but never in the air, and disarmed again (PX4's preflight auto-disarm, a start it
        refused after all): start again, a bounded number of times; never call it a flight."""
        snap = self.link.snapshot
        if self._left_ground:
            return
        waited = time.monotonic() - self._started_t
        fresh = snap.heartbeat_t > self._started_t
        if not (fresh and not snap.armed and waited > 1.0) and waited < self.options.takeoff_timeout_s:
            return
        self._start_retries += 1
        self.journal.record_event(
            "no_takeoff", {"attempt": self._start_retries, "waited_s": round(waited, 1)}
        )
        if self._start_retries >= self.options.start_attempts:
            if snap.armed and not snap.in_air:
                await self._disarm_quietly()
            raise FlightError(f"flight {self.number}: started {self._start_retries} times, never took off")
        self.hub.event("warning", f"flight {self.number}: did not take off after the start; starting again")
        await self._start_mission("start mission")

    def _target_seq(self, snap: Snapshot) -> int | None:
        """The position item being flown to: after the last item done, not before MISSION_CURRENT."""
        current = self._track.last_reached + 1
        if snap.mission_current_t > self._track.uploaded_t and self._ours(snap):
            current = max(current, snap.mission_current)
        return next((it.seq for it in self.raw[current:] if it.is_position), None)

    def _stall_reason(self, snap: Snapshot) -> str | None:
        """Why the mission stopped advancing, or None (executor.watchdog)."""
        if not (self._left_ground and snap.in_air and snap.armed) or not snap.has_position:
            self._stall.reset()
            return None
        if not snap.link_alive():
            return None
        seq = self._target_seq(snap)
        if seq is None or self.raw[seq].command != Cmd.NAV_WAYPOINT:
            self._stall.reset()
            return None
        item = self.raw[seq]
        distance = distance_m(snap.latitude_deg, snap.longitude_deg, item.x, item.y)
        previous = next((it for it in reversed(self.raw[:seq]) if it.is_position), None)
        leg = leg_time_s(previous, item, self.survey)
        return self._stall.update(now=time.monotonic(), target_seq=seq, distance_m=distance, leg_time_s=leg)

    def _check_stall(self) -> None:
        snap = self.link.snapshot
        if self._stalled is not None:
            return
        why = self._stall_reason(snap)
        if why is None:
            return
        seq = self._stall.target_seq
        self._stalled = why
        self.outcome = "stalled"
        self.journal.record_event("mission_stalled", {"seq": seq, "reason": why})
        self.hub.event(
            "mission_stalled",
            f"flight {self.number}: the mission stopped advancing ({why}): pausing, flying the safe way home",
            seq=seq,
        )

    async def _check_return_stall(self) -> None:
        """The safe way home can stall too: then the autopilot's own RTL brings the vehicle back,
        said loudly (PX4's straight RTL is the last resort, never the plan)."""
        snap = self.link.snapshot
        if self._safe_home_pending or snap.mode is not PxMode.MISSION or self._return_stalled:
            return
        why = self._stall_reason(snap)
        if why is None:
            return
        self._return_stalled = True
        self.journal.record_event("return_stalled", {"reason": why})
        self.hub.event("warning", f"flight {self.number}: the safe way home stalled ({why}): commanding RTL")
        self._expect = {PxMode.RTL, PxMode.LAND, PxMode.MISSION}
        await self.link.call("return to launch", self.link.action.return_to_launch)

    # -- gates ------------------------------------------------------------------------------
    async def _enter_preflight(self) -> None:
        snap = await self.link.wait_for(
            lambda s: s.has_position and s.link_alive(), timeout_s=30.0, what="a global position"
        )
        report = run_preflight(
            self.survey,
            self.flight,
            self.raw,
            snap,
            takeoff_tolerance_m=self.options.takeoff_tolerance_m,
            check_battery_now=self.options.check_battery,
        )
        if getattr(self.link, "vehicle_limits", None) is None:
            self.link.vehicle_limits = await read_vehicle_limits(self.link)
        for warning in check_vehicle_limits(self.survey, self.raw, self.link.vehicle_limits):
            self.hub.event("warning", warning)
        self.journal.record_event("preflight_ok", report.__dict__)
        self._gate_done = True

    async def _upload(self, items: list[RawItem], what: str) -> None:
        dumped = [it.model_dump() for it in items]
        if self.number is None:
            self.number = self.journal.start_flight(
                self.flight.photo_ids, dumped, self.flight.model_dump_json()
            )
        else:
            self.journal.add_upload(self.number, dumped)
        seconds = await upload_verified(self.link, items)
        self._drain_events()  # captures that came in meanwhile belong to the old upload's photos
        self.raw = items
        self._slots = photo_slots(items)
        resumed = what.startswith(("remainder", "retake"))
        first = self._slots[0].photo_id if resumed and self._slots else None
        self._track = _Track(uploaded_t=time.monotonic(), double_ok=first)
        self._stall.reset()
        self.link.drain()
        self.journal.record_event(
            "uploaded",
            {"flight": self.number, "what": what, "items": len(items), "seconds": round(seconds, 3)},
        )

    async def _enter_uploading(self) -> None:
        await self._upload(self.raw, "flight")
        self.hub.event(
            "flight_uploaded",
            f"flight {self.number}: {len(self.raw)} items uploaded",
            flight=self.number,
            photos=len(self.flight.photo_ids),
        )
        self._gate_done = True

    async def _enter_arming(self) -> None:
        await self.link.wait_for(
            lambda s: s.armable or s.armed,
            timeout_s=self.options.arm_timeout_s,
            what="the vehicle to become armable",
        )
        await self._settle_upload()
        if not self.link.snapshot.armed:
            await self._arm()
        self._gate_done = True

    async def _settle_upload(self) -> None:
        """Arm only once the autopilot shows the new mission (MISSION_CURRENT with its item count)
        and a moment has passed: PX4 refuses Mission mode right after an upload ("Switching to
        Mission is currently not available", FINDINGS run0), and every refused start is armed time
        on the ground, battery the flight then lacks. Waiting disarmed costs nothing."""
        uploaded = self._track.uploaded_t
        try:
            await self.link.wait_for(
                lambda s: s.mission_current_t > uploaded and s.mission_total == len(self.raw),
                timeout_s=5.0,
                what="MISSION_CURRENT of the new mission",
            )
        except FlightError as exc:
            log.info("%s (arming anyway)", exc.message)
        rest = self.options.upload_settle_s - (time.monotonic() - uploaded)
        if rest > 0:
            await asyncio.sleep(rest)

    async def _arm(self) -> None:
        """Arm (the ack is enough here: the start that follows at once is confirmed from HEARTBEAT;
        waiting longer would let PX4's preflight auto-disarm, COM_DISARM_PRFLT, strike first)."""
        for attempt in range(1, 4):
            try:
                await self.link.call("arm", self.link.action.arm)
                return
            except FlightError as exc:
                log.warning("arming attempt %d failed: %s", attempt, exc.message)
                await asyncio.sleep(0.5 * attempt)
        raise FlightError(f"flight {self.number}: the vehicle refused to arm three times")

    async def _start_mission(self, what: str, *, yield_to_failsafe: bool = False) -> bool:
        """Start (or restart) the uploaded mission and confirm MISSION mode from HEARTBEAT.

        PX4 may ack the mode switch and then reject it ("Switching to Mission is currently not
        available"), so only the heartbeat counts; a STATUSTEXT saying so ends the wait at once,
        and the start is retried with backoff. With ``yield_to_failsafe`` an autopilot RTL/LAND
        wins: False is returned.
        """
        last = ""
        for attempt in range(1, self.options.start_attempts + 1):
            if yield_to_failsafe and self.link.snapshot.mode in (PxMode.LAND, PxMode.RTL):
                return False
            try:
                if attempt > 1 and not self.link.snapshot.armed and not self.link.snapshot.in_air:
                    await self._arm()
                sent = time.monotonic()
                before = self.link.snapshot.mode
                await self.link.call(what, self.link.mission.start_mission)

                def started_or_refused(s: Snapshot, t0: float = sent, b: PxMode = before) -> bool:
                    return self._started(s, t0, b) or self.link.last_rejection[0] > t0

                snap = await self.link.wait_for(
                    started_or_refused,
                    timeout_s=self.options.mode_confirm_s,
                    what="fresh evidence of the start (HEARTBEAT, MISSION_CURRENT, in air)",
                    poll_s=0.01,
                )
                if self._started(snap, sent, before):
                    self._expect = {PxMode.MISSION, PxMode.TAKEOFF}
                    self._started_t = sent
                    return True
                raise FlightError(f"acknowledged, then refused: {self.link.last_rejection[1]}")
            except FlightError as exc:
                last = exc.message
                self.journal.record_event("start_rejected", {"attempt": attempt, "error": last})
                if EXPECTED_REFUSALS.search(last):  # PX4 not ready right after an upload: expected
                    log.info("%s: the autopilot is not ready yet (%s); retrying", what, last)
                else:
                    log.warning("%s attempt %d: %s", what, attempt, last)
                await asyncio.sleep(0.1 * 2 ** (attempt - 1))
        raise FlightError(f"flight {self.number}: {what} failed {self.options.start_attempts} times: {last}")

    def _started(self, s: Snapshot, sent: float, before: PxMode) -> bool:
        """Fresh evidence that the mission runs: a heartbeat after the command saying armed and
        MISSION, and either a mode change, the vehicle in the air, or MISSION_CURRENT after the
        command saying this upload is active. A MISSION heartbeat alone is stale: PX4 stays in
        MISSION mode, disarmed, after the previous flight landed."""
        if not (s.heartbeat_t > sent and s.armed and s.mode in (PxMode.MISSION, PxMode.TAKEOFF)):
            return False
        if before not in (PxMode.MISSION, PxMode.TAKEOFF) or s.in_air:
            return True
        return (
            s.mission_current_t > sent
            and s.mission_state == _MISSION_ACTIVE
            and s.mission_total == len(self.raw)
            and self._ours(s)
        )

    async def _enter_starting(self) -> None:
        try:
            await self._start_mission("start mission")
        except FlightError:
            if not self.link.snapshot.in_air:
                await self._disarm_quietly()
            raise
        self.hub.event("flight_started", f"flight {self.number} started", flight=self.number)
        self._gate_done = True

    async def _disarm_quietly(self) -> None:
        try:
            await self.link.call("disarm", self.link.action.disarm)
        except FlightError as exc:
            log.warning("disarm: %s", exc.message)

    # -- airborne phases ---------------------------------------------------------------------
    def _resume_seq(self) -> int:
        """The position item to resume at: the waypoint of the photo done last if it has no geotag
        (its capture missing or off), else the position item after the last item done."""
        lr = self._track.last_reached
        positions = [it.seq for it in self.raw if it.is_position]
        last_photo = next((sl for sl in reversed(self._slots) if sl.capture_seq <= lr), None)
        if last_photo is not None and last_photo.photo_id not in self.journal.geotagged_ids():
            return last_photo.waypoint_seq
        later = [seq for seq in positions if seq > lr]
        return later[0] if later else (lr if lr >= 0 else positions[0])

    async def _enter_surveying(self) -> None:
        if self._previous is not Phase.PAUSED:
            return
        target = self._resume_seq()
        items = remainder_items(self.raw, target) if target > 0 else self.raw
        await self._upload(items, f"remainder from item {target}")
        await self._start_mission("resume mission")
        self._odd_mode_since = None
        self._autopilot_mode = None
        self.hub.event("resumed", f"flight {self.number} resumed at item {target}", flight=self.number)

    async def _enter_paused(self) -> None:
        self._expect = {PxMode.HOLD}
        if self._autopilot_mode is PxMode.HOLD:
            self.hub.event("failsafe", "the autopilot switched to HOLD: paused, waiting for resume or abort")
        else:
            await self.link.call("pause mission", self.link.mission.pause_mission)
            await self.link.wait_for(
                lambda s: s.mode is PxMode.HOLD or not s.link_alive(), timeout_s=10.0, what="HOLD mode"
            )
            self.hub.event("paused", f"flight {self.number} paused", flight=self.number)
        self._autopilot_mode = None
        self._odd_mode_since = None

    async def _enter_returning(self) -> None:
        snap = self.link.snapshot
        if not snap.in_air:
            self.outcome = "aborted"
            await self._disarm_quietly()
            return
        if self._autopilot_mode is PxMode.LAND:
            self.outcome = "failsafe"
            self.hub.event("failsafe", "the autopilot is landing (failsafe): waiting for touchdown")
            self._safe_home_pending = False
            return
        if self.outcome not in ("stalled", "failed"):
            self.outcome = (
                "low_battery"
                if self._low_battery
                else "failsafe"
                if self._autopilot_mode is PxMode.RTL
                else "aborted"
            )
        self._safe_home_pending = True
        await self._tick_returning()

    def _autopilot_landing(self) -> bool:
        """An autopilot LAND (emergency battery, for one) is never overridden."""
        if self.link.snapshot.mode is PxMode.LAND and self._safe_home_pending:
            self._safe_home_pending = False
            self.hub.event("failsafe", "the autopilot is landing: the safe way home is not flown")
            return True
        return False

    async def _tick_returning(self) -> None:
        """Upload and start the safe way home, retrying while the link is down."""
        if not self._safe_home_pending or not self.link.snapshot.link_alive():
            return
        if self._autopilot_landing():
            return
        try:
            if self.link.snapshot.mode not in (PxMode.HOLD, PxMode.LAND, PxMode.RTL):
                await self.link.call("pause mission", self.link.mission.pause_mission)
                await self.link.wait_for(
                    lambda s: s.mode is not PxMode.MISSION, timeout_s=10.0, what="HOLD mode"
                )
            if self._autopilot_landing():
                return
            home, last = self._safe_home()
            await self._upload(home, f"safe way home from item {last}")
            if self._autopilot_landing():
                return
            if not await self._start_mission(
                "start safe way home", yield_to_failsafe=self._autopilot_mode is None
            ):
                self._safe_home_pending = False
                self.hub.event("failsafe", "the autopilot's failsafe took over the return")
                return
            self._expect = {PxMode.MISSION, PxMode.LAND}
            self._safe_home_pending = False
            self.hub.event(
                "returning",
                f"flight {self.number}: flying the safe way home ({self.outcome})",
                flight=self.number,
                reason=self.outcome,
                waypoints=len(home),
            )
        except FlightError as exc:
            log.warning("safe way home not started yet: %s", exc.message)
            self.journal.record_event("return_retry", {"error": exc.message})
            await asyncio.sleep(1.0)

    async def _enter_landed(self) -> None:
        self._drain_events()
        self._check_watches(math.inf)
        snap = self.link.snapshot
        if self._lost_in_air and not (
            snap.mode is PxMode.MISSION and snap.mission_state == _MISSION_COMPLETE
        ):
            # Lost in the air, found disarmed on the ground with no mission finished: it did not land
            # by its mission (a restart of the autopilot, a crash, a pilot): say so, re-fly the rest.
            self.outcome = "interrupted"
            self.journal.record_event("vehicle_restarted", {"mode": snap.mode.value})
            self.hub.event(
                "warning",
                f"flight {self.number}: the link was lost in the air and the vehicle is back disarmed on "
                f"the ground in {snap.mode.value} without finishing its mission (a restart or a crash?): "
                "check it before the next flight; the photos not taken are flown again",
            )
        if self.number is not None:
            self.journal.end_flight(self.number, self.outcome)
        self.hub.event(
            "landed",
            f"flight {self.number} landed ({self.outcome})",
            flight=self.number,
            outcome=self.outcome,
            photos=self.captured_this_flight,
        )

    # -- telemetry processing ---------------------------------------------------------------
    def _forward_link_events(self) -> None:
        events = self.link.link_events
        while self._link_events_seen < len(events):
            t, kind = events[self._link_events_seen]
            self._link_events_seen += 1
            self.journal.record_event(kind, {"utc": t})
            self.hub.event(
                kind,
                "MAVLink link lost: waiting (the autopilot's failsafe acts)"
                if kind == "link_lost"
                else "MAVLink link restored",
            )

    def _check_autopilot_mode(self) -> None:
        snap = self.link.snapshot
        if (
            not snap.link_alive()
            or not snap.armed
            or snap.mode in self._expect
            or snap.mode is PxMode.UNKNOWN
        ):
            self._odd_mode_since = None
            return
        last = self.raw[self._track.last_reached] if self._track.last_reached >= 0 else None
        if last is not None and last.command == Cmd.NAV_LAND:
            return
        now = time.monotonic()
        if self._odd_mode_since is None:
            self._odd_mode_since = now
        elif now - self._odd_mode_since >= self.options.failsafe_debounce_s:
            self._autopilot_mode = snap.mode
            self.journal.record_event("autopilot_mode", {"mode": snap.mode.value, "phase": self.phase.value})

    def _check_battery(self) -> None:
        snap = self.link.snapshot
        if self._low_battery or not math.isfinite(snap.battery_remaining) or not snap.link_alive():
            return
        rest = remaining_time_s(self.raw, max(self._track.last_reached, 0), snap, self.survey)
        need = rest / self.survey.drone.flight_time_s + self.survey.drone.battery_reserve
        self._low_battery_ticks = self._low_battery_ticks + 1 if snap.battery_remaining < need else 0
        if self._low_battery_ticks >= 3:
            self._low_battery = True
            self.hub.event(
                "low_battery",
                f"battery {snap.battery_remaining:.0%} < {need:.0%} needed for the rest "
                "of the flight plus reserve: returning",
                battery=snap.battery_remaining,
                need=need,
            )

    def _drain_events(self) -> None:
        """Captures and reached items in arrival order (the order maps captures to poses)."""
        while not self.link.events.empty():
            self._handle_event(self.link.events.get_nowait())

    def _handle_event(self, event: Capture | Reached) -> None:
        if isinstance(event, Capture):
            self._on_capture(event)
        else:
            self._on_reached(event)

    def _on_reached(self, reached: Reached) -> None:
        track = self._track
        seq = reached.seq
        if seq in track.reached or not 0 <= seq < len(self.raw) or not self._ours(reached.snapshot):
            return
        if not track.reached and seq == self.link.stale_reached and reached.snapshot.mission_current < seq:
            return  # the previous mission's last item, still repeated by PX4
        track.reached.add(seq)
        track.last_reached = max(track.last_reached, seq)
        self._note_flown(seq)
        self._stall.progress(reached.t)
        for slot in self._slots:
            if (
                slot.capture_seq <= seq
                and slot.photo_id not in track.captured
                and slot.photo_id not in track.watches
            ):
                track.watches[slot.photo_id] = _PhotoWatch(
                    slot.photo_id, reached.t + self.options.miss_grace_s
                )

    def _note_flown(self, seq: int) -> None:
        for item in self.raw[: seq + 1]:
            if item.is_position and item.flight_item is not None:
                self._flown_item = max(self._flown_item, item.flight_item)

    def _safe_home(self) -> tuple[list[RawItem], int]:
        """The safe way home over the whole flight flown so far (not only the current upload)."""
        flown = [
            it.seq
            for it in self._flight_raw
            if it.is_position and it.flight_item is not None and it.flight_item <= self._flown_item
        ]
        last = flown[-1] if flown else 0
        return safe_home_items(self._flight_raw, last), last

    def _capture_view(self, cap: Capture) -> CaptureView:
        f = capture_fields(cap.fields)
        lat, lon = float(f["latitude_deg"] or 0.0), float(f["longitude_deg"] or 0.0)
        rel = float(f["relative_altitude_m"] or 0.0)
        snap = cap.snapshot
        if lat == 0.0 and lon == 0.0:
            lat, lon, rel = snap.latitude_deg, snap.longitude_deg, snap.relative_altitude_m
        gimbal_yaw = snap.gimbal_yaw_deg if math.isfinite(snap.gimbal_yaw_deg) else 0.0
        _, _, cam_yaw = _camera_attitude(cap.fields.get("q"), snap, gimbal_yaw)
        return CaptureView(lat, lon, rel, cam_yaw)

    def _photo_for(self, cap: Capture, index: int | None) -> PhotoSlot | None:
        """The photo a capture belongs to: by sequence and 3-D view (executor.attribution); a
        capture asked for again after a restart has no sequence, only its 3-D view."""
        view = self._capture_view(cap)
        if not math.isfinite(view.latitude_deg):
            return None
        if index is not None and index in self._recovering:
            self._recovering.discard(index)
            return nearest_photo(self._slots, view)
        return match_capture(
            self._slots,
            view,
            done_seq=self._track.last_reached,
            captured=self._track.captured,
            pending=set(self._track.watches),
            double_ok=self._track.double_ok,
        )

    def _on_capture(self, cap: Capture) -> None:
        index = cap.fields.get("image_index")
        index = int(index) if isinstance(index, int | float) else None
        self._note_capture_index(index)
        self._stall.progress(cap.t)
        slot = self._photo_for(cap, index)
        if slot is None:
            self.journal.record_event("capture_unmatched", {"index": index, "fields": cap.fields})
            return
        photo_id = slot.photo_id
        if photo_id in self._track.captured and photo_id == self._track.double_ok:
            self._track.double_ok = None  # one re-trigger only
        self._track.captured.add(photo_id)
        self._track.watches.pop(photo_id, None)
        if photo_id in self.journal.geotagged_ids():
            self.journal.record_event("capture_duplicate", {"photo_id": photo_id, "index": index})
            return
        tag, problem = self._geotag(cap, photo_id, slot.waypoint_seq)
        if problem is not None and self.options.camera_miss == "retake":
            self._miss(photo_id, problem)
            return
        if self.journal.record_geotag(tag):
            self.captured_this_flight += 1
            self.hub.report("geotag", tag)
            self.journal.record_event(
                "geotag",
                {
                    "photo_id": photo_id,
                    "index": index,
                    "latency_ms": round((time.monotonic() - cap.t) * 1000.0, 2),
                },
            )

    def _note_capture_index(self, index: int | None) -> None:
        """The highest image index seen, kept in the journal: after a kill, the captures after it are
        asked for again."""
        if index is None:
            return
        try:
            last = int(self.journal.meta("last_capture_index"))
        except (KeyError, ValueError):
            last = -1
        if index > last:
            self.journal.set_meta("last_capture_index", str(index))

    def _miss(self, photo_id: str, reason: str) -> None:
        self.journal.record_miss(photo_id, self.number or 0, reason)
        self.hub.event(
            "photo_missed", f"photo {photo_id}: {reason}", photo_id=photo_id, action=self.options.camera_miss
        )
        if (
            self.options.camera_miss == "retake"
            and self._retakes.get(photo_id, 0) < self.options.immediate_retakes
            and photo_id not in self._retake_queue
        ):
            self._retake_queue.append(photo_id)

    def _retake_items(self, slot: PhotoSlot) -> list[RawItem]:
        """The mission from the missed photo's waypoint on, the photos taken since flown through
        as plain waypoints (same safe route, no hold, no capture)."""
        done = self.journal.geotagged_ids()
        out: list[RawItem] = []
        for item in remainder_items(self.raw, slot.waypoint_seq):
            taken = item.photo_id is not None and item.photo_id != slot.photo_id and item.photo_id in done
            if taken and item.command == Cmd.IMAGE_START_CAPTURE:
                continue
            if taken and item.command == Cmd.NAV_WAYPOINT:
                item = item.model_copy(update={"param1": 0.0, "photo_id": None})
            out.append(item)
        return [it.model_copy(update={"seq": i, "current": int(i == 0)}) for i, it in enumerate(out)]

    async def _retake_now(self) -> None:
        """Fly back to a missed pose while still near it (pause, upload from its waypoint, go on),
        rather than spend a later battery on it; once per photo and flight."""
        if not self._retake_queue or self._stalled is not None or self._low_battery:
            return
        photo_id = self._retake_queue.pop(0)
        if photo_id in self.journal.geotagged_ids():
            return
        slot = next((sl for sl in self._slots if sl.photo_id == photo_id), None)
        if slot is None:
            return
        self._retakes[photo_id] = self._retakes.get(photo_id, 0) + 1
        await self.link.call("pause mission", self.link.mission.pause_mission)
        await self.link.wait_for(
            lambda s: s.mode is PxMode.HOLD or not s.link_alive(), timeout_s=10.0, what="HOLD mode"
        )
        self._expect = {PxMode.HOLD, PxMode.MISSION, PxMode.TAKEOFF}
        await self._upload(self._retake_items(slot), f"retake {photo_id}")
        await self._start_mission("retake")
        self._odd_mode_since = None
        self._autopilot_mode = None
        self.hub.event(
            "retake", f"flight {self.number}: retaking photo {photo_id} at once", photo_id=photo_id
        )

    def _check_watches(self, now: float) -> None:
        done = None
        for watch in list(self._track.watches.values()):
            if now < watch.deadline:
                continue
            done = done if done is not None else self.journal.geotagged_ids()
            del self._track.watches[watch.photo_id]
            if watch.photo_id not in done:
                self._miss(watch.photo_id, "the camera did not confirm the capture")

    def _geotag(self, cap: Capture, photo_id: str, wp_seq: int) -> tuple[Geotag, str | None]:
        """The record of a capture and, if the view was off, why (heading / gimbal vs plan)."""
        snap = cap.snapshot
        f = capture_fields(cap.fields)
        lat, lon = float(f["latitude_deg"] or 0.0), float(f["longitude_deg"] or 0.0)
        source: Literal["camera", "telemetry"] = "camera"
        if lat == 0.0 and lon == 0.0:
            source = "telemetry"
            lat, lon = snap.latitude_deg, snap.longitude_deg
            amsl, rel = snap.absolute_altitude_m, snap.relative_altitude_m
        else:
            amsl, rel = float(f["altitude_amsl_m"] or 0.0), float(f["relative_altitude_m"] or 0.0)
        heading = snap.heading_deg
        gimbal_yaw = snap.gimbal_yaw_deg if math.isfinite(snap.gimbal_yaw_deg) else 0.0
        cam_roll, cam_pitch, cam_yaw = _camera_attitude(cap.fields.get("q"), snap, gimbal_yaw)
        measured = math.isfinite(cam_pitch)
        pitch = cam_pitch if measured else 0.0
        wp = self.raw[wp_seq]
        gimbal = gimbal_state_before(self.raw, wp_seq)
        planned_pitch = gimbal.param1 if gimbal is not None else None
        planned_heading = wp.param4
        planned_cam_yaw = (
            None
            if planned_heading is None
            else (planned_heading + ((gimbal.param2 or 0.0) if gimbal else 0.0))
        )
        h_err, v_err = planned_error((lat, lon, rel), (wp.x, wp.y, wp.z))
        e_head = (
            angle_diff_deg(cam_yaw, planned_cam_yaw)
            if planned_cam_yaw is not None and math.isfinite(cam_yaw)
            else None
        )
        e_pitch = (pitch - planned_pitch) if planned_pitch is not None and measured else None
        roll = cam_roll if math.isfinite(cam_roll) else 0.0
        cam_yaw = cam_yaw % 360.0 if math.isfinite(cam_yaw) else 0.0
        x, y, z = local_position(self.survey, lat, lon, rel)
        time_us = float(f["time_utc_us"] or 0.0)
        utc = datetime.fromtimestamp(time_us / 1e6 if time_us > 0 else time.time(), UTC)
        number = self.journal.next_image_number()
        url = f["file_url"]
        name = PurePosixPath(str(url)).name if url else f"IMG_{number:04d}.JPG"
        tag = Geotag(
            photo_id=photo_id,
            image_number=number,
            file_name=name,
            named_by_camera=bool(url),
            flight=self.number or 0,
            utc=utc.isoformat(timespec="milliseconds").replace("+00:00", "Z"),
            latitude_deg=lat,
            longitude_deg=lon,
            altitude_amsl_m=amsl,
            relative_altitude_m=rel,
            camera_yaw_deg=cam_yaw,
            camera_pitch_deg=pitch,
            camera_roll_deg=roll,
            vehicle_heading_deg=heading if math.isfinite(heading) else None,
            source=source,
            mission_id=self._mission_of(wp),
            planned_latitude_deg=wp.x,
            planned_longitude_deg=wp.y,
            planned_relative_altitude_m=wp.z,
            planned_heading_deg=planned_heading,
            planned_gimbal_pitch_deg=planned_pitch,
            error_horizontal_m=h_err,
            error_vertical_m=v_err,
            error_heading_deg=e_head,
            error_gimbal_pitch_deg=e_pitch,
            x_m=x,
            y_m=y,
            z_m=z,
        )
        problem = None
        heading_tolerance = (
            self.options.nadir_heading_tolerance_deg
            if planned_pitch is not None and planned_pitch <= -NADIR_PITCH_DEG
            else self.heading_tolerance_deg
        )
        if e_head is not None and abs(e_head) > heading_tolerance:
            problem = f"camera heading {cam_yaw:.0f} deg, planned {planned_cam_yaw:.0f} deg"
        elif e_pitch is not None and abs(e_pitch) > self.options.gimbal_tolerance_deg:
            problem = f"gimbal pitch {pitch:.0f} deg, planned {planned_pitch:.0f} deg"
        return tag, problem

    @property
    def heading_tolerance_deg(self) -> float:
        """What PX4 guarantees at a photo: MIS_YAW_ERR (plus a margin), never less than asked for."""
        limits = getattr(self.link, "vehicle_limits", None)
        yaw_err = getattr(limits, "yaw_error_deg", None)
        if yaw_err is None:
            return self.options.heading_tolerance_deg
        return max(self.options.heading_tolerance_deg, float(yaw_err) + self.options.yaw_margin_deg)

    def _mission_of(self, item: RawItem) -> str | None:
        """The survey mission a raw item's flight item belongs to."""
        index = item.flight_item
        if index is None or not 0 <= index < len(self.flight.items):
            return None
        return self.flight.items[index].mission_id

    def _maybe_progress(self) -> None:
        now = time.monotonic()
        if now - self._last_progress < 1.0:
            return
        self._last_progress = now
        done = self.journal.geotagged_ids()
        rest = remaining_time_s(self.raw, max(self._track.last_reached, 0), self.link.snapshot, self.survey)
        self.hub.report(
            "progress",
            Progress(
                phase=self.phase.value,
                flight=self.number or 0,
                photos_done=len(done),
                photos_total=self.photos_total,
                flight_photos_done=len(done & self._flight_photo_ids),
                flight_photos_total=len(self._flight_photo_ids),
                flights_total=self.flights_total,
                eta_s=round(rest, 1),
            ),
        )


GIMBAL_LOCK_PITCH_DEG = 85.0  # |pitch| beyond which a quaternion's yaw is not usable
NADIR_PITCH_DEG = 80.0  # planned |pitch| from which a photo counts as nadir (roof lawnmower)


def _camera_attitude(q: object, snap: Snapshot, gimbal_yaw_deg: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of the camera at the capture, degrees (NaN = unknown).

    CAMERA_IMAGE_CAPTURED.q is the camera's attitude at the shot, the best source. PX4 fills it
    from the gimbal, whose yaw may be in the vehicle frame: when q's yaw is far from the vehicle
    heading plus the gimbal's relative yaw but close to that relative yaw, it is taken as relative.
    Without q, the gimbal and heading telemetry of the moment are used.
    """
    heading = snap.heading_deg
    if isinstance(q, list) and len(q) == 4 and all(isinstance(v, int | float) for v in q) and any(q):
        roll, pitch, yaw = quaternion_to_euler_deg(q)
        if abs(pitch) > GIMBAL_LOCK_PITCH_DEG:
            # Near nadir (roof photos) Euler yaw and roll are degenerate (gimbal lock); the
            # image's top edge still has a heading, read from q itself (telemetry heading lags
            # the capture while the vehicle turns between lawnmower lines).
            yaw = image_top_heading_deg(q)
            roll = 0.0
        if math.isfinite(heading):
            earth = heading + gimbal_yaw_deg
            if abs(angle_diff_deg(yaw, earth)) > 45.0 and abs(angle_diff_deg(yaw, gimbal_yaw_deg)) < 45.0:
                yaw = heading + yaw
        return roll, pitch, yaw
    yaw = heading + gimbal_yaw_deg if math.isfinite(heading) else math.nan
    return snap.gimbal_roll_deg, snap.gimbal_pitch_deg, yaw
