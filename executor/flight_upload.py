"""The ground gates: preflight, home altitude, upload, arming and a start on fresh evidence.

A part of :class:`executor.flight.FlightRunner` (its state: :class:`executor.flight_state.FlightState`).
"""

from __future__ import annotations

import asyncio
import dataclasses
import time

from executor.altitude import align_home_altitude, amsl_items
from executor.attribution import photo_slots
from executor.flight_state import (
    _MISSION_ACTIVE,
    POSITION_RATE_HZ,
    FlightState,
    _Track,
    log,
)
from executor.link import PxMode, Snapshot
from executor.mavsdk_log import EXPECTED_REFUSALS
from executor.precision import wire_holds
from executor.preflight import check_vehicle_limits, read_vehicle_limits, run_preflight
from executor.upload import upload_verified
from missions.errors import FlightError
from missions.mavlink_items import RawItem

__all__ = ["UploadSteps"]


class UploadSteps(FlightState):
    """The ground gates."""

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
        aligned = await align_home_altitude(
            self.link, self.survey, self.journal, self.hub, max_offset_m=self.options.max_home_offset_m
        )
        if aligned is not None:  # home is the plan's take-off altitude: waypoints fly AMSL
            self._flies_amsl()
        if self.options.precise_capture:
            await self._tighten_heading()
            await self._fast_position()
        self.journal.record_event("preflight_ok", report.__dict__)
        self._gate_done = True

    async def _fast_position(self) -> None:
        """The shutter is judged on position and velocity: ask for them at 20 Hz (PX4's onboard link
        sends 50 Hz anyway; a slower stream only makes the judgement older). Best effort."""
        for what, call in (
            ("position rate", lambda: self.link.telemetry.set_rate_position(POSITION_RATE_HZ)),
            ("velocity rate", lambda: self.link.telemetry.set_rate_velocity_ned(POSITION_RATE_HZ)),
            # MISSION_CURRENT says which waypoint PX4 holds at: at 1 Hz it lags the hold's end
            ("MISSION_CURRENT rate", lambda: self.link.send_command_long(511, [42.0, 1e6 / POSITION_RATE_HZ])),
        ):
            try:
                await self.link.call(what, call, timeout_s=5.0)
            except FlightError as exc:
                log.info("%s (kept the default rate)", exc.message)

    async def _tighten_heading(self) -> None:
        """PX4 keeps the heading where it accepted it at a waypoint (within MIS_YAW_ERR, 12 deg by
        default), so the photo's heading is only as good as that parameter: lower it to the pose
        tolerance (recorded in the journal, so an operator can put it back)."""
        limits = getattr(self.link, "vehicle_limits", None)
        current = getattr(limits, "yaw_error_deg", None)
        wanted = self.options.pose.heading_deg
        if current is not None and float(current) <= wanted:
            return
        await self.link.call("set MIS_YAW_ERR", lambda: self.link.param.set_param_float("MIS_YAW_ERR", wanted))
        self.journal.record_event("param_set", {"name": "MIS_YAW_ERR", "value": wanted, "was": current})
        if limits is not None:
            self.link.vehicle_limits = dataclasses.replace(limits, yaw_error_deg=wanted)

    async def _upload(self, items: list[RawItem], what: str) -> None:
        wire = wire_holds(items, self.options.pose.unattended_hold_s) if self.options.precise_capture else items
        if self._amsl_base_m is not None:
            wire = amsl_items(wire, self._amsl_base_m)
        dumped = [it.model_dump() for it in wire]
        if self.number is None:
            self.number = self.journal.start_flight(
                self.flight.photo_ids, dumped, self.flight.model_dump_json()
            )
        else:
            self.journal.add_upload(self.number, dumped)
        seconds = await upload_verified(self.link, wire)
        self._drain_events()  # captures that came in meanwhile belong to the old upload's photos
        self.raw = items
        self._slots = photo_slots(items)
        resumed = what.startswith(("remainder", "retake"))
        first = self._slots[0].photo_id if resumed and self._slots else None
        self._track = _Track(uploaded_t=time.monotonic(), double_ok=first)
        self._stall.reset()
        self._gate.reset()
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

