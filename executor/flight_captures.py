"""Capture accounting: captures and reached items to photos, geotags, misses and retakes, gaps in the camera's index.

A part of :class:`executor.flight.FlightRunner` (its state: :class:`executor.flight_state.FlightState`).
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import time
from datetime import UTC, datetime
from pathlib import PurePosixPath
from typing import Literal

from executor.abort import gimbal_state_before, remainder_items
from executor.altitude import planned_amsl_m, planned_height_m
from executor.attribution import CaptureView, PhotoSlot, match_capture, nearest_photo
from executor.flight_state import (
    RECOVER_WAIT_S,
    FlightState,
    _PhotoWatch,
)
from executor.geotags import (
    angle_diff_deg,
    capture_fields,
    image_top_heading_deg,
    local_position,
    planned_error,
    quaternion_to_euler_deg,
)
from executor.link import Capture, PxMode, Reached, Snapshot
from missions.geotag import Geotag
from missions.mavlink_items import Command as Cmd
from missions.mavlink_items import RawItem

# vehicle s from a pause to a start: PX4's gimbal-neutral timer (250 ms) has gone off by then
GIMBAL_NEUTRAL_WAIT_S = 0.5

__all__ = ["CaptureSteps"]


class CaptureSteps(FlightState):
    """Capture accounting."""

    def _last_capture_index(self) -> int:
        try:
            return int(self.journal.meta("last_capture_index"))
        except (KeyError, ValueError):
            return -1

    async def _account_for_gaps(self) -> None:
        """Ask for the images the camera numbered but the executor never saw (executor.capture_accounting);
        record those the vehicle cannot send as unrecovered, with their index."""
        while self._to_request and self.link.snapshot.link_alive():
            index = self._to_request.pop(0)
            self._recovering.add(index)
            if await self.link.request_capture(index):
                self._gaps.asked[index] = time.monotonic() + RECOVER_WAIT_S
            else:
                self._gaps.asked[index] = 0.0  # refused: unrecovered at once
        for index in self._gaps.overdue(time.monotonic()):
            self._recovering.discard(index)
            self.journal.record_event("capture_unrecovered", {"index": index, "flight": self.number})
            self.hub.event(
                "capture_unrecovered",
                f"flight {self.number}: camera image {index} was taken but the vehicle cannot send its record",
                image_index=index,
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
        self._stall.progress(reached.t, reached.snapshot.boot_s)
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

    def _capture_view(self, cap: Capture) -> CaptureView:
        f = capture_fields(cap.fields)
        lat, lon = float(f["latitude_deg"] or 0.0), float(f["longitude_deg"] or 0.0)
        snap = cap.snapshot
        rel = planned_height_m(self.survey, float(f["altitude_amsl_m"] or 0.0))
        if lat == 0.0 and lon == 0.0:
            lat, lon, rel = snap.latitude_deg, snap.longitude_deg, snap.relative_altitude_m
        _, _, cam_yaw = _camera_attitude(cap.fields.get("q"), snap)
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
        if index is not None and index in self._gaps.seen:
            # The same image twice (seen live while the executor started, then sent again when
            # asked for by index): it was accounted for the first time.
            self.journal.record_event("capture_repeated", {"index": index})
            return
        try:
            self._account_capture(cap, index)
        finally:
            # Only once the capture is in the journal: killed before, it is asked for again.
            self._note_capture_index(index)

    def _account_capture(self, cap: Capture, index: int | None) -> None:
        if index is not None:
            self._to_request += self._gaps.saw(index)
        self._stall.progress(cap.t, cap.snapshot.boot_s)
        if index is not None and index in self._recovering:
            # A record sent again comes with today's telemetry, not that of its shutter: the
            # vehicle heading of now is nobody's (only the camera's own q says where it looked).
            cap = dataclasses.replace(cap, snapshot=dataclasses.replace(cap.snapshot, heading_deg=math.nan))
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
            self.journal.record_event("capture_refused", {"photo_id": photo_id, "index": index, "why": problem})
            self._miss(photo_id, problem)
            return
        boot_ms = cap.fields.get("time_boot_ms")
        if isinstance(boot_ms, int | float):
            self._gate.lag.captured(photo_id, float(boot_ms) / 1000.0)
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
        await self._fly_back_to(slot, "retake")
        self.hub.event(
            "retake", f"flight {self.number}: retaking photo {photo_id} at once", photo_id=photo_id
        )

    async def _fly_back_to(self, slot: PhotoSlot, what: str) -> None:
        """Pause, upload the mission from ``slot``'s waypoint on and start it: PX4 flies (back) to
        the pose and holds there anew. A fresh upload, not a pause and resume: PX4 resumes a mission
        whose camera was triggering at the *previous* position item and replays the trigger
        (`MissionBase::on_activation`, `cameraWasTriggering`), an extra image somewhere else."""
        await self.link.call("pause mission", self.link.mission.pause_mission)
        await self.link.wait_for(
            lambda s: s.mode is PxMode.HOLD or not s.link_alive(), timeout_s=10.0, what="HOLD mode"
        )
        held_s = self.link.vehicle_time_s()
        self._expect = {PxMode.HOLD, PxMode.MISSION, PxMode.TAKEOFF}
        await self._upload(self._retake_items(slot), f"{what} {slot.photo_id}")
        await self._until_gimbal_neutral(held_s)
        # PX4 holds anew from the start on (the vehicle is at the pose already): the gate's wait too
        self._gate.mission_moved(self.link.vehicle_time_s())
        await self._start_mission(what)
        self._odd_mode_since = None
        self._autopilot_mode = None

    async def _until_gimbal_neutral(self, held_s: float) -> None:
        """Wait until PX4 has put the gimbal to neutral after the pause (vehicle seconds from
        ``held_s``, when HOLD was seen). PX4 does it by a 250 ms timer the pause starts and nothing
        cancels (Navigator::neutralize_gimbal_if_control_activated): a mission started within it
        replays its gimbal item first and then loses it to neutral, and the photo is taken at 0 deg
        (PX4 SITL: pause to start in 116 ms, roof-p015 at 0 deg, planned -90)."""
        rate = self.link.snapshot.clock_rate
        if not math.isfinite(held_s) or not math.isfinite(self.link.vehicle_time_s()):
            await asyncio.sleep(GIMBAL_NEUTRAL_WAIT_S)
            return
        deadline = time.monotonic() + GIMBAL_NEUTRAL_WAIT_S / max(rate, 0.1) + 1.0
        while self.link.vehicle_time_s() < held_s + GIMBAL_NEUTRAL_WAIT_S and time.monotonic() < deadline:
            await asyncio.sleep(0.02)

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
            amsl = float(f["altitude_amsl_m"] or 0.0)
            rel = planned_height_m(self.survey, amsl)
        heading = snap.heading_deg
        cam_roll, cam_pitch, cam_yaw = _camera_attitude(cap.fields.get("q"), snap)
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
        planned_amsl = planned_amsl_m(self.survey, wp.z)
        h_err, _ = planned_error((lat, lon, rel), (wp.x, wp.y, wp.z))
        v_err = amsl - planned_amsl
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
        index = cap.fields.get("image_index")
        index = int(index) if isinstance(index, int | float) and index >= 0 else None
        url = f["file_url"]
        name = PurePosixPath(str(url)).name if url else camera_file_name(index, number)
        tag = Geotag(
            photo_id=photo_id,
            image_number=number,
            file_name=name,
            image_index=index,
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
            planned_altitude_amsl_m=planned_amsl,
            planned_heading_deg=planned_heading,
            planned_gimbal_pitch_deg=planned_pitch,
            error_horizontal_m=h_err,
            error_vertical_m=v_err,
            error_3d_m=math.hypot(h_err, v_err),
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



def camera_file_name(index: int | None, number: int) -> str:
    """The file a camera without file names writes for image ``index`` (0-based): its own
    numbering, ``IMG_<index + 1:04d>.JPG``, so files and poses stay tied after any resume; the
    journal's running number only when the camera gave no index."""
    return f"IMG_{(index if index is not None else number - 1) + 1:04d}.JPG"


GIMBAL_LOCK_PITCH_DEG = 85.0  # |pitch| beyond which a quaternion's yaw is not usable
NADIR_PITCH_DEG = 80.0  # planned |pitch| from which a photo counts as nadir (roof lawnmower)


def _camera_attitude(q: object, snap: Snapshot) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of the camera at the capture, degrees (NaN = unknown).

    CAMERA_IMAGE_CAPTURED.q is the camera's attitude at the shot, the best source, and always in
    the earth frame on PX4 >= 1.14: CameraFeedback passes a yaw-locked gimbal's q as it is and
    turns any other by the vehicle's heading (q_heading * q_gimbal). Telemetry heading and gimbal
    yaw are read later and lag a turn, so they never overrule q; they are used only without q.
    """
    if isinstance(q, list) and len(q) == 4 and all(isinstance(v, int | float) for v in q) and any(q):
        roll, pitch, yaw = quaternion_to_euler_deg(q)
        if abs(pitch) > GIMBAL_LOCK_PITCH_DEG:
            # Near nadir (roof photos) Euler yaw and roll are degenerate (gimbal lock); the
            # image's top edge still has a heading, read from q itself (telemetry heading lags
            # the capture while the vehicle turns between lawnmower lines).
            yaw = image_top_heading_deg(q)
            roll = 0.0
        return roll, pitch, yaw
    heading = snap.heading_deg
    gimbal_yaw = snap.gimbal_yaw_deg if math.isfinite(snap.gimbal_yaw_deg) else 0.0
    yaw = heading + gimbal_yaw if math.isfinite(heading) else math.nan
    return snap.gimbal_roll_deg, snap.gimbal_pitch_deg, yaw
