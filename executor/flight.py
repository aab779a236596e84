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

from executor.flight_captures import CaptureSteps
from executor.flight_handover import HandOverSteps
from executor.flight_resume import ResumeSteps
from executor.flight_state import _AIRBORNE, RECOVER_WAIT_S, FlightOptions, Inputs, Phase, select_phase
from executor.flight_upload import UploadSteps
from executor.flight_watch import WatchSteps
from executor.link import PxMode, Snapshot
from missions.errors import FlightError
from missions.mavlink_items import RawItem

__all__ = ["FlightOptions", "FlightRunner", "Inputs", "Phase", "VehicleSilentError", "select_phase"]

SILENT_MARGIN_S = 60.0  # on top of the battery's endurance: about what a failsafe landing takes


class VehicleSilentError(FlightError):
    """A vehicle last seen flying said nothing for longer than its battery keeps it up."""

log = logging.getLogger("executor.flight")


class FlightRunner(UploadSteps, WatchSteps, CaptureSteps, ResumeSteps, HandOverSteps):
    """Flies one :class:`~missions.model.Flight`; ``await runner.run()`` returns how it ended.

    The loop and the phase switch live here; each phase's steps in the module its name says
    (``flight_upload``, ``flight_watch``, ``flight_captures``, ``flight_resume``, ``flight_handover``),
    the state they share in :class:`~executor.flight_state.FlightState`.
    """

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
                self._unexpected = 0
            except VehicleSilentError:
                raise  # nothing sent reaches it: no way home to fly
            except FlightError as exc:
                if not self._in_the_air():
                    raise
                await self._fail_in_the_air(exc)
            except Exception as exc:  # noqa: BLE001 - a bug must not leave the vehicle flying unwatched
                await self._unexpected_error(exc)
        return self.outcome

    async def recover_on_ground(self) -> None:
        """After a kill with the vehicle landed meanwhile: the captures it took while no executor
        listened are asked for by image index and tied to this flight's photos *before* the rest of
        the survey is planned; else those photos would be flown again for nothing."""
        await self._recover_captures()
        deadline = time.monotonic() + RECOVER_WAIT_S + 1.0
        while self._gaps.asked and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
            self._drain_events()
            await self._account_for_gaps()
        self._drain_events()

    async def _step(self) -> None:
        await self._tick()
        nxt = select_phase(self.phase, self._inputs())
        self._command = None
        if nxt is not self.phase:
            await self._switch(nxt)
        await self._idle()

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
            self._check_silence(snap)
        self._note_mission_id(snap)
        await self._account_for_gaps()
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
            await self._shoot_at_pose()
            await self._retake_now()
        if self.phase is Phase.RETURNING:
            await self._tick_returning()
            await self._check_return_stall()
        self._maybe_progress()

    def _check_silence(self, snap: Snapshot) -> None:
        """End the flight when a vehicle last seen flying has been silent for longer than its battery
        keeps it up: whatever happened (the autopilot's failsafe landing, a crash, a dead radio), it
        is down by now, nothing sent reaches it, and waiting on would leave the operator watching a
        console that says "waiting for touchdown" for ever (seen on PX4 SITL whose sensors died
        mid-flight: 14 minutes)."""
        silent = time.monotonic() - snap.heartbeat_t
        limit = self._silent_limit_s(snap)
        if snap.heartbeat_t <= 0 or silent < limit:
            return
        where = f"{snap.latitude_deg:.6f}, {snap.longitude_deg:.6f}" if snap.has_position else "an unknown position"
        self.journal.record_event(
            "vehicle_silent", {"silent_s": round(silent, 1), "limit_s": round(limit, 1), "mode": snap.mode.value}
        )
        message = (
            f"flight {self.number}: no word from the vehicle for {silent:.0f} s in the air, longer than its "
            f"battery keeps it flying ({limit:.0f} s): it is down on its own (a failsafe landing, a crash or a "
            f"dead radio); last seen at {where} in {snap.mode.value}. Find it before flying again; "
            "--resume flies the photos not taken"
        )
        self.hub.event("vehicle_silent", message)
        raise VehicleSilentError(message)

    def _silent_limit_s(self, snap: Snapshot) -> float:
        """How long a silent vehicle may still be flying: its charge at the last word times the
        battery's flight time, plus a failsafe landing's minute (``FlightOptions.silent_limit_s``)."""
        if self.options.silent_limit_s is not None:
            return self.options.silent_limit_s
        charge = snap.battery_remaining if math.isfinite(snap.battery_remaining) else 1.0
        return max(charge, 0.0) * self.survey.drone.flight_time_s + SILENT_MARGIN_S

    def _planned_hold(self, item: RawItem) -> float:
        """The hold the flight planned for a photo waypoint (the wire carries the unattended one)."""
        index = item.flight_item
        if index is not None and 0 <= index < len(self.flight.items):
            return self.flight.items[index].hold_time_s or self.survey.drone.photo_hold_s
        return self.survey.drone.photo_hold_s

