"""Photos where they were planned: the shutter fires when the vehicle *is* at the planned pose.

PX4 starts a waypoint's hold as soon as the vehicle is inside the acceptance radius (2 m, smaller
makes it run away past the point, FINDINGS run 3) and the heading within MIS_YAW_ERR (12 deg), and
photographs when the hold ends, wherever the wind and the drifting estimate have put it by then:
PX4 SITL's photos were 0.6-0.9 m (median) from their poses. So:

* each photo's planned hold is lengthened by ``expected_wait_s`` (:func:`with_pose_wait`: the splitter
  and the in-flight time model budget it, so a wait never costs battery the plan did not count);
* on the wire the photo waypoint holds ``unattended_hold_s`` (:func:`wire_holds`): PX4 never ends the
  hold by itself while the executor watches, so the shutter can never race the hold's end (a jump to a
  capture item PX4 has already left would shoot again, wherever the vehicle is by then);
* while the vehicle holds there the executor watches its own estimate (position, height AMSL in
  the plan's frame, heading, speed) and, once it is inside :class:`PoseTolerance`, sets the mission to
  the waypoint's IMAGE_START_CAPTURE item (MISSION_SET_CURRENT): PX4 shoots at once and goes on;
* if that never happens (gusts), the executor shoots when the planned hold is over (vehicle time:
  a fast-time simulator runs faster than the executor's clock), as PX4 would have; with the executor
  gone (kill -9, a hand-over) PX4 shoots after ``unattended_hold_s`` and flies on;
* MIS_YAW_ERR is lowered to the heading tolerance, because PX4 keeps the heading where it
  accepted it (the heading has to be right before the hold starts).

>>> tol = PoseTolerance()
>>> tol.after(0.0).horizontal_m, round(tol.after(60.0).horizontal_m, 3)  # widens with the wait, bounded
(0.15, 0.375)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

from executor.attribution import PhotoSlot, photo_slots
from executor.geotags import angle_diff_deg
from executor.link import Snapshot
from missions.geodesy import distance_m
from missions.mavlink_items import RawItem
from missions.model import ItemKind, Survey

__all__ = ["CaptureGate", "PoseTolerance", "planned_holds", "wire_holds", "with_pose_wait"]

ARRIVED_M = 2.0  # the wait for the pose starts inside PX4's acceptance radius (NAV_ACC_RAD)


def wire_holds(items: list[RawItem], unattended_s: float) -> list[RawItem]:
    """The items as uploaded: every photo waypoint holds ``unattended_s`` (idempotent)."""
    waypoints = {slot.waypoint_seq for slot in photo_slots(items)}
    return [
        it.model_copy(update={"param1": max(float(it.param1 or 0.0), unattended_s)}) if it.seq in waypoints else it
        for it in items
    ]


def planned_holds(items: list[RawItem], unattended_s: float, hold_of: Callable[[RawItem], float]) -> list[RawItem]:
    """Undo :func:`wire_holds` (a mission read back after a restart): the planned holds again."""
    waypoints = {slot.waypoint_seq for slot in photo_slots(items)}
    return [
        it.model_copy(update={"param1": hold_of(it)})
        if it.seq in waypoints and math.isclose(float(it.param1 or 0.0), unattended_s)
        else it
        for it in items
    ]


def with_pose_wait(survey: Survey, options: object) -> Survey:
    """The survey as flown: each photo's hold lengthened by the expected wait for the pose (the
    splitter and the in-flight time model then budget it)."""
    wait = getattr(options, "pose", PoseTolerance()).expected_wait_s
    base = survey.drone.photo_hold_s
    missions = [
        m.model_copy(
            update={
                "items": [
                    it.model_copy(update={"hold_time_s": (it.hold_time_s or base) + wait})
                    if it.kind == ItemKind.PHOTO
                    else it
                    for it in m.items
                ]
            }
        )
        for m in survey.missions
    ]
    return survey.model_copy(update={"missions": missions})


@dataclass(frozen=True)
class PoseTolerance:
    """How close to the planned pose the vehicle must be (its own estimate) for the shutter."""

    horizontal_m: float = 0.15
    vertical_m: float = 0.15
    heading_deg: float = 2.0
    speed_m_s: float = 0.8  # slower than this (PX4 holds with gusts pushing it about)
    fresh_s: float = 0.5  # a position older than this (wall) is not judged
    # Gusts push a holding vehicle about by decimetres: the position tolerance widens with the wait,
    # up to ``widen`` times by ``widen_after_s`` (wall), so a good moment is taken while it lasts and
    # the shot never falls to the end of the hold, whatever the vehicle is doing then.
    widen: float = 2.5
    widen_after_s: float = 2.0  # vehicle seconds
    unattended_hold_s: float = 15.0  # the hold on the wire: PX4 shoots by itself after it
    # Added to every photo's hold: the longest wait for the pose (PX4 shoots when the hold ends).
    # Flights are split and timed with it, so a wait never costs battery the plan did not count.
    expected_wait_s: float = 4.0

    def after(self, waited_s: float) -> PoseTolerance:
        """The tolerance after waiting ``waited_s`` at the pose."""
        k = 1.0 + (self.widen - 1.0) * min(1.0, max(0.0, waited_s) / self.widen_after_s)
        return dataclasses.replace(self, horizontal_m=self.horizontal_m * k, vertical_m=self.vertical_m * k)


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

    def due(
        self,
        snap: Snapshot,
        slots: list[PhotoSlot],
        planned_heading: dict[int, float | None],
        *,
        now_s: float,
        vehicle_s: float,
        hold_s: dict[int, float],
    ) -> tuple[PhotoSlot, str] | None:
        """The photo to shoot now and why ("pose" or "hold over"), or None.

        Only while MISSION_CURRENT is that photo's waypoint; the wait starts once the vehicle is
        inside the acceptance radius and lasts the planned hold (vehicle seconds ``vehicle_s``);
        inside it, only with a fresh position (``now_s``: executor clock), the vehicle slow and
        inside the (widening) tolerance.
        """
        slot = next((s for s in slots if s.waypoint_seq == snap.mission_current), None)
        if slot is None or slot.waypoint_seq in self.fired or not snap.has_position:
            return None
        error = pose_error(snap, slot, planned_heading.get(slot.waypoint_seq))
        if slot.waypoint_seq not in self.waits and error.horizontal_m > ARRIVED_M:
            return None  # still on the way
        waited = vehicle_s - self.waits.setdefault(slot.waypoint_seq, vehicle_s)
        if waited >= hold_s.get(slot.waypoint_seq, 0.0):
            self.fired.add(slot.waypoint_seq)
            return slot, "hold over"
        tol = self.tolerance.after(waited)
        if now_s - snap.position_t > tol.fresh_s:
            return None
        if not (math.isfinite(snap.ground_speed_m_s) and snap.ground_speed_m_s <= tol.speed_m_s):
            return None
        if math.isfinite(snap.climb_rate_m_s) and abs(snap.climb_rate_m_s) > tol.speed_m_s:
            return None
        if not error.within(tol):
            return None
        self.fired.add(slot.waypoint_seq)
        return slot, "pose"
