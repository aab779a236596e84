"""``read_site``: a one-building site with every file it names read and put in the local ENU frame."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
import trimesh

from missions.errors import SiteError
from missions.geodesy import LocalFrame
from missions.site.cityjson import check_target_id, is_cityjson, load_cityjson, local_mesh, neighbour_parts
from missions.site.dem import DemGrid, read_dem
from missions.site.file import MAX_ORIGIN_DISTANCE_M, LatLon, SiteFile, load_site
from missions.site.footprints import SitePart, load_levels, load_obstacles, local_parts
from missions.site.meshes import mesh_centre_lonlat, read_mesh, to_local_mesh

__all__ = [
    "SiteGeometry",
    "check_building_limits",
    "check_limits",
    "joined_meshes",
    "local_point",
    "read_site",
    "site_frame",
]


def site_frame(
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


def local_point(site: SiteFile, point: LatLon, frame: LocalFrame, field_name: str) -> tuple[float, float]:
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


def check_limits(site: SiteFile, building_top_m: float | None) -> None:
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
    check_limits(site, building_top_m)


def _footprint_or_mesh_target(
    site: SiteFile,
) -> tuple[LocalFrame, list[str], list[SitePart], trimesh.Trimesh | None]:
    """The target from GeoJSON levels/parts or from ``building_mesh``: the frame, notes, levels, mesh."""
    parts: list[tuple[shapely.Geometry, float, float, str]] = []
    building_source = ""
    footprint_lonlat = None
    raw_building_mesh = None
    if site.building is not None:
        building_source, parts = load_levels(site)
        footprint_lonlat = shapely.union_all([shape for shape, *_ in parts])
    else:
        assert site.building_mesh is not None
        raw_building_mesh = read_mesh(site, site.building_mesh, "building_mesh")
    frame, notes = site_frame(
        site,
        footprint_lonlat,
        None if raw_building_mesh is None else mesh_centre_lonlat(site, raw_building_mesh),
    )
    levels = list(local_parts(parts, range(len(parts)), frame, building_source))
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
        None if raw_building_mesh is None else to_local_mesh(site, raw_building_mesh, frame, "building_mesh")
    )
    return frame, notes, levels, building_mesh


def _city_target(
    site: SiteFile,
) -> tuple[LocalFrame, list[str], list[SitePart], trimesh.Trimesh, list[SitePart], list[trimesh.Trimesh]]:
    """The target from a CityJSON model (its LoD mesh), and its neighbours as obstacle prisms and meshes."""
    assert site.building is not None
    model = load_cityjson(site.path_of(site.building))
    target = check_target_id(site, model)
    notes = [f"target {target.id} from {model.source} at LoD {target.lod} ({model.crs})"]
    if site.origin is not None:
        frame = LocalFrame(site.origin.lat, site.origin.lon, site.origin.alt)
    else:
        lon, lat = model.lonlat(target.vertices)
        centre = shapely.MultiPoint(np.column_stack([lon, lat])).convex_hull.centroid
        frame = LocalFrame(float(centre.y), float(centre.x), target.lowest_m)
        notes.append(
            f"origin defaulted to the target's centre {centre.y:.7f}, {centre.x:.7f} on its lowest point "
            f"({target.lowest_m:.2f} m)"
        )
    mesh = local_mesh(model, target, frame)
    away = float(np.hypot(*mesh.vertices[:, :2].mean(axis=0)))
    if away > MAX_ORIGIN_DISTANCE_M:
        raise SiteError(
            f"is {away / 1000:.1f} km from building {target.id}; expected within "
            f"{MAX_ORIGIN_DISTANCE_M / 1000:g} km",
            source=site.source_path,
            field="origin",
        )
    neighbours, meshes = neighbour_parts(model, target, frame, site.neighbour_radius_m)
    notes.append(f"{len(neighbours)} neighbouring building(s) within {site.neighbour_radius_m:g} m")
    return frame, notes, [], mesh, neighbours, meshes


def joined_meshes(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh | None:
    """One site mesh of the given ones (the file's ``mesh`` and a city model's neighbours), None for none."""
    if not meshes:
        return None
    joined = meshes[0] if len(meshes) == 1 else trimesh.util.concatenate(meshes)
    assert isinstance(joined, trimesh.Trimesh)
    return joined


def read_site(site_path: str | Path) -> SiteGeometry:
    """Read and validate a site file and everything it references, in local metres about the origin.

    Raises ``SiteError`` (one line: file, field, what is wrong) for any malformed input: rings
    open, too short or self-intersecting (with the place in lon/lat), heights missing, negative
    or inverted, an origin or take-off kilometres from the building, a mesh unreadable or empty,
    an unknown CRS, a take-off inside the building or an obstacle.
    """
    site = load_site(site_path)
    building_mesh: trimesh.Trimesh | None
    if site.building is not None and is_cityjson(site.path_of(site.building)):
        frame, notes, levels, building_mesh, neighbours, meshes = _city_target(site)
    else:
        if site.building_id is not None:
            raise SiteError(
                f"names a CityObject, but {site.building} is not a CityJSON file (its 'type' is not \"CityJSON\")",
                source=site.source_path,
                field="building_id",
            )
        frame, notes, levels, building_mesh = _footprint_or_mesh_target(site)
        neighbours, meshes = [], []
    if site.mesh is not None:
        meshes = [to_local_mesh(site, read_mesh(site, site.mesh, "mesh"), frame, "mesh"), *meshes]
    site_mesh = joined_meshes(meshes)
    obstacles = [*load_obstacles(site, frame), *neighbours]
    dem = read_dem(site, frame) if site.dem is not None else None
    takeoff_xy = None
    if site.takeoff is not None:
        takeoff_xy = local_point(site, site.takeoff, frame, "takeoff")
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
    check_limits(site, top)
    return SiteGeometry(
        site, frame, tuple(levels), building_mesh, site_mesh, tuple(obstacles), takeoff_xy, tuple(notes), dem
    )
