"""GeoJSON (RFC 7946: WGS84 longitude, latitude[, height]) parsed with pydantic models.

Parsing with models, not ``json`` alone, is what lets a broken ring be reported with its place
in the file: ``building.geojson: features[2].geometry.coordinates[0]: ring is not closed``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated, Any, Literal

import shapely
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from missions.errors import SiteError
from missions.site.reading import format_validation_error, read_structured

__all__ = [
    "Feature",
    "FeatureCollection",
    "GeoJSONFile",
    "LineStringGeometry",
    "MultiPolygonGeometry",
    "PointGeometry",
    "PolygonGeometry",
    "check_ring",
    "feature_label",
    "load_geojson",
    "polygons_lonlat",
]

Position = Annotated[list[float], Field(min_length=2, max_length=3)]


def _check_position(pos: list[float]) -> None:
    if not all(math.isfinite(v) for v in pos):
        raise ValueError("coordinates must be finite numbers")
    lon, lat = pos[0], pos[1]
    if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
        raise ValueError(f"position [{lon}, {lat}] is not [longitude, latitude] in degrees (RFC 7946)")


def check_ring(ring: list[list[float]], where: str) -> None:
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
            check_ring(ring, f"ring {index}")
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
                check_ring(ring, f"polygon {p} ring {r}")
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


_LOCATION = re.compile(r"^(?P<what>[^\[]+)\[(?P<x>-?[\d.eE+-]+) (?P<y>-?[\d.eE+-]+)\]$")


def feature_label(feature: Feature, index: int) -> str:
    props = feature.properties or {}
    for key in ("name", "label", "building:part", "natural", "building"):
        value = props.get(key)
        if isinstance(value, str) and value and value not in ("yes",):
            return value
    return str(feature.id) if feature.id is not None else f"feature {index}"


def polygons_lonlat(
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
