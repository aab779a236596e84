"""Which planned photo a capture is: by the mission sequence PX4 reports, checked in 3-D and by view.

Why this way (PX4 SITL, run 3): PX4 reports MISSION_ITEM_REACHED for the IMAGE_START_CAPTURE item
after a photo waypoint's hold, never for the waypoint, and a capture may arrive just before or just
after that report. Wall layers share x and y, so the nearest pose by horizontal distance is often a
pose of another layer; and GNSS error drifts by metres, so "the capture is within 3 m of the pose"
proves nothing either; two poses may even share a position and differ by 10 deg of heading, which
PX4 (accepting any heading within MIS_YAW_ERR) does not turn for. So the sequence decides: a
capture is the photo whose capture item was done last if that one has no capture yet, else the
next photo in flying order without a capture (a capture may arrive just before its REACHED, and
two REACHED may come as one when holds are short). Only the first photo of an upload resumed in
the air may be shot twice (PX4 re-triggers it on resume, before the hold): ``double_ok``.
The 3-D position and view only check it: a capture too far from that photo goes to the nearest
of the candidates and the photos whose capture is still awaited, if any is near enough.

>>> from missions.mavlink_items import RawItem
>>> def wp(seq, pid, z): return RawItem(seq=seq, frame=6, command=16, x=47.0, y=8.0, z=z, photo_id=pid,
...                                     param1=1.0, param2=2.0, param4=90.0)
>>> def shot(seq, pid): return RawItem(seq=seq, frame=2, command=2000, photo_id=pid)
>>> raw = [wp(0, "low", 4.5), shot(1, "low"), wp(2, "high", 6.0), shot(3, "high")]
>>> photos = photo_slots(raw)
>>> here = CaptureView(47.0, 8.0, 5.9, 90.0)
>>> match_capture(photos, here, done_seq=1, captured={"low"}, pending=set()).photo_id  # due next: high
'high'
>>> match_capture(photos, here, done_seq=-1, captured={"low"}, pending=set()).photo_id  # REACHED missed
'high'
>>> match_capture(photos, CaptureView(47.0, 8.0, 4.6, 90.0), done_seq=-1, captured={"low"},
...               pending=set(), double_ok="low").photo_id   # PX4's re-trigger on resume
'low'
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass

from missions.geodesy import distance_m
from missions.mavlink_items import Command, RawItem

__all__ = [
    "HORIZONTAL_SCALE_M",
    "MAX_SCORE",
    "VERTICAL_SCALE_M",
    "CaptureView",
    "PhotoSlot",
    "match_capture",
    "nearest_photo",
    "photo_slots",
]

# Scales of the 3-D score: a capture HORIZONTAL_SCALE_M off horizontally (acceptance radius plus
# drifting GNSS error) scores as much as one VERTICAL_SCALE_M off vertically (PX4 SITL: +-1.2 m).
HORIZONTAL_SCALE_M = 4.0
VERTICAL_SCALE_M = 1.5
HEADING_SCALE_DEG = 45.0
MAX_SCORE = 1.75  # beyond this (7 m off alone, or 2.6 m in height) the capture is none of them


@dataclass(frozen=True)
class PhotoSlot:
    """A photo of the uploaded mission: its waypoint, its capture item and the planned view."""

    photo_id: str
    waypoint_seq: int
    capture_seq: int
    latitude_deg: float
    longitude_deg: float
    relative_altitude_m: float
    camera_yaw_deg: float | None  # planned: the waypoint's heading plus the gimbal's yaw


@dataclass(frozen=True)
class CaptureView:
    """Where a capture was taken and where the camera looked (NaN = unknown)."""

    latitude_deg: float
    longitude_deg: float
    relative_altitude_m: float
    camera_yaw_deg: float


def photo_slots(raw: Sequence[RawItem]) -> list[PhotoSlot]:
    """The photos of a raw mission in flying order (a waypoint followed by its IMAGE_START_CAPTURE)."""
    slots = []
    for item in raw:
        if item.command != Command.IMAGE_START_CAPTURE or not item.photo_id:
            continue
        wp = next(
            (
                w
                for w in reversed(raw[: item.seq])
                if w.command == Command.NAV_WAYPOINT and w.photo_id == item.photo_id
            ),
            None,
        )
        if wp is None:
            continue
        gimbal = next(
            (g for g in reversed(raw[: wp.seq]) if g.command == Command.DO_GIMBAL_MANAGER_PITCHYAW), None
        )
        gimbal_yaw = (gimbal.param2 or 0.0) if gimbal is not None else 0.0
        camera_yaw = None if wp.param4 is None else wp.param4 + gimbal_yaw
        slots.append(PhotoSlot(item.photo_id, wp.seq, item.seq, wp.x, wp.y, wp.z, camera_yaw))
    return slots


def _score(slot: PhotoSlot, view: CaptureView) -> float:
    horizontal = distance_m(view.latitude_deg, view.longitude_deg, slot.latitude_deg, slot.longitude_deg)
    score = horizontal / HORIZONTAL_SCALE_M
    if math.isfinite(view.relative_altitude_m):
        score += abs(view.relative_altitude_m - slot.relative_altitude_m) / VERTICAL_SCALE_M
    if slot.camera_yaw_deg is not None and math.isfinite(view.camera_yaw_deg):
        off = abs((view.camera_yaw_deg - slot.camera_yaw_deg + 180.0) % 360.0 - 180.0)
        score += off / HEADING_SCALE_DEG
    return score


def nearest_photo(slots: Sequence[PhotoSlot], view: CaptureView) -> PhotoSlot | None:
    """The slot nearest a capture in 3-D and view, if any is near enough (no sequence known)."""
    scored = sorted(((_score(s, view), s.capture_seq, s) for s in slots), key=lambda t: t[:2])
    if not scored or scored[0][0] > MAX_SCORE:
        return None
    return scored[0][2]


def match_capture(
    slots: Sequence[PhotoSlot],
    view: CaptureView,
    *,
    done_seq: int,
    captured: Collection[str],
    pending: Collection[str],
    double_ok: str | None = None,
) -> PhotoSlot | None:
    """The photo a live capture belongs to.

    ``done_seq`` is the last item PX4 reported done in this upload; ``captured`` the photos of this
    upload that already have a capture; ``pending`` those whose capture item is done but whose
    capture has not arrived. The sequence's choice stands if its 3-D view is plausible; else the
    nearest plausible of the photo done last, the photo due next and the pending ones.
    """
    done = [s for s in slots if s.capture_seq <= done_seq]
    due = [s for s in slots if s.capture_seq > done_seq]
    last = done[-1] if done else None
    if last is not None and last.photo_id not in captured:
        expected: PhotoSlot | None = last
    elif due and due[0].photo_id == double_ok:
        expected = due[0]
    else:
        expected = next((s for s in due if s.photo_id not in captured), last)
    if expected is not None and _score(expected, view) <= MAX_SCORE:
        return expected
    candidates = {s.photo_id: s for s in slots if s.photo_id in pending}
    for slot in (last, due[0] if due else None):
        if slot is not None:
            candidates.setdefault(slot.photo_id, slot)
    return nearest_photo(list(candidates.values()), view)
