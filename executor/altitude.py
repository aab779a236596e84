"""One altitude reference for plan, flight and geotags: the plan's AMSL, through PX4's home.

The plan gives heights above the take-off point (``relative_altitude_m``) and the take-off point's
AMSL altitude; the mission items fly "relative to home" (MAV_FRAME 3). PX4 takes home's altitude
from its own estimate when it boots and again at arming, so a flight is flown relative to an
estimate that is off the plan's take-off altitude by the estimator's vertical error at that
moment: on PX4 SITL whole flights were 0.3-1.0 m below the planned AMSL altitude, and the geotags'
vertical error, computed against the relative altitude, hid it.

Fix, once: before the first upload the executor sets home (MAV_CMD_DO_SET_HOME, a "manual" home
PX4 keeps over arming) to where the vehicle stands, at the plan's take-off altitude AMSL. From then
on the relative altitude PX4 flies and reports *is* the plan's frame, and AMSL = take-off AMSL +
relative. A disagreement larger than ``max_offset_m`` (a wrong site altitude, a geoid/ellipsoid
mix-up) is not "corrected": the vehicle keeps its own home (heights above where it stands, the safe
reading for clearance) and the run says so.

That alone did not hold on PX4 SITL: PX4's home altitude follows EKF2's height resets in flight
(486.5-488.5 m within one flight, 488.0 m set at the ground), and relative items follow home, so
photos were up to 2.2 m off in AMSL. So once home is aligned the waypoints go up in AMSL
(MAV_FRAME_GLOBAL, :func:`amsl_items`; PX4 keeps them as MAV_FRAME_GLOBAL_INT and flies them to
its global position estimate's altitude, independent of home): the photo's AMSL height is then the
plan's, whatever home does. Take-off and landing stay relative to home (the ground under the
vehicle). Not aligned (the offset above ``max_offset_m``), the items stay relative: AMSL heights
from a wrong site altitude would be metres off the ground.

>>> from missions.mavlink_items import RawItem
>>> wp = RawItem(seq=1, frame=3, command=16, x=47.0, y=8.0, z=10.0)
>>> up = amsl_items([wp], 488.0)[0]
>>> (up.frame, up.z), relative_items([up], 488.0)[0] == wp
((0, 498.0), True)
"""

from __future__ import annotations

import logging
import math

from executor.control import Hub
from executor.journal import Journal
from executor.link import Link
from missions.errors import FlightError
from missions.mavlink_items import Command, Frame, RawItem
from missions.model import Survey

__all__ = [
    "align_home_altitude",
    "amsl_items",
    "flies_amsl",
    "planned_amsl_m",
    "planned_height_m",
    "relative_items",
]

log = logging.getLogger("executor.altitude")

SET_HOME = 179  # MAV_CMD_DO_SET_HOME
# PX4 answers a COMMAND_INT in any other frame with UNSUPPORTED_MAV_FRAME ("frame invalid for
# command 179", mavlink_receiver.cpp); its altitude is AMSL, as the plan's take-off altitude.
MAV_FRAME_GLOBAL_INT = 5
ACCEPTED = 0


def planned_amsl_m(survey: Survey, relative_altitude_m: float) -> float:
    """A plan height above the take-off point as AMSL metres (the plan's frame)."""
    return survey.takeoff.altitude_amsl_m + relative_altitude_m


def planned_height_m(survey: Survey, amsl_m: float) -> float:
    """An AMSL altitude as a height above the plan's take-off point (the inverse of
    :func:`planned_amsl_m`): the height a geotag records.

    Not PX4's CAMERA_IMAGE_CAPTURED.relative_alt, which is ``camera_capture.ground_distance`` =
    altitude - EKF2's terrain estimate (camera_feedback.cpp, CAMERA_IMAGE_CAPTURED.hpp): on PX4
    SITL it was up to 1.1 m off, and over a roof it is the height above the roof. Nor the height
    above PX4's home, whose AMSL altitude follows EKF2's height resets in flight (it moved by 2.3 m
    within one flight on PX4 SITL). The capture's AMSL altitude is the vehicle's estimate in the
    plan's frame; the plan's take-off AMSL is fixed.
    """
    return amsl_m - survey.takeoff.altitude_amsl_m


_RELATIVE = (Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT)
_AMSL = (Frame.GLOBAL, Frame.GLOBAL_INT)


def amsl_items(items: list[RawItem], takeoff_amsl_m: float) -> list[RawItem]:
    """The items as uploaded once home is aligned: every waypoint (photo, transit, the safe way
    home) in MAV_FRAME_GLOBAL at ``takeoff_amsl_m`` plus its height; the rest as it is (idempotent)."""
    return [
        it.model_copy(update={"frame": int(Frame.GLOBAL), "z": takeoff_amsl_m + it.z})
        if it.command == Command.NAV_WAYPOINT and it.frame in _RELATIVE
        else it
        for it in items
    ]


def relative_items(items: list[RawItem], takeoff_amsl_m: float) -> list[RawItem]:
    """Undo :func:`amsl_items` (a mission read back after a restart): heights above take-off again."""
    return [
        it.model_copy(update={"frame": int(Frame.GLOBAL_RELATIVE_ALT), "z": it.z - takeoff_amsl_m})
        if it.command == Command.NAV_WAYPOINT and it.frame in _AMSL
        else it
        for it in items
    ]


def flies_amsl(items: list[RawItem]) -> bool:
    """Whether an uploaded mission (read back) flies its waypoints in AMSL."""
    return any(it.command == Command.NAV_WAYPOINT and it.frame in _AMSL for it in items)


async def align_home_altitude(
    link: Link, survey: Survey, journal: Journal, hub: Hub, *, max_offset_m: float, tolerance_m: float = 0.05
) -> float | None:
    """Set PX4's home altitude to the plan's take-off AMSL; the offset removed (m), or None if not.

    Safe to call before every flight: when home already agrees, nothing is sent.
    """
    snap = await link.wait_for(
        lambda s: math.isfinite(s.home_altitude_m) and s.has_position, timeout_s=15.0, what="HOME_POSITION"
    )
    target = survey.takeoff.altitude_amsl_m
    offset = target - snap.home_altitude_m
    if abs(offset) <= tolerance_m:
        return 0.0
    if abs(offset) > max_offset_m:
        message = (
            f"the vehicle's home altitude {snap.home_altitude_m:.1f} m AMSL is {offset:+.1f} m off the plan's "
            f"take-off altitude {target:.1f} m (more than {max_offset_m:.0f} m): flying heights above the "
            "vehicle's own home; geotag AMSL errors include that offset"
        )
        journal.record_event("home_not_aligned", {"home_amsl_m": snap.home_altitude_m, "plan_amsl_m": target})
        hub.event("warning", message)
        return None
    result = await link.send_command_int(
        SET_HOME, [0.0], snap.home_latitude_deg, snap.home_longitude_deg, target, frame=MAV_FRAME_GLOBAL_INT
    )
    if result != ACCEPTED:
        raise FlightError(f"the vehicle refused to set its home altitude to the plan's (result {result})")
    try:
        await link.wait_for(
            lambda s: abs(s.home_altitude_m - target) <= tolerance_m, timeout_s=5.0, what="the new HOME_POSITION"
        )
    except FlightError as exc:
        raise FlightError(f"home altitude not confirmed: {exc.message}") from exc
    journal.record_event(
        "home_aligned", {"home_amsl_m": snap.home_altitude_m, "plan_amsl_m": target, "offset_m": round(offset, 3)}
    )
    log.info("home altitude set to the plan's take-off altitude (%+.2f m)", offset)
    return offset
