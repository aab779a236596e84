"""The site: what a user brings (origin, building, meshes, obstacles, camera, drone, plan).

One module per kind of input, each named for what it holds:

* ``file``: the site file's model (YAML/JSON) and ``load_site``;
* ``cameras``: camera presets and specifications;
* ``reading``: YAML/JSON parsing and one-line validation errors;
* ``geojson``: GeoJSON models (RFC 7946) and ``load_geojson``;
* ``footprints``: building levels/parts and obstacles from GeoJSON, as local prisms;
* ``cityjson``: buildings from a CityJSON city model (LoD solids) as target and neighbours;
* ``meshes``: reconnaissance and building meshes; ``dem``: the ground from a GeoTIFF;
* ``geometry``: ``read_site``, a one-building site in the local frame;
* ``district``: ``read_tile``, a building file holding many buildings.

Every problem becomes one ``SiteError`` line naming the file and the field path.
"""

from missions.site.cameras import CAMERA_PRESETS, CameraPreset, CameraSpec
from missions.site.dem import DemGrid
from missions.site.district import TileBuilding, TileGeometry, read_tile
from missions.site.file import DEFAULT_LEVEL_HEIGHT_M, LatLon, Origin, SiteFile, TargetFilter, load_site
from missions.site.footprints import SitePart, feature_heights
from missions.site.geojson import (
    Feature,
    FeatureCollection,
    GeoJSONFile,
    LineStringGeometry,
    MultiPolygonGeometry,
    PointGeometry,
    PolygonGeometry,
    load_geojson,
)
from missions.site.geometry import SiteGeometry, check_building_limits, read_site
from missions.site.reading import format_validation_error, read_structured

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
