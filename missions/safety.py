"""The safety check of a flight: clearance from walls and obstacles, geofence, altitude limit.

A flight is a chain of legs: from the take-off point on the ground up to the TAKEOFF item, then
from each item to the next, and from the last item down to the ground (LAND). A leg is either
horizontal (both ends at one altitude) or anything else, which is checked as the 3-D segment's
whole altitude band (a vertical leg at the take-off point is checked at every altitude it
passes, from the ground to the mission altitude).

Which polygons a leg must keep clear of: every mission's ``building`` and ``obstacles``
cross-sections. A cross-section of mission ``m`` stands from the ground up to its ``top_m``
when the planner wrote it, else up to ``m.altitude_m`` (the height at which it was cut). A leg
whose lowest point is below that top is checked against it in plan view, so an upper floor's
outline also guards the legs below it and a tall tree seen at a low mission guards the legs
above that mission up to the tree's top.

Legs away from every mission altitude (an access route flown over the roof into a courtyard,
``Mission.access_altitude_m``, and the vertical legs down to and up from it) follow the same
rule: a vertical leg is checked against every cross-section standing anywhere in its band, a
horizontal one against every cross-section standing at its height, written by whichever mission.
No mission cross-section was cut at such a height, so a cross-section whose ``top_m`` is unknown
(it is only known to stand up to its mission's altitude) might reach it: an off-mission leg (one
with an end neither at a mission altitude nor on the ground) is checked against every such
cross-section of every mission, whatever its altitude, and against a cross-section with a known
``top_m`` when it starts below that top. An unknown height never passes unchecked.

With a site model (``Survey.solids``, what every survey the planner writes carries) the rule is
simpler and stricter, and the missions' cross-sections are not read: every solid stands from its
``bottom_m`` (the ground when None) to its ``top_m``, and a leg must keep ``min_clearance_m``
horizontally from every solid whose vertical extent, grown by ``min_clearance_m`` up and down,
meets the leg's altitudes (a cylinder of that radius and half-height round every point of the leg:
the Euclidean clearance is then at least ``min_clearance_m``, vertically too). The ground is a
solid like any other (``kind`` terrain); only the take-off climb and the final descent, which must
touch it, are measured against the terrain only where it rises more than ``min_clearance_m`` above
the take-off ground.

>>> leg = Leg(0, (-30.0, -14.0, 0.0), (-30.0, -14.0, 5.0), "ground -> takeoff")
>>> leg.low_m, leg.high_m   # a vertical climb is checked at every height from 0 to 5 m
(0.0, 5.0)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely

from missions.errors import SafetyError
from missions.geodesy import LocalFrame
from missions.model import Flight, FlightItem, FlightItemKind, Polygon2D, Survey

__all__ = [
    "FlightCheck",
    "Leg",
    "Violation",
    "assert_flight_safe",
    "check_flight",
    "check_flights",
    "flight_legs",
    "keepout_at",
]

TOLERANCE_M = 1e-6
GEOFENCE_TOLERANCE_M = 0.01
LEVEL_M = 0.01  # legs whose ends differ less than this in height are horizontal
POSITION_TOLERANCE_M = 0.5  # lat/lon and x/y of one item may differ by rounding, never by more
ALTITUDE_TOLERANCE_M = 0.1
MIN_HEIGHT_M = 1.0  # above the origin's ground: lower than this is not flying, it is hitting the ground


@dataclass(frozen=True)
class Leg:
    """One straight piece of a flight, in local metres."""

    index: int
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    label: str

    @property
    def low_m(self) -> float:
        return min(self.start[2], self.end[2])

    @property
    def high_m(self) -> float:
        return max(self.start[2], self.end[2])


@dataclass(frozen=True)
class Violation:
    """A leg that breaks a rule, with the figure that breaks it."""

    leg: int
    kind: str  # "clearance", "geofence", "altitude", "position"
    message: str
    value_m: float


@dataclass(frozen=True)
class FlightCheck:
    """The result of checking one flight: violations (empty when safe) and the figures measured."""

    flight_index: int
    leg_count: int
    min_clearance_m: float | None  # smallest distance of any leg to any relevant polygon
    max_relative_altitude_m: float
    violations: tuple[Violation, ...] = field(default=())

    @property
    def ok(self) -> bool:
        return not self.violations

    def summary(self) -> str:
        """One line for the CLI and the report."""
        clearance = "n/a" if self.min_clearance_m is None else f"{self.min_clearance_m:.2f} m"
        state = "safe" if self.ok else f"{len(self.violations)} violation(s)"
        return (
            f"flight {self.flight_index:02d}: {self.leg_count} legs, min clearance {clearance}, "
            f"max altitude {self.max_relative_altitude_m:.1f} m: {state}"
        )


def _describe(item: FlightItem) -> str:
    name = item.kind.value
    return f"{name} {item.item_id}" if item.item_id else name


def flight_legs(flight: Flight, survey: Survey) -> list[Leg]:
    """The legs of a flight, the climb from the ground and the final descent included."""
    t = survey.takeoff
    legs: list[Leg] = []
    position = (t.x_m, t.y_m, t.z_m)
    previous = "ground"
    for item in flight.items:
        if item.kind is FlightItemKind.LAND:
            above = (item.x_m, item.y_m, position[2])
            if np.hypot(above[0] - position[0], above[1] - position[1]) > LEVEL_M:
                legs.append(Leg(len(legs), position, above, f"{previous} -> above land"))
            legs.append(Leg(len(legs), above, (item.x_m, item.y_m, t.z_m), "land"))
            position, previous = (item.x_m, item.y_m, t.z_m), "land"
            continue
        target = (item.x_m, item.y_m, item.z_m)
        legs.append(Leg(len(legs), position, target, f"{previous} -> {_describe(item)}"))
        position, previous = target, _describe(item)
    return legs


@dataclass(frozen=True)
class _Solid:
    """A cross-section that stands from the ground to ``top_m``."""

    geometry: shapely.Geometry
    top_m: float
    label: str
    top_known: bool = True


@dataclass(frozen=True)
class _ModelSolid:
    """A prism of the site model: from ``bottom_m`` (-inf: the ground) to ``top_m``."""

    geometry: shapely.Geometry
    bottom_m: float
    top_m: float
    terrain: bool
    label: str


_MODEL_CACHE: dict[int, tuple[Survey, list[_ModelSolid]]] = {}


def _model_solids(survey: Survey) -> list[_ModelSolid]:
    """The survey's site model as prisms: the parts of one solid (same kind, label, bottom and top)
    joined into one geometry, built once per survey object (the splitter and the check ask often)."""
    cached = _MODEL_CACHE.get(id(survey))
    if cached is not None and cached[0] is survey:
        return cached[1]
    groups: dict[tuple[str, str, float, float], list[shapely.Polygon]] = {}
    for polygon in survey.solids:
        top = polygon.top_m if polygon.top_m is not None else np.inf
        bottom = polygon.bottom_m if polygon.bottom_m is not None else -np.inf
        key = (polygon.kind, polygon.label, bottom, top)
        groups.setdefault(key, []).append(shapely.Polygon(polygon.exterior, polygon.holes))
    out = []
    for (kind, label, bottom, top), parts in groups.items():
        geometry = shapely.multipolygons(parts) if len(parts) > 1 else parts[0]
        shapely.prepare(geometry)
        name = f"{kind} {label}".strip() if label else kind
        out.append(_ModelSolid(geometry, bottom, top, kind == "terrain", name))
    if len(_MODEL_CACHE) > 8:
        _MODEL_CACHE.clear()
    _MODEL_CACHE[id(survey)] = (survey, out)
    return out


REPORT_BAND_M = 10.0  # clearances up to this beyond the minimum are measured exactly for the figures


def _distances_where(lines: np.ndarray, geoms: np.ndarray, relevant: np.ndarray, needed: float) -> np.ndarray:
    """Leg-to-solid distances for the relevant pairs only, exact up to ``needed + REPORT_BAND_M``
    (the smallest clearance is reported), the rest set to that band (they pass by far)."""
    out = np.full(relevant.shape, np.inf)
    li, si = np.nonzero(relevant)
    if not len(li):
        return out
    near = shapely.dwithin(lines[li], geoms[si], needed + REPORT_BAND_M)
    out[li, si] = needed + REPORT_BAND_M
    out[li[near], si[near]] = shapely.distance(lines[li[near]], geoms[si[near]])
    return out


def _ground_leg(leg: Leg, survey: Survey) -> bool:
    """The take-off climb or the final descent: a vertical leg with an end on the take-off ground."""
    t = survey.takeoff
    on_ground = min(leg.start[2], leg.end[2]) <= t.z_m + LEVEL_M
    vertical = np.hypot(leg.start[0] - leg.end[0], leg.start[1] - leg.end[1]) <= LEVEL_M
    return bool(on_ground and vertical)


def _model_relevance(legs: Sequence[Leg], solids: Sequence[_ModelSolid], survey: Survey) -> np.ndarray:
    """Per leg and solid: does the solid, grown by the clearance vertically, meet the leg's altitudes."""
    c = survey.plan.min_clearance_m
    lows = np.array([leg.low_m for leg in legs])
    highs = np.array([leg.high_m for leg in legs])
    ground = np.array([_ground_leg(leg, survey) for leg in legs])
    # the take-off column only meets the terrain where it rises more than c above the take-off ground
    terrain_low = np.where(ground, np.maximum(lows, survey.takeoff.z_m + 2.0 * c), lows)
    tops = np.array([s.top_m for s in solids])
    bottoms = np.array([s.bottom_m for s in solids])
    terrain = np.array([s.terrain for s in solids])
    low = np.where(terrain[None, :], terrain_low[:, None], lows[:, None])
    relevant: np.ndarray = (low < tops[None, :] + c - TOLERANCE_M) & (highs[:, None] > bottoms[None, :] - c)
    return relevant


def _solids(survey: Survey) -> list[_Solid]:
    out: list[_Solid] = []

    def add(polygon: Polygon2D, mission_id: str, altitude_m: float, what: str) -> None:
        geometry = shapely.Polygon(polygon.exterior, polygon.holes)
        top = polygon.top_m if polygon.top_m is not None else altitude_m
        name = f"{what} {polygon.label}".strip() if polygon.label else what
        out.append(_Solid(geometry, top, f"{name} (mission {mission_id})", polygon.top_m is not None))

    for mission in survey.missions:
        for polygon in mission.building:
            add(polygon, mission.id, mission.altitude_m, "building")
        for polygon in mission.obstacles:
            add(polygon, mission.id, mission.altitude_m, "obstacle")
    return out


def keepout_at(survey: Survey, z_m: float, margin_m: float) -> shapely.Geometry:
    """The area a horizontal leg at height ``z_m`` must not enter: every cross-section standing that
    high (by the same rule as :func:`check_flight`), grown by ``margin_m``. Empty when none stands there.
    """
    c = survey.plan.min_clearance_m
    model = _model_solids(survey)
    if model:
        standing = tuple(i for i, s in enumerate(model) if s.bottom_m - c < z_m < s.top_m + c)
        shapes = [model[i].geometry for i in standing]
    else:
        legacy = _solids(survey)
        standing = tuple(i for i, s in enumerate(legacy) if z_m < s.top_m + TOLERANCE_M)
        shapes = [legacy[i].geometry for i in standing]
    if not shapes:
        return shapely.Polygon()
    cache = _keepout_cache(survey)
    key = (standing, margin_m)
    if key not in cache:
        union = cache.get((standing, None))
        if union is None:
            union = cache[(standing, None)] = shapely.union_all(shapes)
        cache[key] = union.buffer(margin_m, quad_segs=8)
    return cache[key]


_KEEPOUT_CACHE: dict[int, tuple[Survey, dict[tuple[tuple[int, ...], float | None], shapely.Geometry]]] = {}


def _keepout_cache(survey: Survey) -> dict[tuple[tuple[int, ...], float | None], shapely.Geometry]:
    """Per survey object: the union of each set of standing cross-sections, and its grown zones.

    A site model's cross-sections are many staircase outlines; their union costs about 0.2 s, and
    the splitter asks the same heights again for every flight and every set of outputs.
    """
    cached = _KEEPOUT_CACHE.get(id(survey))
    if cached is not None and cached[0] is survey:
        return cached[1]
    if len(_KEEPOUT_CACHE) > 8:
        _KEEPOUT_CACHE.clear()
    zones: dict[tuple[tuple[int, ...], float | None], shapely.Geometry] = {}
    _KEEPOUT_CACHE[id(survey)] = (survey, zones)
    return zones


def _off_mission(legs: Sequence[Leg], survey: Survey) -> np.ndarray:
    """Per leg: an end at a height that is neither a mission altitude nor the take-off ground."""
    known = np.array([m.altitude_m for m in survey.missions] + [survey.takeoff.z_m])
    ends = np.array([[leg.start[2], leg.end[2]] for leg in legs]).reshape(-1, 2)
    at_known = (np.abs(ends[:, :, None] - known[None, None, :]) <= ALTITUDE_TOLERANCE_M).any(axis=2)
    off: np.ndarray = ~at_known.all(axis=1)
    return off


def check_flight(flight: Flight, survey: Survey) -> FlightCheck:
    """Check every leg of ``flight`` against the survey's polygons, geofence and altitude limit."""
    legs = flight_legs(flight, survey)
    violations: list[Violation] = []
    needed = survey.plan.min_clearance_m
    lines = shapely.linestrings([[leg.start[:2], leg.end[:2]] for leg in legs]) if legs else np.array([])
    # A zero-length leg (vertical) is a degenerate line; distance still works on it as a point.
    model = _model_solids(survey)
    solids: Sequence[_Solid | _ModelSolid] = model if model else _solids(survey)
    min_clearance: float | None = None
    if legs and solids:
        geoms = np.array([s.geometry for s in solids], dtype=object)
        if model:
            relevant = _model_relevance(legs, model, survey)
            distances = _distances_where(lines, geoms, relevant, needed)
        else:
            distances = shapely.distance(lines[:, None], geoms[None, :])
            legacy = _solids(survey)
            lows = np.array([leg.low_m for leg in legs])
            tops = np.array([s.top_m for s in legacy])
            relevant = lows[:, None] < tops[None, :] + TOLERANCE_M
            unknown = np.array([not s.top_known for s in legacy])
            relevant |= _off_mission(legs, survey)[:, None] & unknown[None, :]
        masked = np.where(relevant, distances, np.inf)
        if np.isfinite(masked).any():
            min_clearance = float(masked.min())
        for li, si in zip(*np.nonzero(masked < needed - TOLERANCE_M), strict=True):
            leg, solid = legs[li], solids[si]
            violations.append(
                Violation(
                    int(li),
                    "clearance",
                    f"leg {li} ({leg.label}) at {leg.low_m:.1f}-{leg.high_m:.1f} m is {masked[li, si]:.2f} m from "
                    f"{solid.label}; needs {needed:g} m",
                    float(masked[li, si]),
                )
            )
    if legs and not solids:
        violations.append(
            Violation(
                0,
                "clearance",
                "the survey carries no building or obstacle polygons: clearance cannot be checked",
                0.0,
            )
        )
    fence = shapely.Polygon(survey.geofence)
    if legs:
        outside = ~shapely.covers(fence.buffer(GEOFENCE_TOLERANCE_M), lines)
        for li in np.nonzero(outside)[0]:
            leg = legs[li]
            violations.append(
                Violation(
                    int(li),
                    "geofence",
                    f"leg {li} ({leg.label}) leaves the geofence",
                    float(shapely.distance(fence, lines[li])),
                )
            )
    limit = min(survey.max_altitude_m, survey.drone.max_altitude_m)
    max_alt = 0.0
    for index, item in enumerate(flight.items):
        max_alt = max(max_alt, item.relative_altitude_m)
        if item.relative_altitude_m > limit + TOLERANCE_M:
            violations.append(
                Violation(
                    index,
                    "altitude",
                    f"item {index} ({_describe(item)}) at {item.relative_altitude_m:.1f} m "
                    f"above take-off exceeds the limit of {limit:g} m",
                    item.relative_altitude_m,
                )
            )
    terrain_known = any(p.kind == "terrain" for p in survey.solids)
    for index, item in enumerate(flight.items):
        if terrain_known:
            break  # the terrain is a solid of the site model: its clearance was measured above
        if item.kind is not FlightItemKind.LAND and item.z_m < MIN_HEIGHT_M:
            violations.append(
                Violation(
                    index,
                    "altitude",
                    f"item {index} ({_describe(item)}) flies {item.z_m:.1f} m "
                    f"above the ground; at least {MIN_HEIGHT_M:g} m is needed",
                    item.z_m,
                )
            )
    violations += _consistency(flight, survey)
    violations.sort(key=lambda v: (v.leg, v.kind))
    return FlightCheck(flight.index, len(legs), min_clearance, max_alt, tuple(violations))


def _consistency(flight: Flight, survey: Survey) -> list[Violation]:
    """The autopilot flies lat/lon and relative altitude, this check reads x/y/z: they must agree.

    A hand-edited or corrupted survey.json could otherwise pass the clearance check in local
    metres and fly somewhere else.
    """
    o, t = survey.origin, survey.takeoff
    frame = LocalFrame(o.latitude_deg, o.longitude_deg, o.altitude_amsl_m)
    items = flight.items
    out: list[Violation] = []
    if not items:
        return out
    lat = np.array([i.latitude_deg for i in items] + [t.latitude_deg])
    lon = np.array([i.longitude_deg for i in items] + [t.longitude_deg])
    x, y = frame.to_local(lat, lon)
    off = np.hypot(
        x - np.array([i.x_m for i in items] + [t.x_m]), y - np.array([i.y_m for i in items] + [t.y_m])
    )
    for index in (int(i) for i in np.nonzero(off > POSITION_TOLERANCE_M)[0]):
        what = "the take-off point" if index == len(items) else f"item {index} ({_describe(items[index])})"
        out.append(
            Violation(
                int(index),
                "position",
                f"{what}: latitude/longitude are {off[index]:.1f} m from its local x/y (corrupted survey?)",
                float(off[index]),
            )
        )
    for position, item in enumerate(items):
        if item.kind is FlightItemKind.LAND:
            continue
        gap = abs(item.relative_altitude_m - (item.z_m - t.z_m))
        if gap > ALTITUDE_TOLERANCE_M:
            out.append(
                Violation(
                    position,
                    "altitude",
                    f"item {position} ({_describe(item)}): relative altitude "
                    f"{item.relative_altitude_m:.1f} m disagrees with its height {item.z_m:.1f} m "
                    f"above a take-off at {t.z_m:.1f} m",
                    gap,
                )
            )
    return out


def check_flights(flights: Sequence[Flight], survey: Survey) -> list[FlightCheck]:
    """Check several flights."""
    return [check_flight(flight, survey) for flight in flights]


def assert_flight_safe(flight: Flight, survey: Survey) -> FlightCheck:
    """``check_flight``, raising ``SafetyError`` that names the first bad leg (the executor's preflight)."""
    result = check_flight(flight, survey)
    if not result.ok:
        first = result.violations[0]
        more = f" (and {len(result.violations) - 1} more)" if len(result.violations) > 1 else ""
        raise SafetyError(first.message + more, source=f"flight {flight.index:02d}")
    return result
