"""The site file itself (YAML or JSON): its pydantic model and ``load_site``.

File paths inside a site file are relative to the site file (``SiteFile.path_of``). Every
problem becomes one ``SiteError`` line naming the file and the field path, for example
``site.yaml: plan.k: Input should be greater than or equal to 1``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, model_validator

from missions.errors import SiteError
from missions.model import DroneLimits, PlanSettings
from missions.site.cameras import CameraSpec
from missions.site.geojson import check_ring
from missions.site.reading import format_validation_error, read_structured

__all__ = [
    "DEFAULT_LEVEL_HEIGHT_M",
    "MAX_ORIGIN_DISTANCE_M",
    "LatLon",
    "Origin",
    "SiteFile",
    "TargetFilter",
    "load_site",
]

MAX_ORIGIN_DISTANCE_M = 2000.0  # an origin, take-off or mesh farther than this from the building is a mistake
DEFAULT_LEVEL_HEIGHT_M = 3.0


class _Strict(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class LatLon(_Strict):
    """A WGS84 position on the ground."""

    lat: float = Field(ge=-90.0, le=90.0)
    lon: float = Field(ge=-180.0, le=180.0)


class Origin(LatLon):
    """The local frame's origin; ``alt`` is the ground there in metres AMSL."""

    alt: float = Field(default=0.0, ge=-500.0, le=9000.0)


class TargetFilter(_Strict):
    """Which buildings of a many-building file are targets: by property values, in a polygon, near the origin.

    ``property`` defaults to the building id property (a CityJSON file: the CityObject id); a
    building is a target when any of its features has one of the values ``in`` (compared as
    text), when its footprint's centroid lies inside ``polygon`` (a ring of ``[lon, lat]``
    positions), or when that centroid lies within ``radius_m`` of the site's ``origin``.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", populate_by_name=True)

    property: str | None = None
    in_: Annotated[list[str | int], Field(min_length=1)] | None = Field(default=None, alias="in")
    polygon: (
        Annotated[list[Annotated[list[float], Field(min_length=2, max_length=2)]], Field(min_length=4)] | None
    ) = None
    radius_m: float | None = Field(default=None, gt=0.0, le=MAX_ORIGIN_DISTANCE_M)

    @model_validator(mode="after")
    def _one_filter(self) -> TargetFilter:
        if [self.in_, self.polygon, self.radius_m].count(None) != 2:
            raise ValueError(
                "give exactly one of 'in' (a list of values), 'polygon' (a [lon, lat] ring) or 'radius_m' "
                "(metres round the origin)"
            )
        if self.polygon is not None:
            check_ring(self.polygon, "polygon")
        return self


class SiteFile(_Strict):
    """The site file's fields (paths as written; resolve them with :meth:`path_of`)."""

    name: str | None = Field(default=None, description="survey name; default the site file's stem")
    origin: Origin | None = Field(default=None, description="default: the footprint centroid, alt 0")
    building: str | None = Field(
        default=None,
        description="GeoJSON of the target building (levels, parts), or a CityJSON city model (building_id: "
        "one target; without it a district of its buildings)",
    )
    building_id: str | None = Field(
        default=None,
        description="with a CityJSON building file: the target's CityObject id (the rest: neighbours)",
    )
    neighbour_radius_m: float = Field(
        default=100.0,
        gt=0.0,
        le=2000.0,
        description="with a CityJSON building file: buildings this close to the target are its neighbours",
    )
    building_mesh: str | None = Field(default=None, description="mesh of the target building instead")
    mesh: str | None = Field(default=None, description="reconnaissance mesh of the whole site")
    mesh_crs: str | int | None = Field(
        default=None,
        description="CRS of mesh and building_mesh vertices (e.g. EPSG:32632); default local ENU",
    )
    mesh_offset: Annotated[list[float], Field(min_length=3, max_length=3)] = Field(
        default_factory=lambda: [0.0, 0.0, 0.0], description="added to mesh vertices before any transform"
    )
    obstacles: str | None = Field(default=None, description="GeoJSON of trees, poles, neighbours")
    dem: str | None = Field(
        default=None,
        description="DEM GeoTIFF of the ground (any CRS, in the file); heights in origin.alt's datum",
    )
    takeoff: LatLon | None = Field(
        default=None,
        description="default: a safe point the planner picks; for a district, the depot the surveys start from",
    )
    building_id_property: str | None = Field(
        default=None,
        description="the feature property grouping a many-building file into buildings (default building_id)",
    )
    targets: TargetFilter | None = Field(
        default=None, description="which buildings of a many-building file to survey (default: all)"
    )
    level_height_m: float = Field(default=DEFAULT_LEVEL_HEIGHT_M, gt=0.5, le=20.0)
    camera: CameraSpec = Field(default_factory=lambda: CameraSpec(preset="dji-phantom-4-pro"))
    drone: DroneLimits = Field(default_factory=DroneLimits)
    plan: PlanSettings = Field(default_factory=PlanSettings)
    _source_path: str = PrivateAttr(default="")

    @property
    def source_path(self) -> str:
        """The file this site was read from (set by ``load_site``; paths resolve against its folder)."""
        return self._source_path

    @model_validator(mode="before")
    @classmethod
    def _shorthands(cls, data: Any) -> Any:
        """``camera: dji-mavic-3`` means the preset; the paper writes ``K`` where the model has ``k``."""
        if isinstance(data, dict) and isinstance(data.get("camera"), str):
            data = {**data, "camera": {"preset": data["camera"]}}
        if isinstance(data, dict) and isinstance(data.get("plan"), dict) and "K" in data["plan"]:
            plan = dict(data["plan"])
            if "k" in plan:
                raise ValueError("plan: give K or k, not both")
            plan["k"] = plan.pop("K")
            data = {**data, "plan": plan}
        return data

    @model_validator(mode="after")
    def _one_building(self) -> SiteFile:
        if (self.building is None) == (self.building_mesh is None):
            raise ValueError("give exactly one of building (GeoJSON) or building_mesh")
        if self.building is None and (self.targets is not None or self.building_id_property is not None):
            raise ValueError("targets and building_id_property need building (a GeoJSON of many buildings)")
        if self.building is None and self.building_id is not None:
            raise ValueError("building_id needs building (a CityJSON city model)")
        if self.building_id is not None and self.targets is not None:
            raise ValueError("give building_id (one target) or targets (a district), not both")
        return self

    def path_of(self, relative: str) -> Path:
        """A path from the site file, resolved against the site file's folder."""
        path = Path(relative).expanduser()
        return path if path.is_absolute() else Path(self.source_path).parent / path


def load_site(path: str | Path) -> SiteFile:
    """Read and validate a site file (not yet the files it references: see ``planning.load_scene``)."""
    site_path = Path(path)
    data = read_structured(site_path)
    if not isinstance(data, dict):
        raise SiteError(
            "a site file must be a mapping of fields (origin, building, camera, ...)", source=str(path)
        )
    try:
        site = SiteFile.model_validate(data)
    except ValidationError as exc:
        field, message = format_validation_error(exc)
        raise SiteError(message, source=str(site_path), field=field or None) from exc
    site._source_path = str(site_path)
    return site
