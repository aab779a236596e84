"""Re-attaching to a flight in the air after a restart: where it is, and the captures made meanwhile.

A part of :class:`executor.flight.FlightRunner` (its state: :class:`executor.flight_state.FlightState`).
"""

from __future__ import annotations

import time

from executor.flight_state import (
    RECOVER_WAIT_S,
    FlightState,
)
from missions.errors import FlightError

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


