"""Footprints from GeoJSON: the building's levels and parts, and the obstacles, as local prisms.

Heights come from the feature properties ``height`` / ``min_height`` in metres above ground
(OSM conventions), or from ``building:levels`` (and ``building:min_level``) times the site's
``level_height_m``; outlines covered by ``building:part`` features give way to the parts.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from missions.errors import SiteError
from missions.geodesy import LocalFrame
from missions.site.file import DEFAULT_LEVEL_HEIGHT_M, SiteFile
from missions.site.geojson import Feature, PointGeometry, feature_label, load_geojson, polygons_lonlat

__all__ = [
    "MIN_AREA_M2",
    "OBSTACLE_QUAD_SEGMENTS",
    "SitePart",
    "feature_heights",
    "feature_parts",
    "load_levels",
    "load_obstacles",
    "local_parts",
    "read_features",
    "to_local",
]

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


OBSTACLE_QUAD_SEGMENTS = 8  # a point obstacle becomes a 32-gon of its radius
MIN_AREA_M2 = 0.01


def to_local(shape: shapely.Geometry, frame: LocalFrame) -> shapely.Geometry:
    """Transform lon/lat geometry into the local frame (vectorised over all coordinates)."""

    def transform(coords: np.ndarray) -> np.ndarray:
        x, y = frame.to_local(coords[:, 1], coords[:, 0])
        return np.column_stack([x, y])

    return shapely.transform(shape, transform)


def read_features(site: SiteFile, relative: str, field_name: str) -> tuple[str, list[Feature]]:
    path = site.path_of(relative)
    if not path.is_file():
        raise SiteError(f"file not found: {path}", source=site.source_path, field=field_name)
    return str(path), load_geojson(path)


def load_levels(site: SiteFile) -> tuple[str, list[tuple[shapely.Geometry, float, float, str]]]:
    assert site.building is not None
    source, features = read_features(site, site.building, "building")
    if not features:
        raise SiteError(
            "no features: the building needs at least one Polygon", source=source, field="features"
        )
    return source, feature_parts(site, features, range(len(features)), source)


def feature_parts(
    site: SiteFile, features: list[Feature], indices: range | list[int], source: str
) -> list[tuple[shapely.Geometry, float, float, str]]:
    """The solids (lon/lat shape, min height, height, label) of the building made of ``features[indices]``."""
    parts = []
    chosen = [features[i] for i in indices]
    for index in indices:
        feature = features[index]
        where = f"features[{index}]"
        shape = polygons_lonlat(feature, source, where, "building")
        props = feature.properties or {}
        is_outline = "building" in props and "building:part" not in props
        if is_outline and props.get("height") is None and props.get("building:levels") is None:
            parts.append((shape, -1.0, -1.0, f"{index}"))  # decided below: dropped if parts describe it
            continue
        low, high = feature_heights(props, source=source, where=where, level_height_m=site.level_height_m)
        parts.append((shape, low, high, feature_label(feature, index)))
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


def load_obstacles(site: SiteFile, frame: LocalFrame) -> list[SitePart]:
    if site.obstacles is None:
        return []
    source, features = read_features(site, site.obstacles, "obstacles")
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
            footprint = to_local(polygons_lonlat(feature, source, where, "obstacle"), frame)
        low, high = feature_heights(props, source=source, where=where, level_height_m=site.level_height_m)
        out.append(SitePart(footprint, low, high, feature_label(feature, index)))
    return out


@dataclass(frozen=True)
class SitePart:
    """A level, building part or obstacle: a local footprint extruded from ``min_height_m`` to ``height_m``."""

    footprint: shapely.Polygon | shapely.MultiPolygon
    min_height_m: float
    height_m: float
    label: str = ""


def local_parts(
    parts: Sequence[tuple[shapely.Geometry, float, float, str]],
    indices: Iterable[int],
    frame: LocalFrame,
    source: str,
) -> tuple[SitePart, ...]:
    """Lon/lat parts (shape, bottom, top, label) in local metres; ``indices`` are their features'
    places in ``source``, named when a polygon has no area there."""
    out = []
    for index, (shape, low, high, label) in zip(indices, parts, strict=False):
        local = to_local(shape, frame)
        if local.area < MIN_AREA_M2:
            raise SiteError(
                f"polygon has no area ({local.area:.3g} m2)",
                source=source,
                field=f"features[{index}].geometry",
            )
        out.append(SitePart(local, low, high, label))
    return tuple(out)
