"""Buildings from a CityJSON city model (3D BAG, PLATEAU, national LoD2 sets) as a site's target and neighbours.

A site names a CityJSON file as its ``building`` and the target's CityObject id as
``building_id`` (a file of one building needs none). CityJSON (1.0, 1.1, 2.0; cityjson.org) is
read as plain JSON: ``vertices`` are integers turned into coordinates by ``transform``
(``scale``, ``translate``), in the CRS of ``metadata.referenceSystem`` (an EPSG URL or URN; a
compound CRS such as 3D BAG's EPSG:7415 = RD New + NAP gives its horizontal part to pyproj,
heights are kept: NAP, like most national height systems, is about mean sea level).

Each building (a ``Building`` with its ``BuildingPart`` children) takes its highest LoD that is
a volume or a surface (Solid, MultiSolid, CompositeSolid, MultiSurface, CompositeSurface;
LoD 2.2 over 1.3 over 1.2 ...); its faces are triangulated by ear clipping in their plane. The
target becomes the site's ``building_mesh``; every other building whose footprint lies within
``neighbour_radius_m`` of the target's is a neighbour: an obstacle prism (its footprint up to
its highest point, conservative for pitched roofs) and part of the site mesh (its real shape,
for occlusion). The origin defaults to the target's footprint centre on its lowest vertex.
Without ``building_id`` a file of several buildings is a district tile (``missions.site.district``):
every building is such a prism and every building's mesh is part of the site mesh.

Every problem is one ``SiteError`` naming the file and the field: not CityJSON, a missing or
unknown ``metadata.referenceSystem``, a ``building_id`` that is no CityObject, a building with
no geometry (``CityObjects.<id>.geometry``), a vertex index out of range or a coordinate that
is not finite (``CityObjects.<id>.geometry[<n>].boundaries``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mapbox_earcut
import numpy as np
import shapely
import trimesh
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError, ProjError

from missions.errors import SiteError
from missions.geodesy import LocalFrame
from missions.site.file import SiteFile
from missions.site.footprints import MIN_AREA_M2, SitePart
from missions.site.reading import read_structured

__all__ = [
    "CITYJSON_VERSIONS",
    "CityBuilding",
    "CityModel",
    "building_prism",
    "check_target_id",
    "footprint",
    "is_cityjson",
    "load_cityjson",
    "local_mesh",
    "neighbour_parts",
]

CITYJSON_VERSIONS = ("1.0", "1.1", "2.0")
BUILDING_TYPES = ("Building",)
PART_TYPES = ("BuildingPart", "BuildingInstallation")
VOLUME_TYPES = ("Solid", "MultiSolid", "CompositeSolid", "MultiSurface", "CompositeSurface")
_EPSG = re.compile(r"EPSG(?:/\d+/|::|:)(\d+)\s*$", re.IGNORECASE)


@dataclass(frozen=True)
class CityBuilding:
    """One building of the model: its triangles in the model's CRS (x, y, z) and the LoD they came from."""

    id: str
    vertices: np.ndarray  # (N, 3) in the model's CRS
    faces: np.ndarray  # (M, 3) indices into vertices
    lod: str

    @property
    def lowest_m(self) -> float:
        """Its lowest point: the ground it stands on, in the model's height system."""
        return float(self.vertices[:, 2].min())

    @property
    def highest_m(self) -> float:
        """Its highest point (the ridge, the chimney)."""
        return float(self.vertices[:, 2].max())


@dataclass(frozen=True)
class CityModel:
    """The buildings of a CityJSON file, with the transformer from its CRS to WGS84 longitude/latitude."""

    source: str
    crs: str
    buildings: tuple[CityBuilding, ...]
    to_wgs84: Transformer

    def building(self, building_id: str, site_source: str) -> CityBuilding:
        """The building with this CityObject id (``SiteError`` on ``building_id`` naming a few others)."""
        for b in self.buildings:
            if b.id == building_id:
                return b
        known = ", ".join(b.id for b in self.buildings[:3])
        raise SiteError(
            f"no building {building_id!r} in {self.source} ({len(self.buildings)} buildings, e.g. {known})",
            source=site_source,
            field="building_id",
        )

    def lonlat(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """WGS84 (lon, lat) of points in the model's CRS."""
        lon, lat = self.to_wgs84.transform(xy[:, 0], xy[:, 1])
        return np.asarray(lon, float), np.asarray(lat, float)


def is_cityjson(path: Path) -> bool:
    """Whether a building file is CityJSON (its top-level ``type``), read cheaply from its first bytes."""
    if not path.is_file() or path.suffix.lower() not in (".json", ".cityjson"):
        return False
    with path.open("rb") as handle:
        head = handle.read(4096).decode("utf-8", errors="ignore")
    return re.search(r'"type"\s*:\s*"CityJSON"', head) is not None


def _crs(data: dict[str, Any], source: str) -> tuple[str, Transformer]:
    """The model's horizontal CRS (``EPSG:n``) and a transformer from it to WGS84 lon/lat."""
    metadata = data.get("metadata")
    system = metadata.get("referenceSystem") if isinstance(metadata, dict) else None
    if not isinstance(system, str) or not system.strip():
        raise SiteError(
            "missing: the CRS of the vertices (e.g. https://www.opengis.net/def/crs/EPSG/0/7415)",
            source=source,
            field="metadata.referenceSystem",
        )
    match = _EPSG.search(system.strip())
    try:
        if match is None:
            raise CRSError(f"not an EPSG URL or URN: {system!r}")
        crs = CRS.from_epsg(int(match.group(1)))
        horizontal = crs.sub_crs_list[0] if crs.is_compound else crs
        if horizontal.is_geographic and crs.is_compound:
            horizontal = crs.sub_crs_list[0]
        # through WGS84 explicitly (not the local frame's CRS): a datum shift such as RD New's is kept
        to_wgs84 = Transformer.from_crs(horizontal, "EPSG:4326", always_xy=True)
    except (CRSError, ProjError, ValueError) as exc:
        raise SiteError(
            f"unknown CRS {system!r}: {exc}".splitlines()[0], source=source, field="metadata.referenceSystem"
        ) from exc
    return f"EPSG:{match.group(1)}", to_wgs84


def _vertices(data: dict[str, Any], source: str) -> np.ndarray:
    raw = data.get("vertices")
    if not isinstance(raw, list) or not raw:
        raise SiteError("no vertices", source=source, field="vertices")
    try:
        vertices = np.asarray(raw, float)
    except (TypeError, ValueError) as exc:
        raise SiteError("must be a list of [x, y, z] numbers", source=source, field="vertices") from exc
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise SiteError("must be a list of [x, y, z] numbers", source=source, field="vertices")
    transform = data.get("transform")
    if transform is not None:
        try:
            scale = np.asarray(transform["scale"], float).reshape(3)
            translate = np.asarray(transform["translate"], float).reshape(3)
        except (KeyError, TypeError, ValueError) as exc:
            raise SiteError(
                "needs scale and translate, three numbers each", source=source, field="transform"
            ) from exc
        vertices = vertices * scale + translate
    return vertices


def _surfaces(geometry: dict[str, Any]) -> list[list[list[int]]]:
    """The surfaces (rings of vertex indices) of a Solid, MultiSolid, CompositeSolid or (Multi|Composite)Surface."""
    boundaries = geometry.get("boundaries", [])
    kind = geometry.get("type")
    if kind in ("MultiSurface", "CompositeSurface"):
        return list(boundaries)
    if kind == "Solid":
        return [surface for shell in boundaries for surface in shell]
    return [surface for solid in boundaries for shell in solid for surface in shell]


def _triangulate(rings: list[list[int]], vertices: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangles of one planar face with holes (ear clipping in the plane its normal is most across)."""
    outer = vertices[rings[0]]
    normal = np.cross(outer - outer.mean(axis=0), np.roll(outer, -1, axis=0) - outer.mean(axis=0)).sum(axis=0)
    plane = np.delete(np.vstack([vertices[r] for r in rings]), int(np.argmax(np.abs(normal))), axis=1)
    ends = np.cumsum([len(r) for r in rings]).astype(np.uint32)
    ids = np.concatenate([np.asarray(r, int) for r in rings])
    tri = mapbox_earcut.triangulate_float64(plane - plane.mean(axis=0), ends)
    return [(int(ids[tri[i]]), int(ids[tri[i + 1]]), int(ids[tri[i + 2]])) for i in range(0, len(tri), 3)]


def _best_geometries(
    objects: dict[str, Any], building_id: str, source: str
) -> tuple[str, list[tuple[str, int, dict[str, Any]]]]:
    """(LoD, [(object id, geometry index, geometry)]) of the highest 3-D LoD among a building and its parts."""
    members = [building_id] + [c for c in objects[building_id].get("children", []) if c in objects]
    found: list[tuple[float, str, str, int, dict[str, Any]]] = []
    for member in members:
        for index, geometry in enumerate(objects[member].get("geometry") or []):
            if not isinstance(geometry, dict) or geometry.get("type") not in VOLUME_TYPES:
                continue
            try:
                level = float(geometry.get("lod", 0))
            except (TypeError, ValueError):
                continue
            if level >= 1.0:
                found.append((level, str(geometry.get("lod")), member, index, geometry))
    if not found:
        raise SiteError(
            "no geometry: the building and its parts have no LoD 1 or higher volume or surface",
            source=source,
            field=f"CityObjects.{building_id}.geometry",
        )
    top = max(level for level, *_ in found)
    chosen = [(member, index, geom) for level, _, member, index, geom in found if level == top]
    return next(text for level, text, *_ in found if level == top), chosen


def _building(objects: dict[str, Any], building_id: str, vertices: np.ndarray, source: str) -> CityBuilding:
    lod, geometries = _best_geometries(objects, building_id, source)
    triangles: list[tuple[int, int, int]] = []
    for member, index, geometry in geometries:
        field = f"CityObjects.{member}.geometry[{index}].boundaries"
        try:
            surfaces = _surfaces(geometry)
            for surface in surfaces:
                rings = [list(map(int, ring)) for ring in surface if len(ring) >= 3]
                if not rings:
                    continue
                if min(min(r) for r in rings) < 0 or max(max(r) for r in rings) >= len(vertices):
                    raise SiteError(
                        f"vertex index out of range (the file has {len(vertices)} vertices)",
                        source=source,
                        field=field,
                    )
                triangles += _triangulate(rings, vertices)
        except (TypeError, ValueError, IndexError) as exc:
            raise SiteError(f"malformed boundaries: {exc}", source=source, field=field) from exc
    if not triangles:
        raise SiteError("no faces", source=source, field=f"CityObjects.{building_id}.geometry")
    faces = np.asarray(triangles, int)
    used = np.unique(faces)
    if not np.isfinite(vertices[used]).all():
        raise SiteError(
            "a coordinate is not a finite number", source=source, field=f"CityObjects.{building_id}"
        )
    remap = np.full(len(vertices), -1, int)
    remap[used] = np.arange(len(used))
    return CityBuilding(building_id, vertices[used], remap[faces], lod)


def load_cityjson(path: Path) -> CityModel:
    """Read a CityJSON file's buildings (each at its highest 3-D LoD) and its CRS."""
    source = str(path)
    data = read_structured(path)
    if not isinstance(data, dict) or data.get("type") != "CityJSON":
        raise SiteError("not a CityJSON file (its 'type' must be \"CityJSON\")", source=source, field="type")
    if str(data.get("version")) not in CITYJSON_VERSIONS:
        raise SiteError(
            f"CityJSON version {data.get('version')!r} is not read; valid: {', '.join(CITYJSON_VERSIONS)}",
            source=source,
            field="version",
        )
    crs, to_wgs84 = _crs(data, source)
    objects = data.get("CityObjects")
    if not isinstance(objects, dict) or not objects:
        raise SiteError("no CityObjects", source=source, field="CityObjects")
    vertices = _vertices(data, source)
    ids = [i for i, o in objects.items() if isinstance(o, dict) and o.get("type") in BUILDING_TYPES]
    if not ids:
        raise SiteError("no Building among the CityObjects", source=source, field="CityObjects")
    buildings = tuple(_building(objects, i, vertices, source) for i in ids)
    return CityModel(source, crs, buildings, to_wgs84)


def local_mesh(model: CityModel, building: CityBuilding, frame: LocalFrame) -> trimesh.Trimesh:
    """A building's triangles in the local ENU frame (z relative to the origin's ground)."""
    lon, lat = model.lonlat(building.vertices)
    x, y = frame.to_local(lat, lon)
    vertices = np.column_stack([x, y, building.vertices[:, 2] - frame.altitude_amsl_m])
    return trimesh.Trimesh(vertices=vertices, faces=building.faces, process=True)


def footprint(mesh: trimesh.Trimesh) -> shapely.Geometry:
    """The area a local mesh covers seen from above (the union of its triangles' shadows)."""
    triangles = np.asarray(mesh.triangles)[:, :, :2]
    shadows = shapely.polygons(triangles)
    shadows = shadows[shapely.area(shadows) > 1e-6]
    return shapely.union_all(shadows).buffer(0)


def neighbour_parts(
    model: CityModel, target: CityBuilding, frame: LocalFrame, radius_m: float
) -> tuple[list[SitePart], list[trimesh.Trimesh]]:
    """The buildings near the target as obstacle prisms (footprint up to their highest point) and meshes."""
    target_foot = footprint(local_mesh(model, target, frame))
    parts: list[SitePart] = []
    meshes: list[trimesh.Trimesh] = []
    for building in model.buildings:
        if building.id == target.id:
            continue
        part, mesh = building_prism(model, building, frame)
        if part is None or part.footprint.distance(target_foot) > radius_m:
            continue
        parts.append(part)
        meshes.append(mesh)
    return parts, meshes


def building_prism(
    model: CityModel, building: CityBuilding, frame: LocalFrame
) -> tuple[SitePart | None, trimesh.Trimesh]:
    """A building as a prism (its footprint from its ground up to its highest point) and its local mesh.

    The prism is None for a building with no area seen from above or no height (nothing to fly round).
    """
    mesh = local_mesh(model, building, frame)
    foot = footprint(mesh)
    height = building.highest_m - building.lowest_m
    if foot.is_empty or foot.area < MIN_AREA_M2 or height <= 0.0:
        return None, mesh
    return SitePart(foot, 0.0, height, building.id), mesh


def check_target_id(site: SiteFile, model: CityModel) -> CityBuilding:
    """The target: ``building_id``, or the only building of the file."""
    if site.building_id is not None:
        return model.building(site.building_id, site.source_path)
    if len(model.buildings) == 1:
        return model.buildings[0]
    known = ", ".join(b.id for b in model.buildings[:3])
    raise SiteError(
        f"required: {model.source} holds {len(model.buildings)} buildings (e.g. {known}); name the target's "
        "CityObject id (archcapture plan plans them all as a district)",
        source=site.source_path,
        field="building_id",
    )
