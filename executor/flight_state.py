"""The state a flight shares across its phases, in one place: the phases, the pure phase choice, the
options, and :class:`FlightState` (everything the phase modules read and write).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Literal

from executor.attribution import PhotoSlot, photo_slots
from executor.capture_accounting import GapTracker
from executor.control import Hub
from executor.journal import Journal
from executor.link import Link, PxMode
from executor.altitude import flies_amsl, relative_items
from executor.precision import CaptureGate, PoseTolerance, planned_holds
from executor.watchdog import StallWatch
from missions.mavlink_items import RawItem, flight_items
from missions.model import Flight, Survey

__all__ = ["FlightOptions", "FlightState", "Inputs", "Phase", "select_phase"]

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


RECOVER_WAIT_S = 3.0  # an image asked for by index and not sent within this is unrecovered
UNEXPECTED_LIMIT = 3  # the same unexpected error this often in a row: PX4's RTL, give up the flight
POSITION_RATE_HZ = 20.0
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
    on_failure: Literal["return", "hold"] = "return"  # an error in the air: safe way home, or hold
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
    # Photos where planned (executor.precision): shoot when the vehicle is at the pose.
    # Opt-in (--precise-capture): with the executor gone PX4 holds each photo 15 s (a flight outlasts
    # its battery plan), the 20x tests would only see its fallback, and its shutter does not work on
    # PX4 1.17 yet (docs/executor.md).
    precise_capture: bool = False
    pose: PoseTolerance = PoseTolerance()
    # Home altitude set to the plan's take-off AMSL when they disagree by at most this (executor.altitude).
    max_home_offset_m: float = 5.0
    # No word from a vehicle last seen flying for this long: it has come down on its own, and the
    # flight ends with a clear line (None: its battery's remaining endurance plus a minute).
    silent_limit_s: float | None = None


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


class FlightState:
    """Everything a flight's phases share (one object: the runner)."""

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
        self.options = options or FlightOptions()
        # The planned holds (a mission read back after a restart carries the long unattended ones).
        self.raw = planned_holds(raw, self.options.pose.unattended_hold_s, self._planned_hold)
        self._gate = CaptureGate(self.options.pose)
        # The plan's take-off AMSL once the waypoints fly AMSL (home aligned, executor.altitude);
        # a mission read back after a restart says so itself. In memory the items stay relative.
        self._amsl_base_m: float | None = None
        if flies_amsl(self.raw):
            self._flies_amsl()
            self.raw = relative_items(self.raw, survey.takeoff.altitude_amsl_m)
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
        self._slots: list[PhotoSlot] = photo_slots(self.raw)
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
        self._unexpected = 0  # unexpected errors in a row
        self._gaps = GapTracker(last=self._last_capture_index())
        self._to_request: list[int] = []

    def _flies_amsl(self) -> None:
        """From now on the waypoints go up in AMSL and the gate judges heights in AMSL."""
        self._amsl_base_m = self.survey.takeoff.altitude_amsl_m
        self._gate.amsl_base_m = self._amsl_base_m
