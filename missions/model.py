"""The survey model: what the planner writes and the executor flies (the contract between them).

Frames and units, everywhere in this model:

* local frame: ENU metres about ``Survey.origin`` (x east, y north, z up, z = 0 the origin's ground);
* ``relative_altitude_m``: metres above the take-off point (what PX4 flies with MAV_FRAME 3/6);
* ``altitude_amsl_m``: metres above mean sea level (WGS84 ellipsoid height as GNSS gives it);
* headings: compass degrees, 0 = north, clockwise, in [0, 360);
* gimbal pitch: degrees, 0 = horizontal, -90 = nadir; gimbal yaw: degrees relative to the vehicle's nose.

Every model is frozen pydantic: a survey file is data, never mutated in place.
"""

from __future__ import annotations

import math
import os
from enum import Enum
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

__all__ = [
    "SCHEMA_VERSION",
    "Camera",
    "DroneLimits",
    "Flight",
    "FlightItem",
    "FlightItemKind",
    "GeoPoint",
    "ItemKind",
    "Mission",
    "MissionItem",
    "MissionKind",
    "MissionStats",
    "PlanSettings",
    "Polygon2D",
    "Survey",
    "TakeoffPoint",
    "XY",
]

SCHEMA_VERSION: Literal[1] = 1

XY = Annotated[list[float], Field(min_length=2, max_length=2, description="[x_m, y_m] in the local frame")]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


def _compass(value: float) -> float:
    """Normalise a heading into [0, 360) so files compare equal after round trips."""
    if not math.isfinite(value):
        raise ValueError("heading must be a finite number of degrees")
    return value % 360.0


class GeoPoint(_Frozen):
    """A WGS84 position; ``altitude_amsl_m`` is the ground (or point) height above sea level."""

    latitude_deg: float = Field(ge=-90.0, le=90.0)
    longitude_deg: float = Field(ge=-180.0, le=180.0)
    altitude_amsl_m: float = Field(default=0.0, ge=-500.0, le=9000.0)


class Camera(_Frozen):
    """The camera's optics: fields of view always; sensor and image size when known (for GSD)."""

    name: str = "custom"
    hfov_deg: float = Field(gt=1.0, lt=179.0, description="horizontal field of view of the image's long side")
    vfov_deg: float = Field(gt=1.0, lt=179.0, description="vertical field of view of the image's short side")
    sensor_width_mm: float | None = Field(default=None, gt=0)
    sensor_height_mm: float | None = Field(default=None, gt=0)
    focal_length_mm: float | None = Field(default=None, gt=0)
    image_width_px: int | None = Field(default=None, gt=0)
    image_height_px: int | None = Field(default=None, gt=0)

    def footprint_m(self, distance_m: float) -> tuple[float, float]:
        """Width and height in metres that the image covers on a frontal plane at ``distance_m``."""
        return (
            2.0 * distance_m * math.tan(math.radians(self.hfov_deg) / 2.0),
            2.0 * distance_m * math.tan(math.radians(self.vfov_deg) / 2.0),
        )

    def gsd_cm_px(self, distance_m: float) -> float | None:
        """Ground sampling distance at ``distance_m`` in cm/pixel, when the image width is known."""
        if self.image_width_px is None:
            return None
        return 100.0 * self.footprint_m(distance_m)[0] / self.image_width_px


class DroneLimits(_Frozen):
    """What the vehicle and its battery allow; the splitter and the executor's preflight read these."""

    max_mission_items: int = Field(default=99, ge=8, le=10000)
    flight_time_s: float = Field(default=1200.0, gt=30.0, description="full-battery endurance in hover/cruise")
    battery_reserve: float = Field(default=0.2, ge=0.0, lt=0.9, description="fraction kept for landing safely")
    cruise_speed_m_s: float = Field(default=3.0, gt=0.2, le=25.0)
    climb_speed_m_s: float = Field(default=1.5, gt=0.1, le=10.0)
    descent_speed_m_s: float = Field(default=1.0, gt=0.1, le=10.0)
    acceleration_m_s2: float = Field(default=2.0, gt=0.1, le=20.0)
    yaw_rate_deg_s: float = Field(default=45.0, gt=1.0, le=720.0)
    gimbal_settle_s: float = Field(default=0.5, ge=0.0, le=10.0)
    photo_hold_s: float = Field(default=1.0, ge=0.0, le=30.0, description="hover time at each photo pose")
    # PX4's NAV_ACC_RAD default. With 0.5 m PX4 SITL overshot waypoints and crept away along the leg
    # (5 of 6 wall flights, shared/px4-sitl-capture run 3); with 2.0 m none of 10 did. The photo
    # waypoint's hold lets the vehicle settle on the pose after acceptance (captures 0.5-1.6 m off).
    acceptance_radius_m: float = Field(default=2.0, gt=0.0, le=10.0)
    max_altitude_m: float = Field(default=120.0, gt=2.0, le=500.0, description="altitude limit above take-off")
    # What the kinematic time model misses, from the recorded PX4 SITL runs (shared/px4-sitl-capture):
    # 20 m climbed in 19 s at 1.5 m/s, 30 m landed in 34 s at 1 m/s plus 2 s to disarm, 15 m legs ~1.5 s slow.
    takeoff_overhead_s: float = Field(default=5.0, ge=0.0, le=120.0, description="arming, spool-up, slow climb start")
    landing_overhead_s: float = Field(default=5.0, ge=0.0, le=120.0, description="slow final descent and disarm")
    waypoint_overhead_s: float = Field(default=1.0, ge=0.0, le=30.0, description="settling at each waypoint stop")


class PlanSettings(_Frozen):
    """The planner's tunables as the site asked for them (recorded in the survey for the report)."""

    k: int = Field(default=3, ge=1, le=10, description="views required of every wall patch")
    distance_m: float = Field(default=8.0, gt=1.0, le=100.0, description="flight distance from the wall")
    vertical_overlap: float = Field(default=0.7, ge=0.0, lt=0.95)
    for_reconstruction: bool = Field(
        default=True,
        description=(
            "plan for one SfM model: view windows, bridge rings, joined chains (docs/planning.md); "
            "false: the coverage plan, the fewest photos that give every patch K views (inspection)"
        ),
    )
    max_view_angle_deg: float = Field(default=30.0, ge=0.0, le=89.0, description="heading freedom from path normal")
    max_incidence_deg: float = Field(default=70.0, gt=0.0, lt=90.0)
    max_range_m: float | None = Field(default=None, gt=0.0, description="default 3 x distance_m")
    patch_size_m: float = Field(default=1.0, gt=0.05, le=10.0)
    path_sampling_m: float = Field(default=1.0, gt=0.05, le=10.0)
    gps_error_m: float = Field(default=2.0, ge=0.0, le=20.0)
    min_clearance_m: float = Field(default=2.0, gt=0.0, le=50.0)
    solver: Literal["min-photos", "greedy", "exact", "ga"] = "min-photos"
    visibility_model: Literal["strict", "paper"] = "strict"
    photos_per_mission: int | None = Field(default=None, ge=1, description="fixed N (paper mode); None = fewest")
    roof: bool = True
    roof_height_above_m: float = Field(default=15.0, gt=1.0, le=200.0)
    roof_front_overlap: float = Field(
        default=0.75, ge=0.0, lt=0.98, description="nadir roof grid, along a line (Pix4D's usual 75 %)"
    )
    roof_side_overlap: float = Field(
        default=0.6, ge=0.0, lt=0.98, description="nadir roof grid, between lines (Pix4D's usual 60 %)"
    )
    seed: int = 0
    time_limit_s: float = Field(default=10.0, gt=0.0)

    @property
    def range_m(self) -> float:
        """The maximum useful camera-to-patch range."""
        return self.max_range_m if self.max_range_m is not None else 3.0 * self.distance_m


class Polygon2D(_Frozen):
    """A polygon in the local frame: an exterior ring and holes, rings not repeating the first vertex."""

    exterior: list[XY] = Field(min_length=3)
    holes: list[list[XY]] = Field(default_factory=list)
    top_m: float | None = Field(default=None, description="local z of the object's top, if known")
    bottom_m: float | None = Field(
        default=None, description="local z of the object's underside (an overhang); None: it stands on the ground"
    )
    kind: Literal["building", "obstacle", "terrain"] = Field(
        default="obstacle", description="terrain: the ground itself (the take-off column may start on it)"
    )
    label: str = ""


class ItemKind(str, Enum):
    """What a mission item is for."""

    PHOTO = "photo"
    TRANSIT = "transit"


class MissionItem(_Frozen):
    """One planned pose: a photo pose, or a transit waypoint inserted to keep clear of an obstacle."""

    id: str = Field(description="unique in the survey, stable across re-planning of the same site")
    kind: ItemKind
    x_m: float
    y_m: float
    z_m: float = Field(description="height above the origin's ground")
    latitude_deg: float
    longitude_deg: float
    relative_altitude_m: float = Field(description="above the take-off point")
    heading_deg: float = Field(description="vehicle heading at the pose, compass degrees")
    gimbal_pitch_deg: float = Field(default=0.0, ge=-90.0, le=30.0)
    gimbal_yaw_deg: float = Field(default=0.0, ge=-180.0, le=180.0)
    hold_time_s: float = Field(default=0.0, ge=0.0)
    path_s_m: float | None = Field(default=None, description="arc position on the mission's safe path")
    patches_seen: int = Field(default=0, ge=0)

    _norm_heading = field_validator("heading_deg")(_compass)


class MissionKind(str, Enum):
    """Wall missions circle a level at one altitude; the roof mission is a nadir lawnmower."""

    WALL = "wall"
    ROOF = "roof"


class MissionStats(_Frozen):
    """What the planner measured about the mission it wrote (shown in the report, checked in tests)."""

    photo_count: int = 0
    transit_count: int = 0
    patch_count: int = 0
    coverage: list[float] = Field(default_factory=list, description="fraction of patches seen by >= 1..K photos")
    coverage_of_visible: list[float] = Field(default_factory=list, description="same, over patches seeable at all")
    deficit_u: float = 0.0
    lower_bound_u: float | None = None
    min_clearance_wall_m: float | None = None
    min_clearance_obstacle_m: float | None = None
    path_length_m: float = 0.0
    estimated_time_s: float = 0.0
    solver: str = ""
    solve_time_s: float = 0.0
    stage_times_s: dict[str, float] = Field(default_factory=dict)
    notes: list[str] = Field(default_factory=list)


class Mission(_Frozen):
    """All poses at one altitude (a wall level), or the roof lawnmower, in flying order.

    Safety contract, checked by ``missions.safety``: every edge of ``safe_path`` and of
    ``access_route``, and every leg between consecutive items, keeps at least
    ``PlanSettings.min_clearance_m`` from ``building`` and ``obstacles``; every item with a
    ``path_s_m`` lies on ``safe_path`` at that arc position, so the splitter may join any two
    items along the path. The access route is flown at ``access_altitude_m`` when set (else at
    ``altitude_m``; its edges then keep the clearance from every cross-section standing at that
    height), then a vertical descent at the route's last point (on ``safe_path`` at
    ``access_s_m``) to the mission altitude; the way back mirrors it: a climb there, the route
    reversed at ``access_altitude_m``, and the descent at the take-off point.
    """

    id: str
    kind: MissionKind
    altitude_m: float = Field(description="local z of every item")
    relative_altitude_m: float
    items: list[MissionItem]
    safe_path: list[XY] = Field(default_factory=list, description="closed obstacle-free loop (last != first)")
    access_route: list[XY] = Field(
        default_factory=list,
        description="safe route at this altitude from the take-off point to safe_path (first = take-off)",
    )
    access_s_m: float = Field(default=0.0, description="arc position on safe_path where access_route ends")
    access_altitude_m: float | None = Field(
        default=None,
        description="local z at which access_route is flown (None: altitude_m), e.g. over the roof",
    )
    building: list[Polygon2D] = Field(default_factory=list, description="the target building at this altitude")
    obstacles: list[Polygon2D] = Field(default_factory=list, description="real obstacles at this altitude, undilated")
    stats: MissionStats = Field(default_factory=MissionStats)

    @model_validator(mode="after")
    def _unique_ids(self) -> Mission:
        ids = [item.id for item in self.items]
        if len(set(ids)) != len(ids):
            raise ValueError(f"mission {self.id}: item ids are not unique")
        return self

    @property
    def photos(self) -> list[MissionItem]:
        """The photo poses, in flying order."""
        return [item for item in self.items if item.kind is ItemKind.PHOTO]


class TakeoffPoint(_Frozen):
    """Where the vehicle starts and lands; its ground altitude is the zero of every relative altitude."""

    latitude_deg: float
    longitude_deg: float
    altitude_amsl_m: float
    x_m: float
    y_m: float
    z_m: float = 0.0


class Survey(_Frozen):
    """A whole planned survey of one building: the file ``survey.json``."""

    schema_version: Literal[1] = SCHEMA_VERSION
    name: str
    site_file: str = Field(
        default="",
        description=(
            "the site file it was planned from; in survey.json relative to survey.json's folder (or absolute), "
            "so the folder can be moved and read from anywhere; resolve it with Survey.site_path"
        ),
    )
    origin: GeoPoint
    takeoff: TakeoffPoint
    camera: Camera
    drone: DroneLimits
    plan: PlanSettings
    geofence: list[XY] = Field(min_length=3, description="inclusion polygon in the local frame")
    geofence_wgs84: list[list[float]] = Field(min_length=3, description="the same as [lat, lon] pairs")
    max_altitude_m: float = Field(gt=0, description="altitude limit above take-off")
    missions: list[Mission]
    solids: list[Polygon2D] = Field(
        default_factory=list,
        description=(
            "the site model: everything the site's data shows (building, obstacles, reconnaissance mesh, "
            "terrain) as prisms from bottom_m (None: the ground) to top_m; when given, the safety check "
            "measures every leg against these and not the missions' cross-sections"
        ),
    )
    notes: list[str] = Field(default_factory=list)

    @model_validator(mode="after")
    def _unique_item_ids(self) -> Survey:
        ids = [item.id for mission in self.missions for item in mission.items]
        if len(set(ids)) != len(ids):
            raise ValueError("item ids are not unique across missions")
        mission_ids = [m.id for m in self.missions]
        if len(set(mission_ids)) != len(mission_ids):
            raise ValueError("mission ids are not unique")
        return self

    def site_path(self, survey_file: str | Path | None = None) -> Path | None:
        """The site file as an absolute path: the one resolver of ``site_file`` every reader uses.

        A relative ``site_file`` is relative to the folder of ``survey_file`` (the survey.json it
        was read from); without ``survey_file`` (a survey just planned, not yet saved) to the
        working directory, as the user typed it. None when the survey names no site file.

        >>> s = Survey.model_construct(site_file="../sites/box/site.yaml")
        >>> s.site_path("/data/out/survey.json").as_posix()
        '/data/sites/box/site.yaml'
        """
        if not self.site_file:
            return None
        path = Path(self.site_file).expanduser()
        if not path.is_absolute():
            base = Path(survey_file).parent if survey_file is not None else Path()
            path = base / path
        return Path(os.path.normpath(path.absolute()))

    def mission(self, mission_id: str) -> Mission:
        """The mission with this id (KeyError naming it otherwise)."""
        for mission in self.missions:
            if mission.id == mission_id:
                return mission
        raise KeyError(f"no mission {mission_id!r} in survey {self.name!r}")

    @property
    def photo_ids(self) -> list[str]:
        """Every photo pose id in planned flying order."""
        return [item.id for mission in self.missions for item in mission.photos]


class FlightItemKind(str, Enum):
    """The steps of one battery's flight, as they become MAVLink mission items."""

    TAKEOFF = "takeoff"
    TRANSIT = "transit"
    PHOTO = "photo"
    LAND = "land"


class FlightItem(_Frozen):
    """A step of a flight; photo steps carry the survey item id they realise."""

    kind: FlightItemKind
    x_m: float
    y_m: float
    z_m: float
    latitude_deg: float
    longitude_deg: float
    relative_altitude_m: float
    heading_deg: float | None = None
    gimbal_pitch_deg: float = 0.0
    gimbal_yaw_deg: float = 0.0
    hold_time_s: float = 0.0
    mission_id: str | None = None
    item_id: str | None = None

    _norm_heading = field_validator("heading_deg")(lambda v: None if v is None else _compass(v))


class Flight(_Frozen):
    """One battery: take-off, a contiguous run of photo poses (maybe of several missions), land."""

    index: int = Field(ge=1, description="1-based flying order")
    items: list[FlightItem]
    photo_ids: list[str] = Field(description="survey item ids photographed, in order")
    mission_ids: list[str]
    mavlink_item_count: int = Field(ge=0)
    estimated_time_s: float = Field(ge=0)
    budget_s: float = Field(ge=0, description="usable battery time: flight_time_s x (1 - reserve)")
