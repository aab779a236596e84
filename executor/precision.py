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
  the plan's frame, heading, velocity) and, once the pose it will have at the shutter (moved on along
  its velocity by the sample's age plus the learned :class:`ShutterLag`) is inside the widening
  :class:`PoseTolerance`, shoots with MAV_CMD_DO_DIGICAM_CONTROL (PX4's camera_trigger takes it
  during the hold) and then jumps past the waypoint's own IMAGE_START_CAPTURE item
  (MISSION_SET_CURRENT to the item after it), so the hold ends and the photo is taken once
  (executor.flight_watch; docs/executor.md);
* if that never happens (a long gust), the executor re-approaches when ``max_wait_s`` is over
  (vehicle time: a fast-time simulator runs faster than the executor's clock): it pauses and uploads
  the mission again from the photo's waypoint, so PX4 holds there anew, a fresh ``unattended_hold_s``
  on the wire (``reapproaches`` times per photo; only then is the photo shot wherever the vehicle is,
  "hold over"). The wire's hold never grows: with the executor gone (kill -9, a hand-over) PX4
  shoots after ``unattended_hold_s`` and flies on, as before;
* a vehicle still closing on the pose is waited for while it can reach the tight tolerance in time:
  PX4 overshoots a photo waypoint and comes back slowly (its velocity integrator), so the widening
  tolerance alone would meet it on its way back, 0.3 m off (docs/px4.md item 12);
* MIS_YAW_ERR is lowered to the heading tolerance: PX4 ends a waypoint only once the heading is
  within it.

>>> tol = PoseTolerance()
>>> [round(tol.position_after(t), 2) for t in (0.0, 6.0, 9.0, 60.0)]  # widens with the wait, bounded
[0.15, 0.3, 0.38, 0.45]
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from executor.attribution import PhotoSlot, photo_slots
from executor.geotags import angle_diff_deg
from executor.link import Snapshot
from missions.geodesy import GEOD
from missions.mavlink_items import RawItem
from missions.model import ItemKind, Survey

__all__ = [
    "CaptureGate",
    "PoseTolerance",
    "Shot",
    "ShutterLag",
    "planned_holds",
    "wire_holds",
    "with_pose_wait",
]

ARRIVED_M = 2.0  # the wait for the pose starts inside PX4's acceptance radius (NAV_ACC_RAD)


def wire_holds(items: list[RawItem], unattended_s: float) -> list[RawItem]:
    """The items as uploaded: every photo waypoint holds ``unattended_s`` (idempotent)."""
    waypoints = {slot.waypoint_seq for slot in photo_slots(items)}
    return [
        it.model_copy(update={"param1": max(float(it.param1 or 0.0), unattended_s)})
        if it.seq in waypoints
        else it
        for it in items
    ]


def planned_holds(
    items: list[RawItem], unattended_s: float, hold_of: Callable[[RawItem], float]
) -> list[RawItem]:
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
    """How close to the planned pose the vehicle must be (its own estimate, 3-D) for the shutter.

    Gusts push a holding vehicle about by decimetres for seconds at a time (and a steady wind keeps
    it off downwind until PX4's integrator has caught up), so a tight tolerance alone would wait for
    ever and a wide one shoots at once wherever the vehicle is. The 3-D tolerance therefore starts
    tight and widens with the wait: ``position_m`` to ``settled_m`` by ``settle_s``, then on to
    ``widest_m`` by ``max_wait_s`` (vehicle seconds since the vehicle came inside the acceptance
    radius); after ``max_wait_s`` the shot is taken wherever the vehicle is ("hold over").
    """

    position_m: float = 0.15
    settled_m: float = 0.3
    settle_s: float = 6.0
    # The 0.8 m less what the shutter lands off its prediction late in a gust (up to 0.3 m
    # at 1.6 m/s in the 116-photo benchmark with a 0.6 m tolerance: one photo 0.85 m off). A wait
    # that runs out re-approaches, so the tolerance need not widen further to avoid a hold-over.
    widest_m: float = 0.45
    max_wait_s: float = 12.0
    heading_deg: float = 2.0
    # Slower than this (PX4 holds with gusts pushing it about), and moving no more than ``motion_m``
    # between the sample and the shutter: the prediction along the velocity is only as good as the
    # velocity stays, so a long lag (a loaded machine, fast time) asks for a slower vehicle. Neither
    # widens with the wait (they once did, to catch a long gust before the wait ran out: in the
    # 116-photo benchmark a shot at 1.2 m/s then landed 0.84 m off, 0.42 m from its prediction; a
    # long gust now gets a re-approach instead).
    speed_m_s: float = 0.8
    motion_m: float = 0.2
    # A wait that ran out re-approaches the pose this often (a fresh hold) before the photo is shot
    # wherever the vehicle is: a gust that outlasts one 12 s wait (4 s correlation) rarely outlasts two.
    reapproaches: int = 2
    # A vehicle still closing on the pose at least this fast is waited for while it can reach the
    # tight ``position_m`` with ``closing_margin_s`` of the wait to spare: PX4 overshoots a photo
    # waypoint by 0.3-0.5 m (run1_flightA: 0.31 m past and still going) and its velocity integrator
    # brings it back at only 0.05-0.07 m/s, so a tolerance that widens with the wait met the vehicle
    # on its way back and shot 0.31-0.33 m off in ideal conditions, where a few seconds more gave 0.15 m.
    closing_m_s: float = 0.02
    closing_margin_s: float = 1.0
    fresh_s: float = 0.5  # a position older than this (wall) is not judged
    unattended_hold_s: float = 15.0  # the hold on the wire: PX4 shoots by itself after it
    shutter_lag_s: float = 0.1  # first guess of decision-to-shutter (vehicle s), then learned (ShutterLag)
    # Added to every photo's planned hold for the splitter and the in-flight time model: the mean
    # wait for the pose measured in the simulator with gusts (the longest is ``max_wait_s``; the
    # in-flight time model turns home early if waits run long).
    expected_wait_s: float = 5.0

    def position_after(self, waited_s: float) -> float:
        """The 3-D position tolerance after waiting ``waited_s`` at the pose."""
        t = max(0.0, waited_s)
        if t <= self.settle_s:
            return self.position_m + (self.settled_m - self.position_m) * t / self.settle_s
        span = max(1e-9, self.max_wait_s - self.settle_s)
        return self.settled_m + (self.widest_m - self.settled_m) * min(1.0, (t - self.settle_s) / span)


@dataclass(frozen=True)
class PoseError:
    """The vehicle's estimate against a planned photo pose (plan frame: AMSL heights)."""

    horizontal_m: float
    vertical_m: float
    heading_deg: float | None

    @property
    def distance_m(self) -> float:
        """The 3-D distance (what the photo's footprint and overlap depend on)."""
        return math.hypot(self.horizontal_m, self.vertical_m)


def pose_error(
    snap: Snapshot,
    slot: PhotoSlot,
    planned_heading: float | None,
    ahead_s: float = 0.0,
    amsl_base_m: float | None = None,
) -> PoseError:
    """Where the vehicle will be against ``slot`` ``ahead_s`` vehicle seconds after ``snap`` (its
    estimate moved on by its own velocity). Heights in AMSL when the items fly AMSL (``amsl_base_m``,
    the plan's take-off altitude: PX4's home, and so its relative altitude, moves with EKF2's height
    resets in flight), else relative to home (:mod:`executor.altitude`).

    Why ahead: the shutter fires a telemetry age plus a command's way after the sample was taken;
    gusts move a holding vehicle at decimetres a second, so judging the sample itself shoots where
    the vehicle was, not where it is (at 3x fast time that was 0.3-0.4 m).
    """
    azimuth, _, distance = GEOD.inv(
        snap.longitude_deg, snap.latitude_deg, slot.longitude_deg, slot.latitude_deg
    )
    north = distance * math.cos(math.radians(azimuth))
    east = distance * math.sin(math.radians(azimuth))
    if ahead_s > 0.0 and math.isfinite(snap.north_m_s) and math.isfinite(snap.east_m_s):
        north -= snap.north_m_s * ahead_s
        east -= snap.east_m_s * ahead_s
    climb = snap.climb_rate_m_s * ahead_s if ahead_s > 0.0 and math.isfinite(snap.climb_rate_m_s) else 0.0
    if amsl_base_m is not None and math.isfinite(snap.absolute_altitude_m):
        vertical = snap.absolute_altitude_m + climb - (amsl_base_m + slot.relative_altitude_m)
    else:
        vertical = snap.relative_altitude_m + climb - slot.relative_altitude_m
    heading = (
        angle_diff_deg(snap.heading_deg, planned_heading)
        if planned_heading is not None and math.isfinite(snap.heading_deg)
        else None
    )
    return PoseError(math.hypot(north, east), vertical, heading)


@dataclass(frozen=True)
class Shot:
    """The gate's decision: shoot ``slot`` now ("pose", "hold over") or hold there anew
    ("re-approach"), the error judged (at the predicted shutter time for "pose"), after how long at
    the pose and how far ahead it looked (vehicle seconds)."""

    slot: PhotoSlot
    why: str
    error: PoseError
    waited_s: float
    ahead_s: float
    refused: dict[str, int] = dataclasses.field(default_factory=dict)  # ticks refused, by reason


@dataclass
class ShutterLag:
    """The vehicle seconds from the executor's decision to the shutter, learned from the captures.

    Measured per shot as the capture's ``time_boot_ms`` minus the vehicle's clock when the command
    went out (the link's delay and the autopilot's reaction, in the vehicle's time, so a fast-time
    simulator and a loaded machine are both measured as they are); a running mean of the last shots.
    """

    seconds: float
    weight: float = 0.3  # of a new measurement
    sent: dict[str, float] = dataclasses.field(default_factory=dict)  # photo id -> vehicle s at send

    def shot_sent(self, photo_id: str, vehicle_s: float) -> None:
        """The shutter command for ``photo_id`` went out at vehicle time ``vehicle_s``."""
        if math.isfinite(vehicle_s):
            self.sent[photo_id] = vehicle_s

    def captured(self, photo_id: str, capture_boot_s: float) -> None:
        """The capture of ``photo_id`` came with the vehicle's ``time_boot_ms`` (seconds)."""
        sent = self.sent.pop(photo_id, None)
        if sent is None or not math.isfinite(capture_boot_s):
            return
        lag = capture_boot_s - sent
        if 0.0 <= lag <= 3.0:  # a capture PX4 took by itself (the hold ended) says nothing of the lag
            self.seconds += self.weight * (lag - self.seconds)


class CaptureGate:
    """Decides, tick by tick, when the vehicle holding at a photo waypoint is at its pose."""

    def __init__(self, tolerance: PoseTolerance) -> None:
        self.tolerance = tolerance
        self.fired: set[int] = set()  # waypoint seqs whose capture was triggered (this upload)
        self.waits: dict[int, float] = {}  # waypoint seq -> when PX4's hold may have begun (vehicle s)
        # waypoint seq -> the earliest PX4's hold there may have begun (vehicle s): the jump or start
        # that made it current, else the last sample that saw the vehicle outside ARRIVED_M
        self.floors: dict[int, float] = {}
        # the executor's last jump or start not yet seen: (the waypoint it leads to, None: the next
        # photo waypoint seen; vehicle s)
        self.moved: tuple[int | None, float] | None = None
        self.refused: dict[int, Counter[str]] = {}  # waypoint seq -> ticks refused, by reason
        self.reapproached: Counter[str] = Counter()  # photo id -> holds asked anew (kept over uploads)
        self.lag = ShutterLag(tolerance.shutter_lag_s)  # kept over uploads: the link stays the same
        self.amsl_base_m: float | None = None  # the plan's take-off AMSL once the items fly AMSL

    def reset(self) -> None:
        """A new upload: new sequence numbers."""
        self.fired.clear()
        self.waits.clear()
        self.floors.clear()
        self.refused.clear()
        self.moved = None

    def mission_moved(self, vehicle_s: float, waypoint_seq: int | None = None) -> None:
        """The executor is about to move PX4 on to ``waypoint_seq`` (the jump past a capture item;
        None: a start after an upload, to the first photo waypoint seen), at vehicle time ``vehicle_s``.

        PX4 starts a waypoint's hold the moment the position is inside its acceptance radius
        (MissionBlock::is_mission_item_reached_or_completed: ``_time_wp_reached``, before the
        heading is checked), so at a corner photo (the next pose at the same spot, another heading)
        the hold runs from the jump itself. The executor only sees the new waypoint once the jump
        call returns and MISSION_CURRENT names it: on PX4 SITL that took up to 2.05 s after a shot,
        and a wait counted from then ran past PX4's own hold end (wall-01-p007, docs/px4.md)."""
        if math.isfinite(vehicle_s):
            self.moved = (waypoint_seq, vehicle_s)

    def due(
        self,
        snap: Snapshot,
        slots: list[PhotoSlot],
        planned_heading: dict[int, float | None],
        *,
        now_s: float,
        vehicle_s: float,
        hold_s: dict[int, float],
        may_reapproach: bool = True,
    ) -> Shot | None:
        """The photo to shoot now, why ("pose" or "hold over") and the error judged, or None; or a
        "re-approach" (hold there anew) when the wait ran out and ``may_reapproach``.

        Only while MISSION_CURRENT is that photo's waypoint; the wait starts once the vehicle is
        inside the acceptance radius and lasts the planned hold (vehicle seconds ``vehicle_s``);
        inside it, only with a fresh position (``now_s``: executor clock), the vehicle slow and
        where it will be at the shutter (the sample's age plus the learned shutter lag, ahead on
        its velocity) inside the (widening) tolerance.
        """
        slot = next((s for s in slots if s.waypoint_seq == snap.mission_current), None)
        if slot is None or slot.waypoint_seq in self.fired or not snap.has_position:
            return None
        heading = planned_heading.get(slot.waypoint_seq)
        base = self.amsl_base_m
        seq = slot.waypoint_seq
        if seq not in self.waits and not self._hold_begun(snap, slot, heading, now_s, vehicle_s):
            return None  # still on the way
        waited = vehicle_s - self.waits[slot.waypoint_seq]
        tol = self.tolerance
        # hold_s is the planned hold plus the budgeted wait; the wait may run on to max_wait_s
        limit = hold_s.get(slot.waypoint_seq, 0.0) - tol.expected_wait_s + tol.max_wait_s
        limit = min(limit, tol.unattended_hold_s - 2.0)  # before PX4 ends the wire's hold by itself
        if waited >= limit:
            self.fired.add(slot.waypoint_seq)
            refused = dict(self.refused.get(slot.waypoint_seq, {}))
            why = "hold over"
            if may_reapproach and self.reapproached[slot.photo_id] < tol.reapproaches:
                self.reapproached[slot.photo_id] += 1
                why = "re-approach"
            return Shot(slot, why, pose_error(snap, slot, heading, amsl_base_m=base), waited, 0.0, refused)
        age_s = now_s - snap.position_t
        ahead_s = max(0.0, age_s) * snap.clock_rate + self.lag.seconds
        error = pose_error(snap, slot, heading, ahead_s, base)
        refusal = _refusal(snap, error, tol, waited_s=waited, age_s=age_s, ahead_s=ahead_s)
        if refusal is None and _worth_waiting(
            error, pose_error(snap, slot, heading, ahead_s + 1.0, base), tol, limit - waited
        ):
            refusal = "closing"
        if refusal is not None:
            self.refused.setdefault(slot.waypoint_seq, Counter())[refusal] += 1
            return None
        self.fired.add(slot.waypoint_seq)
        return Shot(slot, "pose", error, waited, ahead_s, dict(self.refused.get(slot.waypoint_seq, {})))

    def _hold_begun(
        self, snap: Snapshot, slot: PhotoSlot, heading: float | None, now_s: float, vehicle_s: float
    ) -> bool:
        """Whether PX4 may be holding at ``slot``'s waypoint; if so, ``waits`` gets the earliest
        vehicle time its hold may have begun (PX4's criterion: inside the acceptance radius, from
        the jump that made the waypoint current or the last sample that saw the vehicle outside),
        so the wait's limit comes before PX4 ends the wire's hold by itself."""
        seq = slot.waypoint_seq
        if seq not in self.floors:
            self.floors[seq] = vehicle_s
            if self.moved is not None and self.moved[0] in (None, seq):
                self.floors[seq] = min(vehicle_s, self.moved[1])
            self.moved = None
        sample_s = vehicle_s - max(0.0, now_s - snap.position_t) * snap.clock_rate
        if pose_error(snap, slot, heading).horizontal_m > ARRIVED_M:
            self.floors[seq] = max(self.floors[seq], sample_s)  # sample_s <= vehicle_s: the sample's age
            return False
        self.waits[seq] = min(self.floors[seq], vehicle_s)
        return True


def _worth_waiting(now: PoseError, in_1s: PoseError, tol: PoseTolerance, left_s: float) -> bool:
    """The vehicle is still closing on the pose (``in_1s``: one vehicle second further along its
    velocity) fast enough to reach the tight tolerance with ``closing_margin_s`` of the wait left: a
    better photo for the waiting, where the widening tolerance would shoot now."""
    closing = now.distance_m - in_1s.distance_m
    if closing < tol.closing_m_s or now.distance_m <= tol.position_m:
        return False
    return (now.distance_m - tol.position_m) / closing <= left_s - tol.closing_margin_s


def _refusal(
    snap: Snapshot, error: PoseError, tol: PoseTolerance, *, waited_s: float, age_s: float, ahead_s: float
) -> str | None:
    """Why the vehicle is not at its pose now (None: it is): a stale position, moving, off the pose."""
    if age_s > tol.fresh_s:
        return "stale"
    speed, speed_limit, motion_limit = snap.ground_speed_m_s, tol.speed_m_s, tol.motion_m
    if not (math.isfinite(speed) and speed <= speed_limit and speed * ahead_s <= motion_limit):
        return "moving"
    if math.isfinite(snap.climb_rate_m_s) and abs(snap.climb_rate_m_s) > speed_limit:
        return "climbing"
    if error.heading_deg is not None and abs(error.heading_deg) > tol.heading_deg:
        return "heading"
    if error.distance_m > tol.position_after(waited_s):
        return "off"
    return None
