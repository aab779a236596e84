"""Re-attaching to a flight in the air after a restart: where it is, and the captures made meanwhile.

A part of :class:`executor.flight.FlightRunner` (its state: :class:`executor.flight_state.FlightState`).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from enum import StrEnum
from pathlib import PurePosixPath
from typing import Literal

from executor.abort import gimbal_state_before, remainder_items, safe_home_items
from executor.altitude import align_home_altitude, planned_amsl_m
from executor.attribution import CaptureView, PhotoSlot, match_capture, nearest_photo, photo_slots
from executor.capture_accounting import GapTracker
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
from executor.precision import CaptureGate, PoseTolerance, planned_holds, wire_holds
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




from executor.flight_state import (
    Phase,
    Inputs,
    select_phase,
    FlightOptions,
    _PhotoWatch,
    _Track,
    _SAME_POSE_M,
    _MISSION_ACTIVE,
    _MISSION_COMPLETE,
    _GATES,
    _AIRBORNE,
    POSITION_RATE_HZ,
    RECOVER_WAIT_S,
    UNEXPECTED_LIMIT,
    FlightState,
    log,
)

__all__ = ["ResumeSteps"]


class ResumeSteps(FlightState):
    """Re-attaching to a flight in the air after a restart."""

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
            self._gaps.asked[index] = time.monotonic() + RECOVER_WAIT_S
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


