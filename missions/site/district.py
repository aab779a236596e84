"""Many buildings in one building file (a district tile): ``read_tile`` groups features into buildings.

A GeoJSON file's features are grouped by their building id property; a CityJSON file without
``building_id`` is a tile of its ``Building`` CityObjects (``missions.site.cityjson``), each a
prism of its footprint up to its highest point, every building's LoD mesh joined into the site
mesh so that its neighbours keep their real shape as obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
import trimesh

from missions.errors import SiteError
from missions.geodesy import LocalFrame
from missions.site.cityjson import CityModel, building_prism, is_cityjson, load_cityjson
from missions.site.dem import DemGrid, read_dem
from missions.site.file import SiteFile, load_site
from missions.site.footprints import SitePart, feature_parts, load_obstacles, local_parts, read_features
from missions.site.geojson import Feature, polygons_lonlat
from missions.site.geometry import check_limits, joined_meshes, local_point, site_frame
from missions.site.meshes import read_mesh, to_local_mesh

__all__ = ["DEFAULT_BUILDING_ID_PROPERTY", "TileBuilding", "TileGeometry", "read_tile"]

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


def _target_polygon(site: SiteFile) -> shapely.Polygon:
    """``targets.polygon`` as a shapely polygon (lon/lat), refused in one line when it is not simple."""
    assert site.targets is not None and site.targets.polygon is not None
    area = shapely.Polygon(site.targets.polygon)
    if not area.is_valid:
        raise SiteError(
            f"polygon is not simple: {shapely.is_valid_reason(area)}",
            source=site.source_path,
            field="targets.polygon",
        )
    return area


def _chosen_in_polygon(site: SiteFile, chosen: list[str], source: str) -> tuple[str, ...]:
    """The buildings a polygon selected; one that selects none is refused (GeoJSON and CityJSON tiles)."""
    if not chosen:
        raise SiteError(
            f"selects no building of {source} (no footprint centre lies inside it)",
            source=site.source_path,
            field="targets.polygon",
        )
    return tuple(chosen)


def _select_targets(
    site: SiteFile, features: list[Feature], ids: list[str], groups: dict[str, list[int]], source: str
) -> tuple[str, ...]:
    """The ids of the buildings ``site.targets`` selects (all buildings when it is not given)."""
    targets = site.targets
    if targets is None or targets.radius_m is not None:
        return tuple(groups)  # a radius is measured in the local frame (``_within_radius``)
    if targets.polygon is not None:
        area = _target_polygon(site)
        chosen = []
        for building_id, indices in groups.items():
            shape = shapely.union_all(
                [polygons_lonlat(features[i], source, f"features[{i}]", "building") for i in indices]
            )
            if area.contains(shape.centroid):
                chosen.append(building_id)
        return _chosen_in_polygon(site, chosen, source)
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
    ``building_id``): features with the same value are one building's parts; a CityJSON file of
    several buildings is many when the site names no ``building_id``. Raises ``SiteError`` (one
    line naming the file and field) for a property no feature has, a feature without an id, a
    ``targets`` value matching nothing, a polygon or radius selecting nothing (a radius without
    ``origin``), and everything ``read_site`` refuses.
    """
    site = load_site(site_path)
    if site.building is None:
        return None
    if is_cityjson(site.path_of(site.building)):
        return _read_city_tile(site)
    source, features = read_features(site, site.building, "building")
    ids = _building_ids(site, features, source)
    if ids is None:
        return None
    groups: dict[str, list[int]] = {}
    for index, building_id in enumerate(ids):
        groups.setdefault(building_id, []).append(index)
    target_ids = _select_targets(site, features, ids, groups, source)
    lonlat = {b: feature_parts(site, features, indices, source) for b, indices in groups.items()}
    frame, notes = site_frame(
        site, shapely.union_all([s for parts in lonlat.values() for s, *_ in parts]), None
    )
    buildings = []
    for building_id, parts in lonlat.items():
        local = local_parts(parts, groups[building_id], frame, source)
        buildings.append(TileBuilding(building_id, local, tuple(groups[building_id])))
    target_ids = _within_radius(site, buildings, target_ids, source)
    return _tile(site, frame, buildings, target_ids, [], notes, source)


def _within_radius(
    site: SiteFile, buildings: list[TileBuilding], candidates: tuple[str, ...], source: str
) -> tuple[str, ...]:
    """With ``targets.radius_m``: the buildings whose footprint centre lies that close to the origin."""
    if site.targets is None or site.targets.radius_m is None:
        return candidates
    radius = site.targets.radius_m
    if site.origin is None:
        raise SiteError(
            "targets.radius_m is measured from the origin: give origin {lat, lon, alt}",
            source=site.source_path,
            field="origin",
        )
    chosen = tuple(
        b.id
        for b in buildings
        if b.id in candidates and float(np.hypot(b.footprint.centroid.x, b.footprint.centroid.y)) <= radius
    )
    if not chosen:
        raise SiteError(
            f"selects no building of {source} (no footprint centre lies within {radius:g} m of the origin)",
            source=site.source_path,
            field="targets.radius_m",
        )
    return chosen


def _city_targets(
    site: SiteFile, model: CityModel, frame: LocalFrame, buildings: list[TileBuilding]
) -> tuple[str, ...]:
    """The CityObject ids ``targets`` selects among a CityJSON tile's buildings (all without it)."""
    targets, source = site.targets, model.source
    ids = tuple(b.id for b in buildings)
    named = "building_id_property" if site.building_id_property is not None else None
    if targets is not None and targets.property is not None:
        named = "targets.property"
    if named is not None:
        raise SiteError(
            "a CityJSON tile's buildings are told apart by their CityObject id: drop it",
            source=site.source_path,
            field=named,
        )
    if targets is None or targets.radius_m is not None:
        return _within_radius(site, buildings, ids, source)
    if targets.in_ is not None:
        for k, value in enumerate(targets.in_):
            if str(value) not in ids:
                raise SiteError(
                    f"{value!r} matches no building of {source} (by CityObject id)",
                    source=site.source_path,
                    field=f"targets.in[{k}]",
                )
        wanted = {str(v) for v in targets.in_}
        return tuple(i for i in ids if i in wanted)
    assert targets.polygon is not None
    area = _target_polygon(site)
    chosen = []
    for b in buildings:
        centre = b.footprint.centroid
        lat, lon = frame.to_wgs84(centre.x, centre.y)
        if area.contains(shapely.Point(float(lon), float(lat))):
            chosen.append(b.id)
    return _chosen_in_polygon(site, chosen, source)


def _tile(
    site: SiteFile,
    frame: LocalFrame,
    buildings: list[TileBuilding],
    target_ids: tuple[str, ...],
    meshes: list[trimesh.Trimesh],
    notes: list[str],
    source: str,
) -> TileGeometry:
    """The tile of these buildings with the site's own mesh (joined to ``meshes``), obstacles, DEM, depot."""
    if site.mesh is not None:
        meshes = [to_local_mesh(site, read_mesh(site, site.mesh, "mesh"), frame, "mesh"), *meshes]
    obstacles = load_obstacles(site, frame)
    dem = read_dem(site, frame) if site.dem is not None else None
    depot = None if site.takeoff is None else local_point(site, site.takeoff, frame, "takeoff")
    check_limits(site, None)
    return TileGeometry(
        site,
        frame,
        tuple(buildings),
        target_ids,
        joined_meshes(meshes),
        tuple(obstacles),
        depot,
        tuple(notes),
        dem,
        source,
    )


def _city_frame(site: SiteFile, model: CityModel) -> tuple[LocalFrame, list[str]]:
    """The site's origin, else the centre of all the model's buildings on the lowest of them (as for one)."""
    if site.origin is not None:
        return LocalFrame(site.origin.lat, site.origin.lon, site.origin.alt), []
    lon, lat = model.lonlat(np.vstack([b.vertices for b in model.buildings]))
    centre = shapely.MultiPoint(np.column_stack([lon, lat])).convex_hull.centroid
    ground = min(b.lowest_m for b in model.buildings)
    return LocalFrame(float(centre.y), float(centre.x), ground), [
        f"origin defaulted to the centre of the {len(model.buildings)} buildings {centre.y:.7f}, "
        f"{centre.x:.7f} on the lowest of them ({ground:.2f} m)"
    ]


def _read_city_tile(site: SiteFile) -> TileGeometry | None:
    """A CityJSON building file without ``building_id`` as a tile; None for a file of one building."""
    assert site.building is not None
    if site.building_id is not None:
        return None
    model = load_cityjson(site.path_of(site.building))
    if len(model.buildings) == 1 and site.targets is None:
        return None
    frame, notes = _city_frame(site, model)
    buildings: list[TileBuilding] = []
    meshes: list[trimesh.Trimesh] = []
    for index, city_building in enumerate(model.buildings):
        part, mesh = building_prism(model, city_building, frame)
        meshes.append(mesh)
        if part is not None:
            buildings.append(TileBuilding(city_building.id, (part,), (index,)))
    target_ids = _city_targets(site, model, frame, buildings)
    notes.append(f"{len(buildings)} buildings from {model.source} ({model.crs}), {len(target_ids)} target(s)")
    return _tile(site, frame, buildings, target_ids, meshes, notes, model.source)
