"""Cutting a survey into flights: each one battery and within the autopilot's mission item limit.

``split_survey`` is pure: the same survey, limits and ``done`` set always give the same flights.
The executor resumes after a failsafe or a crash by calling it again with the photo ids already
taken in ``done``.

Shape of a flight (all on routes the planner proved safe, never a straight RTL)::

    TAKEOFF   vertical climb at the take-off point to the first mission's altitude
    TRANSIT   along the mission's access_route (take-off column -> safe_path at access_s_m)
    TRANSIT   along safe_path vertices, the shorter way, from access_s_m to the first pose's path_s_m
    PHOTO ... the mission's items in order (photos and the planner's transits between them)
    TRANSIT   back along safe_path to access_s_m, then access_route reversed to the take-off column
    LAND      at the take-off point

Where the straight line between the take-off column and a mission's first (or last) pose is
proven clear at the mission's altitude, the flight takes it instead of the access route and
safe path (``shortcuts=True``; off by default: on the example sites it saved 6 % of the flight
time on one and cost 2-4 % on two others, as the greedy cuts fall elsewhere).

A mission with ``access_altitude_m`` (a courtyard entered over the roof) changes the first and
last steps: TAKEOFF climbs to the access altitude, the access route is flown at that altitude,
one TRANSIT at its last point descends vertically to the mission altitude (on safe_path at
access_s_m); the way back climbs there again, flies the route reversed at the access altitude
and descends at the take-off point (LAND, or the next mission's altitude). No shortcut is taken
for such a mission.

Switching missions inside a flight goes back out through the access route to the take-off
column, changes altitude there (one TRANSIT at the take-off xy, a vertical leg) and enters the
next mission's access route. When photos already done leave a gap inside a mission, the flight
joins the two remaining poses along safe_path (every pose lies on it at its ``path_s_m``).

Time model (:func:`estimate_flight_time_s`), conservative on purpose: every waypoint is a stop.

* a move of distance ``d`` at speed ``v`` with acceleration ``a`` takes
  ``t(d) = d / v + v / a`` when ``d >= v**2 / a`` (cruise plus one acceleration and one
  deceleration, each costing ``v / (2 a)`` over constant speed), else ``2 * sqrt(d / a)``
  (a triangular profile that never reaches ``v``);
* a leg takes ``max(t_h(horizontal, cruise_speed), t_v(|dz|, climb_speed up / descent_speed down))``;
* a yaw turn of ``|dpsi|`` degrees (shortest way) takes ``|dpsi| / yaw_rate``; a waypoint without a
  heading yaws to face its leg (PX4's default yaw mode); the first turn is taken as 180 degrees,
  since the heading on the ground is unknown;
* each photo adds ``gimbal_settle_s + hold`` (hold = the item's ``hold_time_s``, or the drone's
  ``photo_hold_s`` when the planner left it 0); transits add their hold;
* measured overheads the kinematics miss (``DroneLimits``, defaults from the recorded PX4 SITL
  runs): ``takeoff_overhead_s`` once, ``landing_overhead_s`` once, ``waypoint_overhead_s`` at
  every other item (photo or transit: settling inside the acceptance radius);
* the flight time is the sum over its items from the take-off point on the ground to touchdown;
* budget = ``flight_time_s * (1 - battery_reserve)``; a flight must fit it and
  ``count_items(items) <= max_mission_items``.

>>> round(move_time_s(30.0, 3.0, 2.0), 3)   # 10 s cruising + 1.5 s speeding up and slowing down
11.5
>>> round(move_time_s(2.0, 3.0, 2.0), 3)    # too short to reach 3 m/s
2.0
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from missions.errors import SplitError
from missions.geodesy import LocalFrame
from missions.mavlink_items import count_items
from missions.model import (
    DroneLimits,
    Flight,
    FlightItem,
    FlightItemKind,
    ItemKind,
    Mission,
    MissionItem,
    Survey,
)
from missions.safety import keepout_at

__all__ = [
    "ROUTE_SIMPLIFY_M",
    "estimate_flight_time_s",
    "estimate_remaining_time_s",
    "leg_time_s",
    "mission_flight",
    "move_time_s",
    "split_survey",
]

ROUTE_SIMPLIFY_M = 0.05  # safe_path vertices closer than this to a straight line are dropped
SHORTCUT_MARGIN_M = 0.1  # a shortcut past route vertices keeps min clearance plus this from the site model
SAME_POINT_M = 0.05  # a route point this close to the vehicle's position is not a new waypoint
FIRST_TURN_DEG = 180.0  # the heading on the ground is unknown: assume the worst turn
FACE_LEG_MIN_M = 0.5  # shorter legs do not make PX4 turn to face them


# ---------------------------------------------------------------- the time model


def move_time_s(distance_m: float, speed_m_s: float, acceleration_m_s2: float) -> float:
    """Time of a straight move from standstill to standstill (see the module's time model)."""
    if distance_m <= 0.0:
        return 0.0
    if distance_m >= speed_m_s * speed_m_s / acceleration_m_s2:
        return distance_m / speed_m_s + speed_m_s / acceleration_m_s2
    return 2.0 * math.sqrt(distance_m / acceleration_m_s2)


def leg_time_s(horizontal_m: float, dz_m: float, drone: DroneLimits) -> float:
    """Time of one leg: horizontal at cruise speed, vertical at climb or descent speed, the slower wins."""
    vertical_speed = drone.climb_speed_m_s if dz_m > 0 else drone.descent_speed_m_s
    return max(
        move_time_s(horizontal_m, drone.cruise_speed_m_s, drone.acceleration_m_s2),
        move_time_s(abs(dz_m), vertical_speed, drone.acceleration_m_s2),
    )


def _turn_deg(heading_now: float | None, heading_new: float) -> float:
    if heading_now is None:
        return FIRST_TURN_DEG
    return abs((heading_new - heading_now + 180.0) % 360.0 - 180.0)


@dataclass(frozen=True)
class _State:
    """Where the vehicle is and where it points, between items."""

    x: float
    y: float
    z: float
    heading: float | None


def _advance(
    items: Sequence[FlightItem], state: _State, drone: DroneLimits, ground_z_m: float
) -> tuple[float, _State]:
    """Time to fly ``items`` from ``state``, and the state after them."""
    total = 0.0
    for item in items:
        dx, dy = item.x_m - state.x, item.y_m - state.y
        horizontal = math.hypot(dx, dy)
        target_z = ground_z_m if item.kind is FlightItemKind.LAND else item.z_m
        total += leg_time_s(horizontal, target_z - state.z, drone)
        heading = state.heading
        if horizontal >= FACE_LEG_MIN_M and item.kind is not FlightItemKind.LAND:
            leg_bearing = math.degrees(math.atan2(dx, dy)) % 360.0
            if item.heading_deg is None:
                total += _turn_deg(heading, leg_bearing) / drone.yaw_rate_deg_s
                heading = leg_bearing
        if item.heading_deg is not None:
            total += _turn_deg(heading, item.heading_deg) / drone.yaw_rate_deg_s
            heading = item.heading_deg
        if item.kind is FlightItemKind.PHOTO:
            total += drone.gimbal_settle_s
        if item.kind is FlightItemKind.TAKEOFF:
            total += drone.takeoff_overhead_s
        elif item.kind is FlightItemKind.LAND:
            total += drone.landing_overhead_s
        else:
            total += drone.waypoint_overhead_s
        total += item.hold_time_s
        state = _State(item.x_m, item.y_m, target_z, heading)
    return total, state


def estimate_flight_time_s(
    items: Sequence[FlightItem], drone: DroneLimits, *, ground_z_m: float = 0.0
) -> float:
    """Estimated time of a whole flight, from the ground under its first item to touchdown."""
    if not items:
        return 0.0
    start = _State(items[0].x_m, items[0].y_m, ground_z_m, None)
    return _advance(items, start, drone, ground_z_m)[0]


def estimate_remaining_time_s(
    items: Sequence[FlightItem],
    drone: DroneLimits,
    *,
    x_m: float,
    y_m: float,
    z_m: float,
    heading_deg: float | None = None,
    ground_z_m: float = 0.0,
) -> float:
    """Time to fly the rest of a flight, ``items``, from where the vehicle is now (the executor's
    in-flight estimate, so that plan and flight agree on one time model)."""
    if not items:
        return 0.0
    return _advance(items, _State(x_m, y_m, z_m, heading_deg), drone, ground_z_m)[0]


# ---------------------------------------------------------------- routes on a mission's geometry


class _Route:
    """A mission's safe_path (closed loop) and access_route, as arrays."""

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.path = np.asarray(mission.safe_path, dtype=float).reshape(-1, 2)
        if len(self.path) >= 2:
            closed = np.vstack([self.path, self.path[:1]])
            self.cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(closed, axis=0).T))])
        else:
            self.cum = np.zeros(1)
        self.length = float(self.cum[-1])
        self.access = np.asarray(mission.access_route, dtype=float).reshape(-1, 2)

    @property
    def has_path(self) -> bool:
        return self.length > 0.0

    def point_at(self, s_m: float) -> np.ndarray:
        """The point at arc position ``s_m`` (taken modulo the loop's length)."""
        s = s_m % self.length
        i = int(np.clip(np.searchsorted(self.cum, s, side="right") - 1, 0, len(self.path) - 1))
        j = (i + 1) % len(self.path)
        seg = self.cum[i + 1] - self.cum[i]
        t = 0.0 if seg <= 0 else (s - self.cum[i]) / seg
        point: np.ndarray = self.path[i] + t * (self.path[j] - self.path[i])
        return point

    def between(self, s_from: float, s_to: float) -> np.ndarray:
        """Vertices strictly between two arc positions, the shorter way round, in travel order."""
        if not self.has_path:
            return np.zeros((0, 2))
        length = self.length
        forward = (s_to - s_from) % length
        vertex_s = self.cum[:-1]
        eps = 1e-6
        if forward <= length - forward:
            offset = (vertex_s - s_from) % length
            keep = (offset > eps) & (offset < forward - eps)
        else:
            offset = (s_from - vertex_s) % length
            keep = (offset > eps) & (offset < length - forward - eps)
        order = np.argsort(offset[keep], kind="stable")
        vertices: np.ndarray = self.path[keep][order]
        return vertices

    @property
    def entry(self) -> np.ndarray | None:
        """Where the access route meets safe_path (None when there is neither)."""
        if len(self.access):
            last: np.ndarray = self.access[-1]
            return last
        return self.point_at(self.mission.access_s_m) if self.has_path else None


def _simplify(points: np.ndarray) -> np.ndarray:
    """Drop route vertices that lie within ROUTE_SIMPLIFY_M of a straight line (endpoints kept)."""
    if len(points) <= 2:
        return points
    line = shapely.simplify(shapely.LineString(points), ROUTE_SIMPLIFY_M, preserve_topology=False)
    return np.asarray(line.coords, dtype=float)


# ---------------------------------------------------------------- building flights


def _hold(item: MissionItem, drone: DroneLimits) -> float:
    return item.hold_time_s if item.hold_time_s > 0.0 else drone.photo_hold_s



def _viewless_item(
    kind: FlightItemKind,
    x_m: float,
    y_m: float,
    z_m: float,
    latitude_deg: float,
    longitude_deg: float,
    relative_altitude_m: float,
    mission_id: str | None,
) -> FlightItem:
    """A take-off, transit or landing step: no heading, gimbal level, no hold, no photo.

    Built unvalidated (``model_construct``): the splitter's hot path; lat/lon may still be NaN
    here and are filled from the local position before the flight is returned.
    """
    return FlightItem.model_construct(
        kind=kind,
        x_m=x_m,
        y_m=y_m,
        z_m=z_m,
        latitude_deg=latitude_deg,
        longitude_deg=longitude_deg,
        relative_altitude_m=relative_altitude_m,
        heading_deg=None,
        gimbal_pitch_deg=0.0,
        gimbal_yaw_deg=0.0,
        hold_time_s=0.0,
        mission_id=mission_id,
        item_id=None,
    )

class _Builder:
    """Makes FlightItems (without lat/lon until ``finish``) from routes and mission items."""

    def __init__(self, survey: Survey, drone: DroneLimits, *, shortcuts: bool = False) -> None:
        self.survey = survey
        self.drone = drone
        self.frame = LocalFrame(
            survey.origin.latitude_deg, survey.origin.longitude_deg, survey.origin.altitude_amsl_m
        )
        self.routes = {m.id: _Route(m) for m in survey.missions}
        self.takeoff = survey.takeoff
        self.shortcuts = shortcuts
        self._keepout: dict[str, shapely.Geometry] = {}
        self._shortcut_zones: dict[str, shapely.Geometry] = {}
        self._fence = shapely.Polygon(survey.geofence)
        shapely.prepare(self._fence)

    @staticmethod
    def access_z(mission: Mission) -> float:
        """The local z at which the mission's access route is flown."""
        return mission.altitude_m if mission.access_altitude_m is None else mission.access_altitude_m

    def _straight_is_clear(self, mission: Mission, a: tuple[float, float], b: tuple[float, float]) -> bool:
        """Whether the straight leg a-b at the mission's altitude is proven clear.

        Proven means: it stays ``min_clearance_m + gps_error_m`` (the planner's own margin) from
        every building and obstacle cross-section standing at that height, and inside the
        geofence. The survey carrying no polygons at all proves nothing.
        """
        if not self.shortcuts or mission.access_altitude_m is not None:
            return False
        if mission.id not in self._keepout:
            plan = self.survey.plan
            zone = keepout_at(self.survey, mission.altitude_m, plan.min_clearance_m + plan.gps_error_m)
            shapely.prepare(zone)
            self._keepout[mission.id] = zone
        zone = self._keepout[mission.id]
        if zone.is_empty and not any(m.building or m.obstacles for m in self.survey.missions):
            return False
        leg = shapely.LineString([a, b]) if a != b else shapely.Point(a)
        return bool(self._fence.covers(leg) and not zone.intersects(leg))

    def _shortcut(self, route: np.ndarray, mission: Mission, z: float | None) -> np.ndarray:
        """Skip route vertices where the straight leg keeps min clearance from the site model.

        A route along a tour through free space passes every pose of the mission; re-entering a
        long mission after a battery swap would otherwise spend the item limit on transits. Only
        with a site model (``Survey.solids``): legacy cross-sections prove nothing off the path.
        """
        if len(route) <= 2 or not self.survey.solids:
            return route
        height = mission.altitude_m if z is None else z
        key = f"{height:.3f}"
        if key not in self._shortcut_zones:
            zone = keepout_at(self.survey, height, self.survey.plan.min_clearance_m + SHORTCUT_MARGIN_M)
            shapely.prepare(zone)
            self._shortcut_zones[key] = zone
        zone = self._shortcut_zones[key]
        kept = [0]
        while kept[-1] < len(route) - 1:
            i = kept[-1]
            j = len(route) - 1
            while j > i + 1:
                leg = shapely.LineString([route[i], route[j]])
                if self._fence.covers(leg) and (zone.is_empty or not zone.intersects(leg)):
                    break
                j -= 1
            kept.append(j)
        return route[kept]

    # -- single items
    def transit(self, x: float, y: float, mission: Mission, z: float | None = None) -> FlightItem:
        """A TRANSIT at the mission's altitude, or at local ``z`` (the relative altitude follows)."""
        z_m = mission.altitude_m if z is None else z
        return _viewless_item(
            FlightItemKind.TRANSIT,
            float(x),
            float(y),
            z_m,
            math.nan,
            math.nan,
            mission.relative_altitude_m + (z_m - mission.altitude_m),
            mission.id,
        )

    def from_mission_item(self, item: MissionItem, mission: Mission, *, as_photo: bool) -> FlightItem:
        photo = as_photo and item.kind is ItemKind.PHOTO
        return FlightItem.model_construct(
            kind=FlightItemKind.PHOTO if photo else FlightItemKind.TRANSIT,
            x_m=item.x_m,
            y_m=item.y_m,
            z_m=item.z_m,
            latitude_deg=item.latitude_deg,
            longitude_deg=item.longitude_deg,
            relative_altitude_m=item.relative_altitude_m,
            heading_deg=item.heading_deg if photo or item.kind is ItemKind.TRANSIT else None,
            gimbal_pitch_deg=item.gimbal_pitch_deg,
            gimbal_yaw_deg=item.gimbal_yaw_deg,
            hold_time_s=_hold(item, self.drone) if photo else item.hold_time_s,
            mission_id=mission.id,
            item_id=item.id if photo else None,
        )

    def takeoff_item(self, mission: Mission) -> FlightItem:
        t = self.takeoff
        z_m = self.access_z(mission)
        return _viewless_item(
            FlightItemKind.TAKEOFF,
            t.x_m,
            t.y_m,
            z_m,
            t.latitude_deg,
            t.longitude_deg,
            mission.relative_altitude_m + (z_m - mission.altitude_m),
            mission.id,
        )

    def land_item(self) -> FlightItem:
        t = self.takeoff
        return _viewless_item(
            FlightItemKind.LAND, t.x_m, t.y_m, t.z_m, t.latitude_deg, t.longitude_deg, 0.0, None
        )

    # -- routes
    def _transits(
        self,
        start: tuple[float, float],
        points: list[np.ndarray],
        mission: Mission,
        end: tuple[float, float] | None = None,
        z: float | None = None,
    ) -> list[FlightItem]:
        """TRANSITs through ``points`` (simplified) from ``start``; ``end`` bounds the route, not emitted."""
        stacked = [np.asarray([start], float), *[np.asarray(p, float).reshape(-1, 2) for p in points]]
        if end is not None:
            stacked.append(np.asarray([end], float))
        route = self._shortcut(_simplify(np.vstack(stacked)), mission, z)
        interior = route[1:-1] if end is not None else route[1:]
        out: list[FlightItem] = []
        last = np.asarray(start, float)
        for p in interior:
            if np.hypot(*(p - last)) <= SAME_POINT_M:
                continue
            if end is not None and np.hypot(p[0] - end[0], p[1] - end[1]) <= SAME_POINT_M:
                continue
            out.append(self.transit(p[0], p[1], mission, z))
            last = p
        return out

    def enter(self, mission: Mission, first: MissionItem) -> list[FlightItem]:
        """From the take-off column at the mission's altitude to (not including) its first pose.

        Straight when that is proven clear, else along the access route and the safe path.
        """
        start = (self.takeoff.x_m, self.takeoff.y_m)
        if self._straight_is_clear(mission, start, (first.x_m, first.y_m)):
            return []
        route = self.routes[mission.id]
        if mission.access_altitude_m is not None and len(route.access):
            return self._enter_from_above(mission, first, route)
        points: list[np.ndarray] = [route.access]
        if route.has_path and first.path_s_m is not None:
            entry = route.entry
            if not len(route.access) and entry is not None:
                points.append(entry[None, :])
            points.append(route.between(mission.access_s_m, first.path_s_m))
        return self._transits((self.takeoff.x_m, self.takeoff.y_m), points, mission, (first.x_m, first.y_m))

    def leave(self, mission: Mission, last: MissionItem) -> list[FlightItem]:
        """From the mission's last pose back to the take-off column (included), at the mission's altitude.

        Straight when that is proven clear, else along the safe path and the access route reversed.
        """
        home = (self.takeoff.x_m, self.takeoff.y_m)
        if self._straight_is_clear(mission, (last.x_m, last.y_m), home):
            return [] if (last.x_m, last.y_m) == home else [self.transit(home[0], home[1], mission)]
        route = self.routes[mission.id]
        if mission.access_altitude_m is not None and len(route.access):
            return self._leave_upwards(mission, last, route)
        points: list[np.ndarray] = []
        if route.has_path and last.path_s_m is not None:
            points.append(route.between(last.path_s_m, mission.access_s_m))
            if not len(route.access) and route.entry is not None:
                points.append(route.entry[None, :])
        points.append(route.access[::-1])
        points.append(np.array([[self.takeoff.x_m, self.takeoff.y_m]]))
        return self._transits((last.x_m, last.y_m), points, mission)

    def _enter_from_above(self, mission: Mission, first: MissionItem, route: _Route) -> list[FlightItem]:
        """The access route at the access altitude, a vertical descent at its end, safe_path to ``first``."""
        z = self.access_z(mission)
        start = (self.takeoff.x_m, self.takeoff.y_m)
        entry = route.access[-1]
        out = self._transits(start, [route.access[1:]], mission, None, z)
        if not out or np.hypot(out[-1].x_m - entry[0], out[-1].y_m - entry[1]) > SAME_POINT_M:
            out.append(self.transit(entry[0], entry[1], mission, z))  # the route's end, even if it is short
        out.append(self.transit(out[-1].x_m, out[-1].y_m, mission))  # descend vertically
        here = (out[-1].x_m, out[-1].y_m)
        if route.has_path and first.path_s_m is not None:
            out += self._transits(
                here, [route.between(mission.access_s_m, first.path_s_m)], mission, (first.x_m, first.y_m)
            )
        return out

    def _leave_upwards(self, mission: Mission, last: MissionItem, route: _Route) -> list[FlightItem]:
        """safe_path back to the entry point, a vertical climb there, the route reversed up high."""
        z = self.access_z(mission)
        entry = route.access[-1]
        points: list[np.ndarray] = []
        if route.has_path and last.path_s_m is not None:
            points.append(route.between(last.path_s_m, mission.access_s_m))
        points.append(entry[None, :])
        out = self._transits((last.x_m, last.y_m), points, mission)
        here = (out[-1].x_m, out[-1].y_m) if out else (last.x_m, last.y_m)
        out.append(self.transit(here[0], here[1], mission, z))  # climb vertically
        home = (self.takeoff.x_m, self.takeoff.y_m)
        out += self._transits(here, [route.access[::-1], np.array([home])], mission, None, z)
        if np.hypot(out[-1].x_m - home[0], out[-1].y_m - home[1]) > SAME_POINT_M:
            out.append(self.transit(home[0], home[1], mission, z))
        return out

    def join(self, mission: Mission, a: int, b: int, done_between: bool) -> list[FlightItem]:
        """Items between pose ``a`` and pose ``b`` (indices into mission.items), both excluded."""
        items = mission.items
        pa, pb = items[a], items[b]
        route = self.routes[mission.id]
        if done_between and pa.path_s_m is not None and pb.path_s_m is not None and route.has_path:
            return self._transits(
                (pa.x_m, pa.y_m), [route.between(pa.path_s_m, pb.path_s_m)], mission, (pb.x_m, pb.y_m)
            )
        return [self.from_mission_item(item, mission, as_photo=False) for item in items[a + 1 : b]]

    def switch(
        self, m_from: Mission, last: MissionItem, m_to: Mission, first: MissionItem
    ) -> list[FlightItem]:
        """Out of one mission through its access route, change altitude at the take-off xy, into the next."""
        out = self.leave(m_from, last)
        z_to = self.access_z(m_to)
        if abs(z_to - self.access_z(m_from)) > SAME_POINT_M:
            out.append(self.transit(self.takeoff.x_m, self.takeoff.y_m, m_to, z_to))
        return out + self.enter(m_to, first)

    def finish(self, items: list[FlightItem], index: int, budget_s: float) -> Flight:
        """Real, validated FlightItems with lat/lon for every route point, and the Flight."""
        missing = [i for i, item in enumerate(items) if math.isnan(item.latitude_deg)]
        lat, lon = self.frame.to_wgs84([items[i].x_m for i in missing], [items[i].y_m for i in missing])
        fixed = {
            i: (float(a), float(o))
            for i, a, o in zip(missing, np.atleast_1d(lat), np.atleast_1d(lon), strict=True)
        }
        final: list[FlightItem] = []
        for i, item in enumerate(items):
            fields = dict(item.__dict__)
            if i in fixed:
                fields["latitude_deg"], fields["longitude_deg"] = fixed[i]
            final.append(FlightItem(**fields))
        photo_ids = [item.item_id for item in final if item.kind is FlightItemKind.PHOTO and item.item_id]
        mission_ids: list[str] = []
        for item in final:
            if item.kind is FlightItemKind.PHOTO and item.mission_id and item.mission_id not in mission_ids:
                mission_ids.append(item.mission_id)
        return Flight(
            index=index,
            items=final,
            photo_ids=photo_ids,
            mission_ids=mission_ids,
            mavlink_item_count=count_items(final),
            estimated_time_s=estimate_flight_time_s(final, self.drone, ground_z_m=self.takeoff.z_m),
            budget_s=budget_s,
        )


@dataclass(frozen=True)
class _Pose:
    """A pending photo: its mission, index into mission.items, and the pose."""

    mission: Mission
    index: int

    @property
    def item(self) -> MissionItem:
        return self.mission.items[self.index]


class _Open:
    """A flight being filled: its body (no return yet) with the running item count and time."""

    def __init__(self, builder: _Builder, first: _Pose) -> None:
        self.b = builder
        self.body = [
            builder.takeoff_item(first.mission),
            *builder.enter(first.mission, first.item),
            builder.from_mission_item(first.item, first.mission, as_photo=True),
        ]
        self.count = count_items(self.body)
        t = builder.takeoff
        self.time, self.state = _advance(self.body, _State(t.x_m, t.y_m, t.z_m, None), builder.drone, t.z_m)
        self.last = first

    def extension(self, pose: _Pose, done_between: bool) -> list[FlightItem]:
        """Items from the current last pose to ``pose`` (included)."""
        last = self.last
        if pose.mission.id == last.mission.id:
            middle = self.b.join(pose.mission, last.index, pose.index, done_between)
        else:
            middle = self.b.switch(last.mission, last.item, pose.mission, pose.item)
        return [*middle, self.b.from_mission_item(pose.item, pose.mission, as_photo=True)]

    def cost_with(self, extra: list[FlightItem], end: _Pose) -> tuple[int, float]:
        """(MAVLink items, seconds) of the whole flight if ``extra`` were added and it then returned."""
        rest = [*extra, *self.b.leave(end.mission, end.item), self.b.land_item()]
        last_photo = self.body[-1]  # the body always ends with a photo: the gimbal state count_items carries
        count = self.count + count_items([last_photo, *rest]) - count_items([last_photo])
        seconds, _ = _advance(rest, self.state, self.b.drone, self.b.takeoff.z_m)
        return count, self.time + seconds

    def add(self, extra: list[FlightItem], end: _Pose) -> None:
        last_photo = self.body[-1]
        self.count += count_items([last_photo, *extra]) - count_items([last_photo])
        seconds, self.state = _advance(extra, self.state, self.b.drone, self.b.takeoff.z_m)
        self.time += seconds
        self.body.extend(extra)
        self.last = end

    def close(self) -> list[FlightItem]:
        return [*self.body, *self.b.leave(self.last.mission, self.last.item), self.b.land_item()]


def _pending(survey: Survey, done: Collection[str]) -> list[tuple[_Pose, bool]]:
    """Photos not yet taken in flying order, each with 'a done photo lies between it and the previous'."""
    out: list[tuple[_Pose, bool]] = []
    done_set = set(done)
    for mission in survey.missions:
        gap = False
        for index, item in enumerate(mission.items):
            if item.kind is not ItemKind.PHOTO:
                continue
            if item.id in done_set:
                gap = True
                continue
            out.append((_Pose(mission, index), gap))
            gap = False
    return out


def split_survey(
    survey: Survey, drone: DroneLimits | None = None, *, done: Collection[str] = (), shortcuts: bool = False
) -> list[Flight]:
    """Cut the photos not in ``done`` into flights, each fitting one battery and the item limit.

    Greedy in flying order: a flight takes poses while the whole flight, its safe way home
    included, still fits ``budget = flight_time_s * (1 - battery_reserve)`` and
    ``max_mission_items``. Ids in ``done`` that are not in the survey are ignored. With
    ``shortcuts`` a flight enters and leaves a mission in a straight line at its altitude where
    that is proven clear (``min_clearance_m + gps_error_m`` from every cross-section standing
    there, inside the geofence); otherwise, and always without, it takes the access route and
    safe path. Raises ``SplitError`` when a single pose cannot fit a battery (naming the pose
    and both figures).
    """
    limits = drone or survey.drone
    budget = limits.flight_time_s * (1.0 - limits.battery_reserve)
    builder = _Builder(survey, limits, shortcuts=shortcuts)
    pending = _pending(survey, done)
    flights: list[Flight] = []
    i = 0
    while i < len(pending):
        first = pending[i][0]
        flight = _Open(builder, first)
        count, seconds = flight.cost_with([], first)
        if count > limits.max_mission_items or seconds > budget:
            raise SplitError(
                f"photo pose {first.item.id!r} (mission {first.mission.id!r}) cannot fit one flight alone: "
                f"{count} MAVLink items (limit {limits.max_mission_items}), {seconds:.0f} s estimated "
                f"(budget {budget:.0f} s = {limits.flight_time_s:g} s x (1 - {limits.battery_reserve:g}))"
            )
        i += 1
        while i < len(pending):
            pose, gap = pending[i]
            extra = flight.extension(pose, gap)
            count, seconds = flight.cost_with(extra, pose)
            if count > limits.max_mission_items or seconds > budget:
                break
            flight.add(extra, pose)
            i += 1
        flights.append(builder.finish(flight.close(), len(flights) + 1, budget))
    return flights


def mission_flight(
    survey: Survey, mission_id: str, drone: DroneLimits | None = None, *, shortcuts: bool = False
) -> Flight:
    """One mission flown whole as one flight, ignoring battery and item limits (per-mission exports)."""
    limits = drone or survey.drone
    builder = _Builder(survey, limits, shortcuts=shortcuts)
    survey.mission(mission_id)  # KeyError naming it when there is no such mission
    poses = [(p, gap) for p, gap in _pending(survey, ()) if p.mission.id == mission_id]
    if not poses:
        raise SplitError(f"mission {mission_id!r} has no photo poses")
    flight = _Open(builder, poses[0][0])
    for pose, gap in poses[1:]:
        flight.add(flight.extension(pose, gap), pose)
    return builder.finish(flight.close(), 1, limits.flight_time_s * (1.0 - limits.battery_reserve))
