"""Flying and watching: take-off, stalls, the autopilot's own modes, battery, pause/resume, the shot at the pose, progress.

A part of :class:`executor.flight.FlightRunner` (its state: :class:`executor.flight_state.FlightState`).
"""

from __future__ import annotations

import math
import time

from executor.abort import remainder_items
from executor.flight_state import (
    FlightState,
    Phase,
    _PhotoWatch,
    log,
)
from executor.link import PxMode, Snapshot
from executor.messages import Progress
from executor.precision import Shot
from executor.timing import leg_time_s, remaining_time_s
from missions.errors import FlightError
from missions.geodesy import distance_m
from missions.mavlink_items import Command as Cmd

__all__ = ["WatchSteps"]

DIGICAM_CONTROL = 203  # MAV_CMD_DO_DIGICAM_CONTROL; param5 = 1: one shot
DIGICAM_SHOOT: list[float | None] = [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0]
ACCEPTED = 0
SHUTTER_ACK_S = 2.0
SKIP_TRIES = 3
SKIP_CONFIRM_S = 1.0


class WatchSteps(FlightState):
    """Flying and watching."""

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
        return self._stall.update(
            now=time.monotonic(), vehicle_s=snap.boot_s, target_seq=seq, distance_m=distance, leg_time_s=leg
        )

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

    async def _shoot_at_pose(self) -> None:
        """The vehicle holds at a photo's waypoint inside the pose tolerance: photograph now
        (MAV_CMD_DO_DIGICAM_CONTROL, then a jump past its capture item) rather than when PX4's hold ends."""
        if not self.options.precise_capture or self._stalled is not None:
            return
        snap = self.link.snapshot
        if not (self._ours(snap) and snap.mission_current_t > self._track.uploaded_t):
            return
        headings = {s.waypoint_seq: self.raw[s.waypoint_seq].param4 for s in self._slots}
        # Only photos PX4 has not shot yet: a jump back to a capture item done would shoot again,
        # wherever the vehicle is by then (MISSION_CURRENT may lag the hold's end).
        done = self.journal.geotagged_ids()
        open_slots = [
            s
            for s in self._slots
            if s.capture_seq > self._track.last_reached and s.photo_id not in self._track.captured and s.photo_id not in done
            # the jump past the capture item must skip nothing else (missions.mavlink_items: always so)
            and s.capture_seq == s.waypoint_seq + 1
        ]
        vehicle_s = self.link.vehicle_time_s()
        now = time.monotonic()
        due = self._gate.due(
            snap,
            open_slots,
            headings,
            now_s=now,
            vehicle_s=vehicle_s if math.isfinite(vehicle_s) else now,
            hold_s={s.waypoint_seq: float(self.raw[s.waypoint_seq].param1 or 0.0) for s in open_slots},
            may_reapproach=not self._low_battery,
        )
        if due is None:
            return
        slot = due.slot
        if due.why == "re-approach":
            await self._reapproach(due)
            return
        # Its capture is awaited now (before PX4's MISSION_ITEM_REACHED for it, which may lag):
        # the attribution takes it for this photo, and a capture that never comes is a miss.
        self._track.watches.setdefault(
            slot.photo_id, _PhotoWatch(slot.photo_id, time.monotonic() + self.options.miss_grace_s)
        )
        self._gate.lag.shot_sent(slot.photo_id, self.link.vehicle_time_s())
        # The shot first, the journal after: the gate predicted the pose at the shutter from the
        # sample's age and the learned lag, and a journal commit (an fsync, tenths of a second on a
        # loaded disk) in between would fire it later than predicted, wherever the vehicle is by then.
        shot = await self._shutter_now(slot.photo_id)
        self.journal.record_event("shutter", _shot_detail(due))
        if shot:
            await self._skip_capture_item(slot.waypoint_seq, slot.capture_seq)

    async def _reapproach(self, due: Shot) -> None:
        """The wait for the pose ran out (a gust kept the vehicle off): hold at the pose anew, from a
        fresh upload (the wire's hold stays what PX4 holds unattended, never longer)."""
        self.hub.event(  # the journal keeps it too, with the gate's figures
            "reapproach",
            f"flight {self.number}: photo {due.slot.photo_id} not at its pose after {due.waited_s:.0f} s "
            f"({due.error.distance_m:.2f} m off): holding there again",
            **_shot_detail(due),
        )
        await self._fly_back_to(due.slot, "re-approach")

    async def _shutter_now(self, photo_id: str) -> bool:
        """MAV_CMD_DO_DIGICAM_CONTROL (shoot): PX4's camera_trigger takes it in any mode, a mission
        hold included, and the capture message carries the position at that instant
        (camera_trigger.cpp, camera_feedback.cpp). Sent once, never again (a repeat would be a second
        photo); refused or lost, PX4 shoots when its hold ends. (Before, the shot was a jump to the
        mission's own capture item: it never reached PX4 1.17, see Link.set_mission_current.)"""
        try:
            result = await self.link.send_command_long(
                DIGICAM_CONTROL, DIGICAM_SHOOT, timeout_s=SHUTTER_ACK_S
            )
        except FlightError as exc:
            log.warning("shoot at the pose of %s: %s (taken when the hold ends)", photo_id, exc.message)
            return False
        if result != ACCEPTED:
            log.warning("shoot at the pose of %s refused (result %d): taken at the hold's end", photo_id, result)
            return False
        return True

    async def _skip_capture_item(self, waypoint_seq: int, capture_seq: int) -> None:
        """End the hold past the mission's own capture item (MISSION_SET_CURRENT to the item after
        it) so the photo just taken is not taken again. The jump is re-sent while PX4 still names the
        waypoint (idempotent: it only ever skips that one capture item); if it never takes, the hold
        ends by itself and the second capture is marked a duplicate."""
        # PX4's hold at the next waypoint may run from this jump on (a corner photo: the same spot),
        # however long the jump's confirmation keeps this tick from the gate
        after = next((it.seq for it in self.raw[capture_seq + 1 :] if it.is_position), None)
        self._gate.mission_moved(self.link.vehicle_time_s(), after)
        for _ in range(SKIP_TRIES):
            try:
                await self.link.set_mission_current(capture_seq + 1, timeout_s=SKIP_CONFIRM_S)
            except FlightError as exc:
                log.debug("skip the capture item %d: %s", capture_seq, exc.message)
            if self.link.snapshot.mission_current != waypoint_seq:
                return
        log.warning("jump past capture item %d not confirmed: PX4 shoots it again at the hold's end", capture_seq)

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

    def _taking_off(self) -> bool:
        """The current upload starts with a take-off (a flight's first mission, not a remainder)."""
        first = next((it for it in self.raw if it.is_position), None)
        return first is not None and first.command == Cmd.NAV_TAKEOFF

    def _check_battery(self) -> None:
        snap = self.link.snapshot
        if self._low_battery or not math.isfinite(snap.battery_remaining) or not snap.link_alive():
            return
        if self._track.last_reached < 0 and self._taking_off():
            # Not yet at the take-off altitude: the rest still counts the whole take-off (arming,
            # spool-up, climb) that the battery is already paying for, and a drifting GNSS fix
            # adds a leg, so a flight filled to its budget would be turned home before it left the
            # ground, and the next one too. The pre-flight check has just judged this battery, and
            # PX4's own battery failsafe guards the climb; the check starts at the take-off item.
            # (A remainder uploaded in the air has no take-off: it is checked from its first leg.)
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


def _shot_detail(due: Shot) -> dict[str, object]:
    """A gate decision as the journal keeps it (`shutter` / `reapproach` events)."""
    return {
        "photo_id": due.slot.photo_id,
        "why": due.why,
        "horizontal_m": round(due.error.horizontal_m, 3),
        "vertical_m": round(due.error.vertical_m, 3),
        "waited_s": round(due.waited_s, 2),
        "ahead_s": round(due.ahead_s, 3),
        "refused": due.refused,
    }
