"""Photos where they were planned: the shutter fires when the vehicle *is* at the planned pose.

PX4 starts a waypoint's hold as soon as the vehicle is inside the acceptance radius (2 m, smaller
makes it run away past the point, FINDINGS run 3) and the heading within MIS_YAW_ERR (12 deg), and
photographs when the hold ends, wherever the wind and the drifting estimate have put it by then:
PX4 SITL's photos were 0.6-0.9 m (median) from their poses. So:

* each photo waypoint is uploaded with a long hold (``settle_max_s``, the upper bound);
* while the vehicle holds there the executor watches its own estimate (position, height AMSL in
  the plan's frame, heading, speed) and, once it is inside :class:`PoseTolerance`, sets the mission to
  the waypoint's IMAGE_START_CAPTURE item (MISSION_SET_CURRENT): PX4 shoots at once and goes on;
* if that never happens (gusts), the hold ends and PX4 shoots anyway: no photo is lost by waiting,
  and with the executor gone (kill -9) the mission flies on as planned;
* MIS_YAW_ERR is lowered to the heading tolerance, because PX4 keeps the heading where it
  accepted it (the heading has to be right before the hold starts).

The in-flight time model keeps the planned hold (:func:`planned_holds`): only the wire carries the
long one (:func:`gated_holds`).

>>> from missions.mavlink_items import RawItem
>>> wp = RawItem(seq=0, frame=3, command=16, x=47.0, y=8.0, z=10, param1=1.0, photo_id="a")
>>> shot = RawItem(seq=1, frame=2, command=2000, photo_id="a")
>>> [it.param1 for it in gated_holds([wp, shot], 12.0)][0], planned_holds(gated_holds([wp, shot], 12.0), 12.0, 1.0)[0].param1
(12.0, 1.0)
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

from executor.attribution import PhotoSlot, photo_slots
from executor.geotags import angle_diff_deg
from executor.link import Snapshot
from missions.geodesy import distance_m
from missions.mavlink_items import RawItem

__all__ = ["CaptureGate", "PoseTolerance", "gated_holds", "planned_holds"]


@dataclass(frozen=True)
class PoseTolerance:
    """How close to the planned pose the vehicle must be (its own estimate) for the shutter."""

    horizontal_m: float = 0.15
    vertical_m: float = 0.15
    heading_deg: float = 2.0
    speed_m_s: float = 0.8  # slower than this (PX4 holds with gusts pushing it about)
    settle_max_s: float = 12.0  # the hold uploaded: PX4 shoots after it whatever happened
    fresh_s: float = 0.5  # a position older than this (wall) is not judged
    # Gusts push a holding vehicle about by decimetres: the position tolerance widens with the wait,
    # up to ``widen`` times by ``widen_after_s`` (wall), so a good moment is taken while it lasts and
    # the shot never falls to the end of the hold, whatever the vehicle is doing then.
    widen: float = 2.5
    widen_after_s: float = 4.0

    def after(self, waited_s: float) -> PoseTolerance:
        """The tolerance after waiting ``waited_s`` at the pose."""
        k = 1.0 + (self.widen - 1.0) * min(1.0, max(0.0, waited_s) / self.widen_after_s)
        return dataclasses.replace(self, horizontal_m=self.horizontal_m * k, vertical_m=self.vertical_m * k)


def _is_gated(item: RawItem, slot_waypoints: set[int]) -> bool:
    return item.seq in slot_waypoints


def gated_holds(items: list[RawItem], settle_max_s: float) -> list[RawItem]:
    """The items as uploaded: every photo waypoint holds ``settle_max_s`` (idempotent)."""
    waypoints = {slot.waypoint_seq for slot in photo_slots(items)}
    return [
        it.model_copy(update={"param1": max(float(it.param1 or 0.0), settle_max_s)})
        if _is_gated(it, waypoints)
        else it
        for it in items
    ]


def planned_holds(items: list[RawItem], settle_max_s: float, hold_s: float) -> list[RawItem]:
    """Undo :func:`gated_holds` (a mission read back after a restart): the planned hold again."""
    waypoints = {slot.waypoint_seq for slot in photo_slots(items)}
    return [
        it.model_copy(update={"param1": hold_s})
        if _is_gated(it, waypoints) and math.isclose(float(it.param1 or 0.0), settle_max_s)
        else it
        for it in items
    ]


@dataclass(frozen=True)
class PoseError:
    """The vehicle's estimate against a planned photo pose (plan frame: AMSL heights)."""

    horizontal_m: float
    vertical_m: float
    heading_deg: float | None

    def within(self, tol: PoseTolerance) -> bool:
        heading_ok = self.heading_deg is None or abs(self.heading_deg) <= tol.heading_deg
        return self.horizontal_m <= tol.horizontal_m and abs(self.vertical_m) <= tol.vertical_m and heading_ok


def pose_error(snap: Snapshot, slot: PhotoSlot, planned_heading: float | None) -> PoseError:
    """Where the vehicle is against ``slot`` (heights relative to home: the home is the plan's
    take-off altitude, :mod:`executor.altitude`)."""
    horizontal = distance_m(snap.latitude_deg, snap.longitude_deg, slot.latitude_deg, slot.longitude_deg)
    vertical = snap.relative_altitude_m - slot.relative_altitude_m
    heading = (
        angle_diff_deg(snap.heading_deg, planned_heading)
        if planned_heading is not None and math.isfinite(snap.heading_deg)
        else None
    )
    return PoseError(horizontal, vertical, heading)


class CaptureGate:
    """Decides, tick by tick, when the vehicle holding at a photo waypoint is at its pose."""

    def __init__(self, tolerance: PoseTolerance) -> None:
        self.tolerance = tolerance
        self.fired: set[int] = set()  # waypoint seqs whose capture was triggered (this upload)
        self.waits: dict[int, float] = {}  # waypoint seq -> when the hold was first seen

    def reset(self) -> None:
        """A new upload: new sequence numbers."""
        self.fired.clear()
        self.waits.clear()

    def due(self, snap: Snapshot, slots: list[PhotoSlot], planned_heading: dict[int, float | None]) -> PhotoSlot | None:
        """The photo whose capture item to jump to now, or None.

        Only while MISSION_CURRENT is that photo's waypoint (PX4 is approaching or holding there),
        the position fresh, the vehicle slow and inside the tolerance.
        """
        slot = next((s for s in slots if s.waypoint_seq == snap.mission_current), None)
        if slot is None or slot.waypoint_seq in self.fired:
            return None
        now = time.monotonic()
        error = pose_error(snap, slot, planned_heading.get(slot.waypoint_seq))
        if error.horizontal_m > 2.0 * self.tolerance.widen * self.tolerance.horizontal_m:
            return None  # still on the way: the wait starts near the pose
        tol = self.tolerance.after(now - self.waits.setdefault(slot.waypoint_seq, now))
        if now - snap.position_t > tol.fresh_s or not snap.has_position:
            return None
        if not (math.isfinite(snap.ground_speed_m_s) and snap.ground_speed_m_s <= tol.speed_m_s):
            return None
        if math.isfinite(snap.climb_rate_m_s) and abs(snap.climb_rate_m_s) > tol.speed_m_s:
            return None
        if not error.within(tol):
            return None
        self.fired.add(slot.waypoint_seq)
        return slot
