"""Preflight checks: refuse to fly, before any upload, what would leave the fence, the altitude
limit, the battery or the take-off spot.

Why the executor checks again although the planner already did: the survey file may have been
edited or come from elsewhere, and the vehicle's real state (battery, where it stands) is known
only now. The checks work on the raw items that would be uploaded, so what is checked is what
flies. When ``missions.safety`` is present its clearance check runs as well.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from executor.link import Link, Snapshot
from missions.errors import FlightError, SafetyError
from missions.geodesy import LocalFrame, distance_m
from missions.mavlink_items import RawItem
from missions.model import Flight, Survey

__all__ = [
    "PreflightReport",
    "VehicleLimits",
    "check_battery",
    "check_fence_and_altitude",
    "check_vehicle",
    "check_vehicle_limits",
    "flight_battery_need",
    "read_vehicle_limits",
    "run_preflight",
]

# How far the vehicle may stand from the planned take-off point (GNSS error plus a margin).
TAKEOFF_TOLERANCE_M = 15.0


@dataclass(frozen=True)
class PreflightReport:
    """What the preflight measured (logged into the journal)."""

    items: int
    max_relative_altitude_m: float
    battery_need: float
    battery_now: float
    takeoff_offset_m: float


def check_fence_and_altitude(survey: Survey, items: Sequence[RawItem], source: str = "survey") -> float:
    """SafetyError unless every position item is inside the geofence and under the altitude limit.

    Returns the highest relative altitude. Vectorised: all positions projected at once.
    """
    positions = [it for it in items if it.is_position]
    if not positions:
        raise SafetyError("the flight has no position items", source=source)
    frame = LocalFrame(survey.origin.latitude_deg, survey.origin.longitude_deg, survey.origin.altitude_amsl_m)
    lat = np.array([it.x for it in positions])
    lon = np.array([it.y for it in positions])
    alt = np.array([it.z for it in positions])
    x, y = frame.to_local(lat, lon)
    fence = shapely.Polygon(survey.geofence).buffer(1e-6)
    inside = shapely.contains_xy(fence, x, y)
    if not inside.all():
        bad = positions[int(np.flatnonzero(~inside)[0])]
        raise SafetyError(
            f"mission item {bad.seq} (photo {bad.photo_id or '-'}) at {bad.x:.7f},{bad.y:.7f} "
            "is outside the geofence",
            source=source,
            field="geofence",
        )
    limit = min(survey.max_altitude_m, survey.drone.max_altitude_m)
    if float(alt.max()) > limit + 1e-6:
        bad = positions[int(np.argmax(alt))]
        raise SafetyError(
            f"mission item {bad.seq} at {bad.z:.1f} m is above the altitude limit {limit:.1f} m",
            source=source,
            field="max_altitude_m",
        )
    return float(alt.max())


def flight_battery_need(flight: Flight, survey: Survey) -> float:
    """Battery fraction the flight needs: its estimated time over the endurance, plus the reserve."""
    return flight.estimated_time_s / survey.drone.flight_time_s + survey.drone.battery_reserve


def check_battery(flight: Flight, survey: Survey, battery_now: float) -> float:
    """FlightError when the battery cannot fly ``flight`` and keep the reserve; the need."""
    need = flight_battery_need(flight, survey)
    if math.isfinite(battery_now) and battery_now + 1e-9 < need:
        raise FlightError(
            f"battery at {battery_now:.0%} but flight {flight.index} needs {need:.0%} "
            f"({flight.estimated_time_s:.0f} s of {survey.drone.flight_time_s:.0f} s plus "
            f"{survey.drone.battery_reserve:.0%} reserve): swap the battery",
            field="battery",
        )
    return need


def check_vehicle(survey: Survey, snap: Snapshot, tolerance_m: float = TAKEOFF_TOLERANCE_M) -> float:
    """FlightError unless the vehicle has a position and stands near the take-off point; the offset."""
    if not snap.has_position:
        raise FlightError("the vehicle reports no global position", field="health")
    offset = distance_m(
        snap.latitude_deg, snap.longitude_deg, survey.takeoff.latitude_deg, survey.takeoff.longitude_deg
    )
    if offset > tolerance_m:
        raise SafetyError(
            f"the vehicle is {offset:.0f} m from the planned take-off point (limit {tolerance_m:.0f} m)",
            field="takeoff",
        )
    return offset


def check_clearance(flight: Flight, survey: Survey) -> None:
    """Run ``missions.safety.assert_flight_safe`` when the foundation module provides it."""
    try:
        safety = importlib.import_module("missions.safety")
    except ModuleNotFoundError:
        return
    check = getattr(safety, "assert_flight_safe", None)
    if check is not None:
        check(flight, survey)


def run_preflight(
    survey: Survey,
    flight: Flight,
    items: Sequence[RawItem],
    snap: Snapshot,
    *,
    takeoff_tolerance_m: float = TAKEOFF_TOLERANCE_M,
    check_battery_now: bool = True,
) -> PreflightReport:
    """Every check, cheapest first; raises the first failure."""
    top = check_fence_and_altitude(survey, items, source=f"flight {flight.index}")
    check_clearance(flight, survey)
    offset = check_vehicle(survey, snap, takeoff_tolerance_m)
    need = check_battery(flight, survey, snap.battery_remaining if check_battery_now else math.nan)
    return PreflightReport(len(items), top, need, snap.battery_remaining, offset)


# PX4 parameters that limit what a mission may do (0 or absent = no limit).
_LIMIT_PARAMS = ("GF_MAX_HOR_DIST", "GF_MAX_VER_DIST", "MIS_DIST_1WP", "MPC_XY_VEL_MAX", "MIS_YAW_ERR")


@dataclass(frozen=True)
class VehicleLimits:
    """What the vehicle reports about its own limits (None = not reported or not limited)."""

    max_horizontal_m: float | None = None
    max_vertical_m: float | None = None
    max_first_waypoint_m: float | None = None
    max_speed_m_s: float | None = None
    # MIS_YAW_ERR: PX4 starts a waypoint's hold once the heading is this close to param4, and
    # photographs after the hold without turning further (the photo's heading guarantee).
    yaw_error_deg: float | None = None


async def read_vehicle_limits(link: Link, timeout_s: float = 20.0) -> VehicleLimits:
    """Read PX4's geofence, first-waypoint and speed limits (one parameter-list request: a missing
    parameter read one by one costs MAVSDK's full retry time); unreadable = not limited."""
    try:
        params = await link.call(
            "read the vehicle's parameters", link.param.get_all_params, timeout_s=timeout_s
        )
    except FlightError:
        return VehicleLimits()
    values: dict[str, float] = {p.name: float(p.value) for p in params.float_params}
    values.update({p.name: float(p.value) for p in params.int_params})

    def limit(name: str) -> float | None:
        value = values.get(name)
        return value if value is not None and value > 0 else None

    return VehicleLimits(
        limit("GF_MAX_HOR_DIST"),
        limit("GF_MAX_VER_DIST"),
        limit("MIS_DIST_1WP"),
        limit("MPC_XY_VEL_MAX"),
        limit("MIS_YAW_ERR"),
    )


def check_vehicle_limits(survey: Survey, items: Sequence[RawItem], limits: VehicleLimits) -> list[str]:
    """SafetyError when the flight exceeds the vehicle's own fence; warnings for softer limits."""
    positions = [it for it in items if it.is_position]
    home = (survey.takeoff.latitude_deg, survey.takeoff.longitude_deg)
    if limits.max_vertical_m is not None:
        top = max(it.z for it in positions)
        if top > limits.max_vertical_m:
            raise SafetyError(
                f"the flight climbs to {top:.1f} m but the vehicle's GF_MAX_VER_DIST is "
                f"{limits.max_vertical_m:.1f} m",
                field="GF_MAX_VER_DIST",
            )
    far = max(distance_m(home[0], home[1], it.x, it.y) for it in positions)
    if limits.max_horizontal_m is not None and far > limits.max_horizontal_m:
        raise SafetyError(
            f"the flight goes {far:.0f} m from home but the vehicle's GF_MAX_HOR_DIST is "
            f"{limits.max_horizontal_m:.0f} m",
            field="GF_MAX_HOR_DIST",
        )
    warnings = []
    first = next((it for it in positions if it.command != 22), None)
    if limits.max_first_waypoint_m is not None and first is not None:
        gap = distance_m(home[0], home[1], first.x, first.y)
        if gap > limits.max_first_waypoint_m:
            # PX4 1.17 only warns ("Has no effect on mission validity"): so do we.
            warnings.append(
                f"the first waypoint is {gap:.0f} m from home, beyond the vehicle's MIS_DIST_1WP "
                f"{limits.max_first_waypoint_m:.0f} m (PX4 warns only)"
            )
    if limits.max_speed_m_s is not None and survey.drone.cruise_speed_m_s > limits.max_speed_m_s:
        warnings.append(
            f"cruise speed {survey.drone.cruise_speed_m_s} m/s is above the vehicle's "
            f"MPC_XY_VEL_MAX {limits.max_speed_m_s} m/s: flights will take longer than estimated"
        )
    return warnings
