"""The in-flight time estimate: the rest of the uploaded mission, by the splitter's own time model.

Why not a model of our own: the splitter (``missions.split``) cut the flight to fit the battery
with its time model; the executor decides "turn home now" with the same one, from where the
vehicle is, so a flight the splitter filled to the budget is not turned home by a second, simpler
estimate that disagrees with it. The raw MAVLink items are turned back into the flight steps they
came from (position, heading, hold, photo or not) and handed to
:func:`missions.split.estimate_remaining_time_s`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from executor.link import Snapshot
from missions.geodesy import LocalFrame
from missions.mavlink_items import Command, RawItem
from missions.model import FlightItem, FlightItemKind, Survey
from missions.split import estimate_remaining_time_s

__all__ = ["leg_time_s", "remaining_time_s", "steps_of"]

_KIND = {Command.NAV_TAKEOFF: FlightItemKind.TAKEOFF, Command.NAV_LAND: FlightItemKind.LAND}


def steps_of(raw: Sequence[RawItem], survey: Survey) -> list[FlightItem]:
    """The flight steps of raw position items (photo waypoints are those followed by a capture)."""
    frame = LocalFrame(survey.origin.latitude_deg, survey.origin.longitude_deg, survey.origin.altitude_amsl_m)
    steps = []
    for item in raw:
        if not item.is_position:
            continue
        x, y = frame.to_local(item.x, item.y)
        kind = _KIND.get(Command(item.command), FlightItemKind.TRANSIT)
        if item.command == Command.NAV_WAYPOINT and item.photo_id:
            kind = FlightItemKind.PHOTO
        steps.append(
            FlightItem.model_construct(
                kind=kind,
                x_m=float(x),
                y_m=float(y),
                z_m=item.z,
                latitude_deg=item.x,
                longitude_deg=item.y,
                relative_altitude_m=item.z,
                heading_deg=item.param4 if item.command == Command.NAV_WAYPOINT else None,
                hold_time_s=(item.param1 or 0.0) if item.command == Command.NAV_WAYPOINT else 0.0,
            )
        )
    return steps


def remaining_time_s(raw: Sequence[RawItem], from_seq: int, snap: Snapshot, survey: Survey) -> float:
    """Seconds to fly ``raw`` from item ``from_seq`` on, starting where the vehicle is now."""
    rest = steps_of(raw[max(from_seq, 0) :], survey)
    if not rest:
        return 0.0
    frame = LocalFrame(survey.origin.latitude_deg, survey.origin.longitude_deg, survey.origin.altitude_amsl_m)
    x, y, z = rest[0].x_m, rest[0].y_m, rest[0].z_m
    if snap.has_position:
        east, north = frame.to_local(snap.latitude_deg, snap.longitude_deg)
        x, y = float(east), float(north)
        if math.isfinite(snap.relative_altitude_m):
            z = snap.relative_altitude_m
    heading = snap.heading_deg if math.isfinite(snap.heading_deg) else None
    return estimate_remaining_time_s(
        rest, survey.drone, x_m=float(x), y_m=float(y), z_m=float(z), heading_deg=heading
    )


def leg_time_s(previous: RawItem | None, item: RawItem, survey: Survey) -> float:
    """Seconds the leg from ``previous`` to ``item`` should take (the stall watchdog's yardstick)."""
    steps = steps_of([p for p in (previous, item) if p is not None], survey)
    if len(steps) < 2:
        return 0.0
    start, end = steps
    return estimate_remaining_time_s(
        [end], survey.drone, x_m=start.x_m, y_m=start.y_m, z_m=start.z_m, heading_deg=start.heading_deg
    )
