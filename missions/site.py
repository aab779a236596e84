"""The site file: what a user brings (origin, building, meshes, obstacles, camera, drone, plan).

A site file is YAML or JSON; file paths inside it are relative to the site file. Every problem
becomes one ``SiteError`` line naming the file and the field path, for example
``site.yaml: plan.k: Input should be greater than or equal to 1`` or
``building.geojson: features[2].geometry.coordinates[0]: ring is not closed``.

GeoJSON (RFC 7946: WGS84 longitude, latitude[, height]) is parsed with pydantic models here
too, so that a broken ring is reported with its place in the file. Heights come from the
feature properties ``height`` / ``min_height`` in metres above ground (OSM conventions), or from
``building:levels`` (and ``building:min_level``) times the site's ``level_height_m``.

>>> camera = CameraSpec(preset="dji-phantom-4-pro").to_camera()
>>> round(camera.hfov_deg, 1), round(camera.vfov_deg, 1), camera.image_width_px
(73.7, 53.1, 5472)
"""

from __future__ import annotations

import json
import math
import re
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import shapely
import trimesh
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_validator,
)
from pyproj import Transformer
from pyproj.exceptions import CRSError, ProjError

from missions.errors import SiteError
from missions.geodesy import LocalFrame
from missions.model import Camera, DroneLimits, PlanSettings

__all__ = [
    "CAMERA_PRESETS",
    "DEFAULT_LEVEL_HEIGHT_M",
    "CameraPreset",
    "CameraSpec",
    "DemGrid",
    "Feature",
    "FeatureCollection",
    "GeoJSONFile",
    "LatLon",
    "LineStringGeometry",
    "MultiPolygonGeometry",
    "Origin",
    "PointGeometry",
    "PolygonGeometry",
    "SiteFile",
    "SiteGeometry",
    "SitePart",
    "TargetFilter",
    "TileBuilding",
    "TileGeometry",
    "check_building_limits",
    "feature_heights",
    "format_validation_error",
    "load_geojson",
    "load_site",
    "read_site",
    "read_structured",
    "read_tile",
]

DEFAULT_LEVEL_HEIGHT_M = 3.0


class CameraPreset(BaseModel):
    """A known camera: sensor size, focal length and image size (all from the makers' data sheets)."""

    model_config = ConfigDict(frozen=True)

    sensor_width_mm: float
    sensor_height_mm: float
    focal_length_mm: float
    image_width_px: int
    image_height_px: int


CAMERA_PRESETS: dict[str, CameraPreset] = {
    "dji-phantom-4-pro": CameraPreset(
        sensor_width_mm=13.2,
        sensor_height_mm=8.8,
        focal_length_mm=8.8,
        image_width_px=5472,
        image_height_px=3648,
    ),
    "dji-mavic-3": CameraPreset(
        sensor_width_mm=17.3,
        sensor_height_mm=13.0,
        focal_length_mm=12.3,
        image_width_px=5280,
        image_height_px=3956,
    ),
}


class _Strict(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class LatLon(_Strict):
    """A WGS84 position on the ground."""

    lat: float = Field(ge=-90.0, le=90.0)
    lon: float = Field(ge=-180.0, le=180.0)


class Origin(LatLon):
    """The local frame's origin; ``alt`` is the ground there in metres AMSL."""

    alt: float = Field(default=0.0, ge=-500.0, le=9000.0)


def _fov_deg(size_mm: float, focal_mm: float) -> float:
    return math.degrees(2.0 * math.atan(size_mm / (2.0 * focal_mm)))


class CameraSpec(_Strict):
    """A camera given by preset name, by fields of view, or by sensor + focal length + image size."""

    preset: str | None = None
    name: str | None = None
    hfov_deg: float | None = Field(default=None, gt=1.0, lt=179.0)
    vfov_deg: float | None = Field(default=None, gt=1.0, lt=179.0)
    sensor_width_mm: float | None = Field(default=None, gt=0.0)
    sensor_height_mm: float | None = Field(default=None, gt=0.0)
    focal_length_mm: float | None = Field(default=None, gt=0.0)
    image_width_px: int | None = Field(default=None, gt=0)
    image_height_px: int | None = Field(default=None, gt=0)

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, value: str | None) -> str | None:
        if value is not None and value.lower() not in CAMERA_PRESETS:
            raise ValueError(
                f"unknown camera preset {value!r}; valid presets: {', '.join(sorted(CAMERA_PRESETS))}"
            )
        return None if value is None else value.lower()

    @model_validator(mode="after")
    def _complete(self) -> CameraSpec:
        if self.preset is not None:
            return self
        has_fov = self.hfov_deg is not None and self.vfov_deg is not None
        has_sensor = None not in (self.sensor_width_mm, self.sensor_height_mm, self.focal_length_mm)
        if not (has_fov or has_sensor):
            raise ValueError(
                "give a preset, or hfov_deg and vfov_deg, or sensor_width_mm, sensor_height_mm and focal_length_mm"
            )
        return self

    def to_camera(self) -> Camera:
        """The model's Camera with fields of view computed from the sensor when needed."""
        fields: dict[str, Any] = self.model_dump(exclude={"preset", "name"}, exclude_none=True)
        if self.preset is not None:
            fields = {**CAMERA_PRESETS[self.preset].model_dump(), **fields}
        if "hfov_deg" not in fields:
            fields["hfov_deg"] = _fov_deg(fields["sensor_width_mm"], fields["focal_length_mm"])
        if "vfov_deg" not in fields:
            fields["vfov_deg"] = _fov_deg(fields["sensor_height_mm"], fields["focal_length_mm"])
        return Camera(name=self.name or self.preset or "custom", **fields)


class TargetFilter(_Strict):
    """Which buildings of a many-building file are targets: by property values, or inside a polygon.

    ``property`` defaults to the building id property; a building is a target when any of its
    features has one of the values ``in`` (compared as text), or when its footprint's centroid
    lies inside ``polygon`` (a ring of ``[lon, lat]`` positions).
    """

    model_config = ConfigDict(frozen=True, extra="forbid", populate_by_name=True)

    property: str | None = None
    in_: Annotated[list[str | int], Field(min_length=1)] | None = Field(default=None, alias="in")
    polygon: (
        Annotated[list[Annotated[list[float], Field(min_length=2, max_length=2)]], Field(min_length=4)] | None
    ) = None

    @model_validator(mode="after")
    def _one_filter(self) -> TargetFilter:
        if (self.in_ is None) == (self.polygon is None):
            raise ValueError("give exactly one of 'in' (a list of values) or 'polygon' (a [lon, lat] ring)")
        if self.polygon is not None:
            _check_ring(self.polygon, "polygon")
        return self


class SiteFile(_Strict):
    """The site file's fields (paths as written; resolve them with :meth:`path_of`)."""

    name: str | None = Field(default=None, description="survey name; default the site file's stem")
    origin: Origin | None = Field(default=None, description="default: the footprint centroid, alt 0")
    building: str | None = Field(default=None, description="GeoJSON of the target building (levels, parts)")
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
        return self

    def path_of(self, relative: str) -> Path:
        """A path from the site file, resolved against the site file's folder."""
        path = Path(relative).expanduser()
        return path if path.is_absolute() else Path(self.source_path).parent / path


# ---------------------------------------------------------------- GeoJSON (RFC 7946)

Position = Annotated[list[float], Field(min_length=2, max_length=3)]


def _check_position(pos: list[float]) -> None:
    if not all(math.isfinite(v) for v in pos):
        raise ValueError("coordinates must be finite numbers")
    lon, lat = pos[0], pos[1]
    if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
        raise ValueError(f"position [{lon}, {lat}] is not [longitude, latitude] in degrees (RFC 7946)")


def _check_ring(ring: list[list[float]], where: str) -> None:
    for pos in ring:
        _check_position(pos)
    if len(ring) < 4:
        raise ValueError(f"{where}: a linear ring needs at least 4 positions, got {len(ring)}")
    if ring[0][:2] != ring[-1][:2]:
        raise ValueError(f"{where}: ring is not closed (first position {ring[0]} != last {ring[-1]})")


class _Geo(BaseModel):
    model_config = ConfigDict(frozen=True, extra="allow")


class PointGeometry(_Geo):
    """A GeoJSON Point (obstacles with a ``radius`` property)."""

    type: Literal["Point"]
    coordinates: Position

    @field_validator("coordinates")
    @classmethod
    def _valid(cls, pos: list[float]) -> list[float]:
        _check_position(pos)
        return pos


class LineStringGeometry(_Geo):
    """A GeoJSON LineString (written for paths; not accepted as a building or obstacle)."""

    type: Literal["LineString"]
    coordinates: Annotated[list[Position], Field(min_length=2)]

    @field_validator("coordinates")
    @classmethod
    def _valid(cls, line: list[list[float]]) -> list[list[float]]:
        for pos in line:
            _check_position(pos)
        return line


class PolygonGeometry(_Geo):
    """A GeoJSON Polygon: exterior ring then holes, each closed with >= 4 positions."""

    type: Literal["Polygon"]
    coordinates: Annotated[list[list[Position]], Field(min_length=1)]

    @field_validator("coordinates")
    @classmethod
    def _valid(cls, rings: list[list[list[float]]]) -> list[list[list[float]]]:
        for index, ring in enumerate(rings):
            _check_ring(ring, f"ring {index}")
        return rings


class MultiPolygonGeometry(_Geo):
    """A GeoJSON MultiPolygon."""

    type: Literal["MultiPolygon"]
    coordinates: Annotated[list[Annotated[list[list[Position]], Field(min_length=1)]], Field(min_length=1)]

    @field_validator("coordinates")
    @classmethod
    def _valid(cls, polygons: list[list[list[list[float]]]]) -> list[list[list[list[float]]]]:
        for p, rings in enumerate(polygons):
            for r, ring in enumerate(rings):
                _check_ring(ring, f"polygon {p} ring {r}")
        return polygons


Geometry = Annotated[
    PointGeometry | LineStringGeometry | PolygonGeometry | MultiPolygonGeometry, Field(discriminator="type")
]


class Feature(_Geo):
    """A GeoJSON Feature."""

    type: Literal["Feature"]
    geometry: Geometry | None
    properties: dict[str, Any] | None = None
    id: str | int | None = None


class FeatureCollection(_Geo):
    """A GeoJSON FeatureCollection."""

    type: Literal["FeatureCollection"]
    features: list[Feature]


class GeoJSONFile(BaseModel):
    """Any accepted top level: a FeatureCollection, a single Feature, or a bare geometry."""

    root: FeatureCollection | Feature | Geometry = Field(discriminator="type")


# ---------------------------------------------------------------- reading and error mapping


def _loc_text(loc: tuple[int | str, ...]) -> str:
    text = ""
    for part in loc:
        if isinstance(part, int):
            text += f"[{part}]"
        elif part in ("root",) and not text:
            continue
        elif part in ("Point", "LineString", "Polygon", "MultiPolygon", "Feature", "FeatureCollection"):
            continue  # discriminator tags pydantic puts into the path
        else:
            text += ("." if text else "") + str(part)
    return text


def format_validation_error(exc: ValidationError) -> tuple[str, str]:
    """(field path, message) of the first error, with a count of the others: one line for the CLI."""
    errors = exc.errors(include_url=False)
    first = errors[0]
    field = _loc_text(tuple(first["loc"]))
    message = str(first["msg"]).removeprefix("Value error, ")
    if first["type"] == "extra_forbidden":
        message = "unknown field"
    elif first["type"] == "union_tag_invalid":
        message = (
            f"type {first.get('input', {}).get('type')!r} is not supported here"
            if isinstance(first.get("input"), dict)
            else message
        )
    if len(errors) > 1:
        message += f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})"
    return field, message


def read_structured(path: Path, *, error: type[SiteError] = SiteError) -> Any:
    """Parse a YAML or JSON file, mapping I/O and syntax errors (with line numbers) to ``error``."""
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise error("file not found", source=source) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"cannot read: {exc}", source=source) from exc
    if not text.strip():
        raise error("file is empty", source=source)
    if path.suffix.lower() in (".json", ".geojson"):
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise error(
                f"invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}", source=source
            ) from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1} column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise error(f"invalid YAML{where}: {problem}", source=source) from exc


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


def load_geojson(path: Path) -> list[Feature]:
    """The features of a GeoJSON file (a bare geometry becomes one feature without properties)."""
    data = read_structured(path)
    if not isinstance(data, dict):
        raise SiteError("GeoJSON must be an object with a 'type'", source=str(path))
    crs = data.get("crs")
    if crs is not None:
        name = str((crs.get("properties") or {}).get("name", crs)) if isinstance(crs, dict) else str(crs)
        if not name.upper().endswith(("CRS84", "4326")):
            raise SiteError(
                f"declares {name}; GeoJSON must be WGS84 longitude/latitude (RFC 7946): reproject it",
                source=str(path),
                field="crs",
            )
    try:
        root = GeoJSONFile.model_validate({"root": data}).root
    except ValidationError as exc:
        field, message = format_validation_error(exc)
        raise SiteError(message, source=str(path), field=field or None) from exc
    if isinstance(root, FeatureCollection):
        return list(root.features)
    if isinstance(root, Feature):
        return [root]
    return [Feature(type="Feature", geometry=root, properties={})]


_NUMBER = re.compile(r"^\s*(-?\d+(?:\.\d*)?|-?\.\d+)\s*(m|metres|meters)?\s*$", re.IGNORECASE)


def _number(value: Any, source: str, field: str) -> float:
    """A property value as metres: numbers, or OSM-style strings such as ``"12"`` or ``"12.5 m"``."""
    if isinstance(value, bool):
        raise SiteError(f"must be a number of metres, got {value!r}", source=source, field=field)
    if isinstance(value, int | float):
        number = float(value)
    elif isinstance(value, str) and (match := _NUMBER.match(value)):
        number = float(match.group(1))
    else:
        raise SiteError(f"must be a number of metres, got {value!r}", source=source, field=field)
    if not math.isfinite(number):
        raise SiteError("must be a finite number", source=source, field=field)
    return number


def feature_heights(
    properties: dict[str, Any] | None,
    *,
    source: str,
    where: str,
    level_height_m: float = DEFAULT_LEVEL_HEIGHT_M,
    default_min_height_m: float = 0.0,
) -> tuple[float, float]:
    """(min_height, height) in metres above ground from a feature's properties, validated.

    ``height`` wins over ``building:levels`` x ``level_height_m``; ``min_height`` over
    ``building:min_level`` x ``level_height_m``. Missing or negative heights and
    ``min_height >= height`` are errors naming the property.
    """
    props = properties or {}
    field = f"{where}.properties"
    if "height" in props and props["height"] is not None:
        height = _number(props["height"], source, f"{field}.height")
    elif props.get("building:levels") is not None:
        height = _number(props["building:levels"], source, f"{field}.building:levels") * level_height_m
    else:
        raise SiteError(
            "missing height (give 'height' in metres or 'building:levels')",
            source=source,
            field=f"{field}.height",
        )
    if height <= 0.0:
        raise SiteError(f"height must be > 0 m, got {height:g}", source=source, field=f"{field}.height")
    if props.get("min_height") is not None:
        min_height = _number(props["min_height"], source, f"{field}.min_height")
    elif props.get("building:min_level") is not None:
        min_height = (
            _number(props["building:min_level"], source, f"{field}.building:min_level") * level_height_m
        )
    else:
        min_height = default_min_height_m
    if min_height < 0.0:
        raise SiteError(
            f"min_height must be >= 0 m, got {min_height:g}", source=source, field=f"{field}.min_height"
        )
    if min_height >= height:
        raise SiteError(
            f"min_height {min_height:g} m must be below height {height:g} m",
            source=source,
            field=f"{field}.min_height",
        )
    return min_height, height


# ---------------------------------------------------------------- the referenced files, in the local frame

MAX_ORIGIN_DISTANCE_M = 2000.0  # an origin or take-off farther than this from the building is a mistake
OBSTACLE_QUAD_SEGMENTS = 8  # a point obstacle becomes a 32-gon of its radius
MIN_AREA_M2 = 0.01
_LOCATION = re.compile(r"^(?P<what>[^\[]+)\[(?P<x>-?[\d.eE+-]+) (?P<y>-?[\d.eE+-]+)\]$")


def _label(feature: Feature, index: int) -> str:
    props = feature.properties or {}
    for key in ("name", "label", "building:part", "natural", "building"):
        value = props.get(key)
        if isinstance(value, str) and value and value not in ("yes",):
            return value
    return str(feature.id) if feature.id is not None else f"feature {index}"


def _polygons_lonlat(
    feature: Feature, source: str, where: str, what: str
) -> shapely.Polygon | shapely.MultiPolygon:
    """A feature's Polygon/MultiPolygon as shapely geometry in lon/lat, checked to be simple."""
    geometry = feature.geometry
    if geometry is None:
        raise SiteError(f"{what} feature has no geometry", source=source, field=f"{where}.geometry")
    if isinstance(geometry, PolygonGeometry):
        shape: shapely.Polygon | shapely.MultiPolygon = _polygon(geometry.coordinates)
    elif isinstance(geometry, MultiPolygonGeometry):
        shape = shapely.MultiPolygon([_polygon(rings) for rings in geometry.coordinates])
    else:
        raise SiteError(
            f"a {what} must be a Polygon or MultiPolygon, not a {geometry.type}",
            source=source,
            field=f"{where}.geometry",
        )
    reason = shapely.is_valid_reason(shape)
    if reason != "Valid Geometry":
        match = _LOCATION.match(reason)
        text = (
            reason
            if match is None
            else (f"{match['what'].lower()} at lon {float(match['x']):.7f}, lat {float(match['y']):.7f}")
        )
        raise SiteError(f"polygon is not simple: {text}", source=source, field=f"{where}.geometry")
    return shape


def _polygon(rings: list[list[list[float]]]) -> shapely.Polygon:
    return shapely.Polygon([p[:2] for p in rings[0]], [[p[:2] for p in ring] for ring in rings[1:]])


def _to_local(shape: shapely.Geometry, frame: LocalFrame) -> shapely.Geometry:
    """Transform lon/lat geometry into the local frame (vectorised over all coordinates)."""

    def transform(coords: np.ndarray) -> np.ndarray:
        x, y = frame.to_local(coords[:, 1], coords[:, 0])
        return np.column_stack([x, y])

    return shapely.transform(shape, transform)


def _features(site: SiteFile, relative: str, field_name: str) -> tuple[str, list[Feature]]:
    path = site.path_of(relative)
    if not path.is_file():
        raise SiteError(f"file not found: {path}", source=site.source_path, field=field_name)
    return str(path), load_geojson(path)


def _origin(
    site: SiteFile, footprint_lonlat: shapely.Geometry | None, mesh_centre_lonlat: tuple[float, float] | None
) -> tuple[LocalFrame, list[str]]:
    if site.origin is not None:
        return LocalFrame(site.origin.lat, site.origin.lon, site.origin.alt), []
    if footprint_lonlat is not None:
        centre = footprint_lonlat.centroid
        lon, lat = float(centre.x), float(centre.y)
    elif mesh_centre_lonlat is not None:
        lon, lat = mesh_centre_lonlat
    else:
        raise SiteError(
            "required when building_mesh has no mesh_crs (the mesh is then in the local frame)",
            source=site.source_path,
            field="origin",
        )
    return LocalFrame(lat, lon, 0.0), [
        f"origin defaulted to the footprint centre {lat:.7f}, {lon:.7f}, alt 0 m"
    ]


def _load_levels(site: SiteFile) -> tuple[str, list[tuple[shapely.Geometry, float, float, str]]]:
    assert site.building is not None
    source, features = _features(site, site.building, "building")
    if not features:
        raise SiteError(
            "no features: the building needs at least one Polygon", source=source, field="features"
        )
    return source, _feature_parts(site, features, range(len(features)), source)


def _feature_parts(
    site: SiteFile, features: list[Feature], indices: range | list[int], source: str
) -> list[tuple[shapely.Geometry, float, float, str]]:
    """The solids (lon/lat shape, min height, height, label) of the building made of ``features[indices]``."""
    parts = []
    chosen = [features[i] for i in indices]
    for index in indices:
        feature = features[index]
        where = f"features[{index}]"
        shape = _polygons_lonlat(feature, source, where, "building")
        props = feature.properties or {}
        is_outline = "building" in props and "building:part" not in props
        if is_outline and props.get("height") is None and props.get("building:levels") is None:
            parts.append((shape, -1.0, -1.0, f"{index}"))  # decided below: dropped if parts describe it
            continue
        low, high = feature_heights(props, source=source, where=where, level_height_m=site.level_height_m)
        parts.append((shape, low, high, _label(feature, index)))
    return _drop_outlines(parts, chosen, source)


def _drop_outlines(
    parts: list[tuple[shapely.Geometry, float, float, str]], features: list[Feature], source: str
) -> list[tuple[shapely.Geometry, float, float, str]]:
    """OSM's Simple 3D Buildings rule: where ``building:part`` features exist, the outline is not a solid.

    An outline (``building`` without ``building:part``) that the parts cover is dropped, so its
    single height does not hide the parts' set-backs; an outline the parts do not cover stays
    (and must then have a height). Features with neither tag are always kept.
    """
    props = [f.properties or {} for f in features]
    is_part = ["building:part" in p for p in props]
    is_outline = ["building" in p and "building:part" not in p for p in props]
    covered = (
        shapely.union_all([part[0] for part, flag in zip(parts, is_part, strict=True) if flag])
        if any(is_part)
        else None
    )
    kept = []
    for index, (shape, low, high, label) in enumerate(parts):
        if is_outline[index] and covered is not None and shape.difference(covered).area <= 0.05 * shape.area:
            continue
        if low < 0:  # an outline without height that no parts describe: the usual error
            feature_heights(None, source=source, where=f"features[{label}]")  # label: its file index
        kept.append((shape, low, high, label))
    return kept


def _read_mesh(site: SiteFile, relative: str, field_name: str) -> trimesh.Trimesh:
    path = site.path_of(relative)
    if not path.is_file():
        raise SiteError(f"file not found: {path}", source=site.source_path, field=field_name)
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # trimesh raises many kinds for a bad file: one boundary, one error
        raise SiteError(
            f"cannot read mesh: {type(exc).__name__}: {exc}".splitlines()[0],
            source=str(path),
            field=field_name,
        ) from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise SiteError(
            "mesh is empty (no faces: a point cloud is not a mesh)", source=str(path), field=field_name
        )
    if not np.isfinite(mesh.vertices).all():
        raise SiteError("mesh has non-finite vertex coordinates", source=str(path), field=field_name)
    return mesh


def _mesh_centre_lonlat(site: SiteFile, mesh: trimesh.Trimesh) -> tuple[float, float] | None:
    """The mesh's centre in lon/lat when it is georeferenced (mesh_crs), for a default origin."""
    if site.mesh_crs is None:
        return None
    centre = mesh.bounds.mean(axis=0) + np.asarray(site.mesh_offset)
    try:
        to_wgs84 = Transformer.from_crs(site.mesh_crs, "EPSG:4326", always_xy=True)
        lon, lat = to_wgs84.transform(centre[0], centre[1])
    except (CRSError, ProjError) as exc:
        raise SiteError(f"unknown or unusable CRS: {exc}", source=site.source_path, field="mesh_crs") from exc
    return float(lon), float(lat)


def _to_local_mesh(
    site: SiteFile, mesh: trimesh.Trimesh, frame: LocalFrame, field_name: str
) -> trimesh.Trimesh:
    """Vertices + mesh_offset; with mesh_crs, x/y reprojected and z made relative to the origin's ground."""
    vertices = np.asarray(mesh.vertices, float) + np.asarray(site.mesh_offset, float)
    if site.mesh_crs is not None:
        # Through WGS84 explicitly: the local frame's CRS names only the WGS84 ellipsoid, so a
        # direct transformer would skip the datum shift of a non-WGS84 CRS (RD New: about 100 m).
        try:
            to_wgs84 = Transformer.from_crs(site.mesh_crs, "EPSG:4326", always_xy=True)
            lon, lat = to_wgs84.transform(vertices[:, 0], vertices[:, 1])
        except (CRSError, ProjError) as exc:
            raise SiteError(
                f"unknown or unusable CRS: {exc}", source=site.source_path, field="mesh_crs"
            ) from exc
        x, y = frame.to_local(lat, lon)
        vertices = np.column_stack([x, y, vertices[:, 2] - frame.altitude_amsl_m])
    if not np.isfinite(vertices).all():
        raise SiteError(
            "mesh vertices do not transform to finite local coordinates",
            source=site.source_path,
            field="mesh_crs",
        )
    centre = vertices[:, :2].mean(axis=0)
    if float(np.hypot(*centre)) > MAX_ORIGIN_DISTANCE_M:
        raise SiteError(
            f"mesh centre is {np.hypot(*centre) / 1000:.1f} km from the origin (wrong mesh_crs or "
            "mesh_offset?)",
            source=site.source_path,
            field=field_name,
        )
    return trimesh.Trimesh(vertices=vertices, faces=np.asarray(mesh.faces), process=False)


def _load_obstacles(site: SiteFile, frame: LocalFrame) -> list[SitePart]:
    if site.obstacles is None:
        return []
    source, features = _features(site, site.obstacles, "obstacles")
    out: list[SitePart] = []
    for index, feature in enumerate(features):
        where = f"features[{index}]"
        props = feature.properties or {}
        if isinstance(feature.geometry, PointGeometry):
            radius = props.get("radius")
            if isinstance(radius, bool) or not isinstance(radius, int | float) or not radius > 0:
                raise SiteError(
                    f"a Point obstacle needs a radius > 0 m, got {radius!r}",
                    source=source,
                    field=f"{where}.properties.radius",
                )
            lon, lat = feature.geometry.coordinates[:2]
            x, y = frame.to_local(lat, lon)
            footprint = shapely.Point(float(x), float(y)).buffer(
                float(radius), quad_segs=OBSTACLE_QUAD_SEGMENTS
            )
        else:
            footprint = _to_local(_polygons_lonlat(feature, source, where, "obstacle"), frame)
        low, high = feature_heights(props, source=source, where=where, level_height_m=site.level_height_m)
        out.append(SitePart(footprint, low, high, _label(feature, index)))
    return out


def _local_point(site: SiteFile, point: LatLon, frame: LocalFrame, field_name: str) -> tuple[float, float]:
    x, y = frame.to_local(point.lat, point.lon)
    xy = (float(x), float(y))
    if np.hypot(*xy) > MAX_ORIGIN_DISTANCE_M:
        raise SiteError(
            f"is {np.hypot(*xy) / 1000:.1f} km from the origin (swapped lat/lon?)",
            source=site.source_path,
            field=field_name,
        )
    return xy


@dataclass(frozen=True)
class DemGrid:
    """The DEM resampled to the local frame: ground z (relative to the origin) on cell centres, NaN = none."""

    x0: float
    y0: float
    res: float
    z: np.ndarray  # (ny, nx), row = y index


DEM_MAX_EXTENT_M = 400.0  # the DEM is read this far round the origin at most
DEM_MIN_RES_M = 0.5


def _read_dem(site: SiteFile, frame: LocalFrame) -> DemGrid:
    """Read ``site.dem`` with rasterio and resample it (bilinear) onto a local grid about the origin."""
    import rasterio  # a site without a DEM never pays for the import
    from rasterio.errors import RasterioError

    assert site.dem is not None
    path = site.path_of(site.dem)
    try:
        with warnings.catch_warnings():  # a file without georeference is refused below, in one line
            warnings.simplefilter("ignore")
            with rasterio.open(path) as src:
                band = src.read(1, masked=True).astype(float).filled(np.nan)
                transform, crs = src.transform, src.crs
    except (RasterioError, OSError) as exc:
        raise SiteError(f"cannot read the DEM: {exc}".splitlines()[0], source=str(path), field="dem") from exc
    if crs is None:
        raise SiteError("the DEM GeoTIFF has no CRS", source=str(path), field="dem")
    if not np.isfinite(band).any():
        raise SiteError("the DEM holds no valid height", source=str(path), field="dem")
    res = max(DEM_MIN_RES_M, min(abs(transform.a), abs(transform.e)))
    axis = np.arange(-DEM_MAX_EXTENT_M, DEM_MAX_EXTENT_M + res, res)
    xx, yy = np.meshgrid(axis, axis)
    lat, lon = frame.to_wgs84(xx.ravel(), yy.ravel())
    try:
        to_dem = Transformer.from_crs("EPSG:4326", crs.to_wkt(), always_xy=True)
        ex, ey = to_dem.transform(lon, lat)
    except Exception as exc:  # pyproj raises several kinds for an unusable CRS: one boundary
        raise SiteError(f"unusable CRS: {exc}".splitlines()[0], source=str(path), field="dem") from exc
    inverse = ~transform
    cols, rows = inverse @ (np.asarray(ex), np.asarray(ey))
    from scipy import ndimage

    filled = np.where(np.isfinite(band), band, np.nanmean(band))
    z = ndimage.map_coordinates(
        filled, [np.asarray(rows) - 0.5, np.asarray(cols) - 0.5], order=1, mode="nearest"
    )
    h, w = band.shape
    nearest = (
        np.clip(np.round(np.asarray(rows) - 0.5).astype(int), 0, h - 1),
        np.clip(np.round(np.asarray(cols) - 0.5).astype(int), 0, w - 1),
    )
    outside = (
        (np.asarray(cols) < 0) | (np.asarray(rows) < 0) | (np.asarray(cols) > w) | (np.asarray(rows) > h)
    )
    z = np.where(outside | ~np.isfinite(band[nearest]), np.nan, z - frame.altitude_amsl_m)
    grid = z.reshape(xx.shape)
    if not np.isfinite(grid).any():
        raise SiteError("the DEM does not cover the site", source=str(path), field="dem")
    return DemGrid(float(axis[0]), float(axis[0]), float(res), grid)


@dataclass(frozen=True)
class SitePart:
    """A level, building part or obstacle: a local footprint extruded from ``min_height_m`` to ``height_m``."""

    footprint: shapely.Polygon | shapely.MultiPolygon
    min_height_m: float
    height_m: float
    label: str = ""


@dataclass(frozen=True)
class SiteGeometry:
    """A validated site with every referenced file read and converted to the local ENU frame."""

    site: SiteFile
    frame: LocalFrame
    building: tuple[SitePart, ...]  # empty when only building_mesh is given
    building_mesh: trimesh.Trimesh | None
    site_mesh: trimesh.Trimesh | None
    obstacles: tuple[SitePart, ...]
    takeoff_xy: tuple[float, float] | None
    notes: tuple[str, ...] = ()
    dem: DemGrid | None = None

    @property
    def name(self) -> str:
        """The site's name, else the file's stem, else (for ``site.yaml``) its folder's name."""
        if self.site.name:
            return self.site.name
        path = Path(self.site.source_path)
        return path.resolve().parent.name if path.stem == "site" else path.stem


def _local_parts(
    parts: Sequence[tuple[shapely.Geometry, float, float, str]],
    indices: Iterable[int],
    frame: LocalFrame,
    source: str,
) -> tuple[SitePart, ...]:
    """Lon/lat parts (shape, bottom, top, label) in local metres; ``indices`` are their features'
    places in ``source``, named when a polygon has no area there."""
    out = []
    for index, (shape, low, high, label) in zip(indices, parts, strict=False):
        local = _to_local(shape, frame)
        if local.area < MIN_AREA_M2:
            raise SiteError(
                f"polygon has no area ({local.area:.3g} m2)", source=source, field=f"features[{index}].geometry"
            )
        out.append(SitePart(local, low, high, label))
    return tuple(out)


def _check_limits(site: SiteFile, building_top_m: float | None) -> None:
    """Limits no plan can meet, caught before planning: each names the field to change."""
    plan, drone = site.plan, site.drone
    if plan.distance_m <= plan.min_clearance_m + plan.gps_error_m:
        raise SiteError(
            f"{plan.distance_m:g} m leaves no room: photos must be farther from the wall than min_clearance_m + "
            f"gps_error_m = {plan.min_clearance_m + plan.gps_error_m:g} m",
            source=site.source_path,
            field="plan.distance_m",
        )
    if building_top_m is None:
        return
    if building_top_m >= drone.max_altitude_m:
        raise SiteError(
            f"{drone.max_altitude_m:g} m is below the building's top ({building_top_m:.1f} m): its upper "
            "walls cannot be photographed",
            source=site.source_path,
            field="drone.max_altitude_m",
        )
    if plan.roof and building_top_m + plan.roof_height_above_m > drone.max_altitude_m:
        raise SiteError(
            f"{drone.max_altitude_m:g} m is below the roof mission's altitude ({building_top_m:.1f} m top + "
            f"plan.roof_height_above_m {plan.roof_height_above_m:g} m); lower roof_height_above_m or set plan.roof: "
            "false",
            source=site.source_path,
            field="drone.max_altitude_m",
        )


def check_building_limits(site: SiteFile, building_top_m: float) -> None:
    """``SiteError`` naming the field when a building this tall cannot be surveyed under the site's limits."""
    _check_limits(site, building_top_m)


def read_site(site_path: str | Path) -> SiteGeometry:
    """Read and validate a site file and everything it references, in local metres about the origin.

    Raises ``SiteError`` (one line: file, field, what is wrong) for any malformed input: rings
    open, too short or self-intersecting (with the place in lon/lat), heights missing, negative
    or inverted, an origin or take-off kilometres from the building, a mesh unreadable or empty,
    an unknown CRS, a take-off inside the building or an obstacle.
    """
    site = load_site(site_path)
    notes: list[str] = []
    parts: list[tuple[shapely.Geometry, float, float, str]] = []
    building_source = ""
    footprint_lonlat = None
    raw_building_mesh = None
    if site.building is not None:
        building_source, parts = _load_levels(site)
        footprint_lonlat = shapely.union_all([shape for shape, *_ in parts])
    else:
        assert site.building_mesh is not None
        raw_building_mesh = _read_mesh(site, site.building_mesh, "building_mesh")
    frame, origin_notes = _origin(
        site,
        footprint_lonlat,
        None if raw_building_mesh is None else _mesh_centre_lonlat(site, raw_building_mesh),
    )
    notes += origin_notes

    levels = list(_local_parts(parts, range(len(parts)), frame, building_source))
    if levels:
        away = shapely.distance(shapely.Point(0.0, 0.0), shapely.union_all([lv.footprint for lv in levels]))
        if away > MAX_ORIGIN_DISTANCE_M:
            raise SiteError(
                f"is {away / 1000:.1f} km from the building footprint; expected within "
                f"{MAX_ORIGIN_DISTANCE_M / 1000:g} km (swapped lat/lon, or the wrong building file?)",
                source=site.source_path,
                field="origin",
            )
    building_mesh = (
        None if raw_building_mesh is None else _to_local_mesh(site, raw_building_mesh, frame, "building_mesh")
    )
    site_mesh = None
    if site.mesh is not None:
        site_mesh = _to_local_mesh(site, _read_mesh(site, site.mesh, "mesh"), frame, "mesh")
    obstacles = _load_obstacles(site, frame)
    dem = _read_dem(site, frame) if site.dem is not None else None
    takeoff_xy = None
    if site.takeoff is not None:
        takeoff_xy = _local_point(site, site.takeoff, frame, "takeoff")
        spot = shapely.Point(takeoff_xy)
        for level in levels:
            if level.footprint.covers(spot):
                raise SiteError(
                    f"is inside the building footprint ({level.label})",
                    source=site.source_path,
                    field="takeoff",
                )
        for obstacle in obstacles:
            if obstacle.footprint.covers(spot):
                raise SiteError(
                    f"is inside obstacle {obstacle.label!r}", source=site.source_path, field="takeoff"
                )
    top = max((p.height_m for p in levels), default=None)
    if top is None and building_mesh is not None:
        top = float(building_mesh.bounds[1][2])
    _check_limits(site, top)
    return SiteGeometry(
        site, frame, tuple(levels), building_mesh, site_mesh, tuple(obstacles), takeoff_xy, tuple(notes), dem
    )


# ---------------------------------------------------------------- many buildings in one file (a district)

DEFAULT_BUILDING_ID_PROPERTY = "building_id"


@dataclass(frozen=True)
class TileBuilding:
    """One building of a many-building file: its id and its parts in the tile's local frame."""

    id: str
    parts: tuple[SitePart, ...]
    feature_indices: tuple[int, ...]  # where its features are in the building file

    @property
    def footprint(self) -> shapely.Geometry:
        """The union of its parts' footprints."""
        return shapely.union_all([p.footprint for p in self.parts])


@dataclass(frozen=True)
class TileGeometry:
    """A site whose building file holds many buildings, read once: every building, the targets, the rest.

    Every building shares one local frame (the site's origin, else the centre of *all* buildings,
    so that filtering the targets never moves it) and every non-target building is an obstacle of
    the others. ``depot_xy`` is the site's ``takeoff``: where the district's surveys start from.
    """

    site: SiteFile
    frame: LocalFrame
    buildings: tuple[TileBuilding, ...]
    target_ids: tuple[str, ...]
    site_mesh: trimesh.Trimesh | None
    obstacles: tuple[SitePart, ...]
    depot_xy: tuple[float, float] | None
    notes: tuple[str, ...] = ()
    dem: DemGrid | None = None
    building_source: str = ""

    def building(self, building_id: str) -> TileBuilding:
        """The building with this id (``SiteError`` naming the file when there is none)."""
        for b in self.buildings:
            if b.id == building_id:
                return b
        raise SiteError(
            f"no building {building_id!r} in {self.building_source}",
            source=self.site.source_path,
            field="targets",
        )


def _building_ids(site: SiteFile, features: list[Feature], source: str) -> list[str] | None:
    """Each feature's building id, or None for a file that is one building (no feature has the property)."""
    prop = site.building_id_property or DEFAULT_BUILDING_ID_PROPERTY
    values = [(f.properties or {}).get(prop) for f in features]
    if all(v is None for v in values):
        if site.building_id_property is not None:
            raise SiteError(
                f"no feature of {source} has the property {prop!r}",
                source=site.source_path,
                field="building_id_property",
            )
        if site.targets is not None:
            raise SiteError(
                f"targets need buildings told apart: no feature of {source} has {prop!r} "
                "(set building_id_property)",
                source=site.source_path,
                field="targets",
            )
        return None
    missing = next(i for i, v in enumerate([*values, None]) if v is None or isinstance(v, dict | list))
    if missing < len(values):
        raise SiteError(
            f"missing or not a plain value (the building id, which other features have): {values[missing]!r}",
            source=source,
            field=f"features[{missing}].properties.{prop}",
        )
    return [str(v) for v in values]


def _select_targets(
    site: SiteFile, features: list[Feature], ids: list[str], groups: dict[str, list[int]], source: str
) -> tuple[str, ...]:
    """The ids of the buildings ``site.targets`` selects (all buildings when it is not given)."""
    targets = site.targets
    if targets is None:
        return tuple(groups)
    if targets.polygon is not None:
        area = shapely.Polygon(targets.polygon)
        if not area.is_valid:
            raise SiteError(
                f"polygon is not simple: {shapely.is_valid_reason(area)}",
                source=site.source_path,
                field="targets.polygon",
            )
        chosen = []
        for building_id, indices in groups.items():
            shape = shapely.union_all(
                [_polygons_lonlat(features[i], source, f"features[{i}]", "building") for i in indices]
            )
            if area.contains(shape.centroid):
                chosen.append(building_id)
        if not chosen:
            raise SiteError(
                f"selects no building of {source} (no footprint centre lies inside it)",
                source=site.source_path,
                field="targets.polygon",
            )
        return tuple(chosen)
    assert targets.in_ is not None
    prop = targets.property or site.building_id_property or DEFAULT_BUILDING_ID_PROPERTY
    wanted = [str(v) for v in targets.in_]
    value_of = [
        None if (f.properties or {}).get(prop) is None else str((f.properties or {})[prop]) for f in features
    ]
    if all(v is None for v in value_of):
        raise SiteError(
            f"no feature of {source} has the property {prop!r}",
            source=site.source_path,
            field="targets.property",
        )
    for k, value in enumerate(wanted):
        if value not in value_of:
            raise SiteError(
                f"{value!r} matches no building of {source} (by {prop!r})",
                source=site.source_path,
                field=f"targets.in[{k}]",
            )
    chosen_set = {ids[i] for i, v in enumerate(value_of) if v in wanted}
    return tuple(b for b in groups if b in chosen_set)


def read_tile(site_path: str | Path) -> TileGeometry | None:
    """Read a site whose building file holds many buildings (a district); None for a one-building site.

    A building file is many buildings when its features carry ``building_id_property`` (default
    ``building_id``): features with the same value are one building's parts. Raises ``SiteError``
    (one line naming the file and field) for a property no feature has, a feature without an id,
    a ``targets`` value matching nothing or a polygon selecting nothing, and everything
    ``read_site`` refuses.
    """
    site = load_site(site_path)
    if site.building is None:
        return None
    source, features = _features(site, site.building, "building")
    ids = _building_ids(site, features, source)
    if ids is None:
        return None
    groups: dict[str, list[int]] = {}
    for index, building_id in enumerate(ids):
        groups.setdefault(building_id, []).append(index)
    target_ids = _select_targets(site, features, ids, groups, source)
    lonlat = {b: _feature_parts(site, features, indices, source) for b, indices in groups.items()}
    frame, notes = _origin(site, shapely.union_all([s for parts in lonlat.values() for s, *_ in parts]), None)
    buildings = []
    for building_id, parts in lonlat.items():
        local = _local_parts(parts, groups[building_id], frame, source)
        buildings.append(TileBuilding(building_id, local, tuple(groups[building_id])))
    site_mesh = None
    if site.mesh is not None:
        site_mesh = _to_local_mesh(site, _read_mesh(site, site.mesh, "mesh"), frame, "mesh")
    obstacles = _load_obstacles(site, frame)
    dem = _read_dem(site, frame) if site.dem is not None else None
    depot = None if site.takeoff is None else _local_point(site, site.takeoff, frame, "takeoff")
    _check_limits(site, None)
    return TileGeometry(
        site,
        frame,
        tuple(buildings),
        target_ids,
        site_mesh,
        tuple(obstacles),
        depot,
        tuple(notes),
        dem,
        source,
    )
