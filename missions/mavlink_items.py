"""The MAVLink mission items of a flight: the one place that decides what is uploaded.

The splitter counts these, the exporters write them (QGC ``.plan``, WPL 110) and the executor
uploads them, so the three can never disagree. The layout follows what real PX4 accepts
(``shared/px4-sitl-capture/FINDINGS.md``):

* ``NAV_TAKEOFF`` at the take-off point, then ``DO_CHANGE_SPEED`` to the cruise speed;
* one ``DO_GIMBAL_MANAGER_CONFIGURE`` (-2, -2: the autopilot takes gimbal control) before any
  ``DO_GIMBAL_MANAGER_PITCHYAW``, which PX4 otherwise denies silently at run time;
* per photo: ``DO_GIMBAL_MANAGER_PITCHYAW`` *before* the waypoint (only when the gimbal angle
  changes), so the gimbal slews during the leg; ``NAV_WAYPOINT`` with the hold time and the yaw in
  param4 (never ``CONDITION_YAW``, which makes PX4 reject the whole upload); then one
  ``IMAGE_START_CAPTURE``;
* transit waypoints as ``NAV_WAYPOINT`` with no hold; finally ``NAV_LAND`` at the take-off point.

>>> from missions.model import Flight, FlightItem, FlightItemKind as K
>>> def at(kind, z, **kw):
...     return FlightItem(kind=kind, x_m=0, y_m=0, z_m=z, latitude_deg=47.0, longitude_deg=8.0,
...                       relative_altitude_m=z, **kw)
>>> flight = Flight(index=1, items=[at(K.TAKEOFF, 10), at(K.PHOTO, 10, heading_deg=90, item_id="a"),
...                                 at(K.LAND, 0)], photo_ids=["a"], mission_ids=["m"],
...                 mavlink_item_count=7, estimated_time_s=60, budget_s=960)
>>> [item.command for item in flight_items(flight, cruise_speed_m_s=3.0)]
[22, 178, 1001, 1000, 16, 2000, 21]
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from enum import IntEnum

from pydantic import BaseModel, ConfigDict, Field

from missions.model import DroneLimits, Flight, FlightItem, FlightItemKind

__all__ = [
    "Command",
    "Frame",
    "RawItem",
    "count_items",
    "flight_items",
]


class Command(IntEnum):
    """MAV_CMD values archcapture emits or must recognise."""

    NAV_WAYPOINT = 16
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    NAV_DELAY = 93
    CONDITION_YAW = 115
    DO_CHANGE_SPEED = 178
    DO_MOUNT_CONTROL = 205
    DO_GIMBAL_MANAGER_PITCHYAW = 1000
    DO_GIMBAL_MANAGER_CONFIGURE = 1001
    IMAGE_START_CAPTURE = 2000


class Frame(IntEnum):
    """MAV_FRAME values: positions relative to home (3; 6 is its integer twin on the wire) or AMSL
    (0; 5 on the wire, what PX4 keeps and downloads)."""

    GLOBAL = 0
    MISSION = 2
    GLOBAL_RELATIVE_ALT = 3
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6


# GIMBAL_MANAGER_FLAGS ROLL_LOCK | PITCH_LOCK, yaw following the vehicle: what MAVSDK's own
# Mission plugin sends to PX4 (x = 12 in the recorded uploads).
GIMBAL_FLAGS_PITCH_ROLL_LOCK = 12
# The same default as DroneLimits (PX4's NAV_ACC_RAD, 2 m): one source for it.
DEFAULT_ACCEPTANCE_RADIUS_M = float(DroneLimits.model_fields["acceptance_radius_m"].default)


class RawItem(BaseModel):
    """One MAVLink mission item.

    For position frames (3, 6; AMSL: 0, 5) ``x``/``y`` are latitude/longitude in degrees (the uploader scales
    them to degE7); for the mission frame (2) they are param5/param6 as they go on the wire.
    ``None`` params mean NaN ("unset"), which MAVSDK's JSON wants as ``null``.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    seq: int = Field(ge=0)
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float | None = 0.0
    param2: float | None = 0.0
    param3: float | None = 0.0
    param4: float | None = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    mission_type: int = 0
    photo_id: str | None = Field(default=None, description="survey photo id this item serves, if any")
    flight_item: int | None = Field(default=None, description="index into Flight.items it came from")

    @property
    def is_position(self) -> bool:
        """Whether the item is a navigation item with a position (counts for MISSION_ITEM_REACHED)."""
        return self.command in (Command.NAV_WAYPOINT, Command.NAV_TAKEOFF, Command.NAV_LAND)


def _position(item: FlightItem) -> dict[str, float]:
    return {"x": item.latitude_deg, "y": item.longitude_deg, "z": item.relative_altitude_m}


def _yaw_param(heading_deg: float | None) -> float | None:
    """PX4 reads NaN (sent as None/null by MAVSDK's JSON) as 'keep the current yaw'."""
    return None if heading_deg is None else float(heading_deg)


def _photo_items(
    item: FlightItem, index: int, acceptance_radius_m: float, gimbal_now: tuple[float, float] | None
) -> list[dict[str, object]]:
    wanted = (round(item.gimbal_pitch_deg, 3), round(item.gimbal_yaw_deg, 3))
    out: list[dict[str, object]] = []
    if gimbal_now != wanted:
        out.append(
            {
                "command": Command.DO_GIMBAL_MANAGER_PITCHYAW,
                "frame": Frame.MISSION,
                "param1": wanted[0],
                "param2": wanted[1],
                "param3": None,
                "param4": None,
                "x": float(GIMBAL_FLAGS_PITCH_ROLL_LOCK),
                "y": 0.0,
                "z": 0.0,
            }
        )
    out.append(
        {
            "command": Command.NAV_WAYPOINT,
            "frame": Frame.GLOBAL_RELATIVE_ALT,
            "param1": item.hold_time_s,
            "param2": acceptance_radius_m,
            "param3": 0.0,
            "param4": _yaw_param(item.heading_deg),
            **_position(item),
        }
    )
    out.append(
        {
            "command": Command.IMAGE_START_CAPTURE,
            "frame": Frame.MISSION,
            "param1": 0.0,
            "param2": 0.0,
            "param3": 1.0,
            "param4": float(index),
        }
    )
    return out


def flight_items(
    flight: Flight, *, cruise_speed_m_s: float, acceptance_radius_m: float = DEFAULT_ACCEPTANCE_RADIUS_M
) -> list[RawItem]:
    """The raw mission items the executor uploads for ``flight``, numbered from 0."""
    raw: list[dict[str, object]] = []
    gimbal_now: tuple[float, float] | None = None
    photo_number = 0
    for index, item in enumerate(flight.items):
        start = len(raw)
        if item.kind is FlightItemKind.TAKEOFF:
            raw.append({"command": Command.NAV_TAKEOFF, "frame": Frame.GLOBAL_RELATIVE_ALT, "param1": 0.0,
                        "param4": _yaw_param(item.heading_deg), **_position(item)})
            raw.append({"command": Command.DO_CHANGE_SPEED, "frame": Frame.MISSION, "param1": 1.0,
                        "param2": cruise_speed_m_s, "param3": -1.0, "param4": 0.0})
            raw.append({"command": Command.DO_GIMBAL_MANAGER_CONFIGURE, "frame": Frame.MISSION,
                        "param1": -2.0, "param2": -2.0, "param3": -1.0, "param4": -1.0})
        elif item.kind is FlightItemKind.PHOTO:
            photo_number += 1
            raw.extend(_photo_items(item, photo_number, acceptance_radius_m, gimbal_now))
            gimbal_now = (round(item.gimbal_pitch_deg, 3), round(item.gimbal_yaw_deg, 3))
        elif item.kind is FlightItemKind.TRANSIT:
            raw.append({"command": Command.NAV_WAYPOINT, "frame": Frame.GLOBAL_RELATIVE_ALT,
                        "param1": item.hold_time_s, "param2": acceptance_radius_m, "param3": 0.0,
                        "param4": _yaw_param(item.heading_deg), **_position(item)})
        elif item.kind is FlightItemKind.LAND:
            raw.append({"command": Command.NAV_LAND, "frame": Frame.GLOBAL_RELATIVE_ALT, "param1": 0.0,
                        "param4": _yaw_param(item.heading_deg), **_position(item)})
        for fields in raw[start:]:
            fields["flight_item"] = index
            if item.kind is FlightItemKind.PHOTO:
                fields["photo_id"] = item.item_id
    return [RawItem(seq=seq, current=1 if seq == 0 else 0, **fields) for seq, fields in enumerate(raw)]  # type: ignore[arg-type]


def count_items(items: Sequence[FlightItem]) -> int:
    """How many raw items ``items`` become, without building them (the splitter's hot path)."""
    count = 0
    gimbal_now: tuple[float, float] | None = None
    for item in items:
        if item.kind is FlightItemKind.TAKEOFF:
            count += 3
        elif item.kind is FlightItemKind.PHOTO:
            wanted = (round(item.gimbal_pitch_deg, 3), round(item.gimbal_yaw_deg, 3))
            count += 2 + (gimbal_now != wanted)
            gimbal_now = wanted
        else:
            count += 1
    return count


def is_finite_or_none(value: float | None) -> bool:
    """Whether a param is either unset (None) or a real number: PX4 rejects infinities."""
    return value is None or math.isfinite(value)
