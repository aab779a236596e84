"""Meshes of a site (``mesh``, ``building_mesh``): read with trimesh, checked, moved to the local frame."""

from __future__ import annotations

import numpy as np
import trimesh
from pyproj import Transformer
from pyproj.exceptions import CRSError, ProjError

from missions.errors import SiteError
from missions.geodesy import LocalFrame
from missions.site.file import MAX_ORIGIN_DISTANCE_M, SiteFile

__all__ = ["check_finite_vertices", "mesh_centre_lonlat", "read_mesh", "to_local_mesh"]


def read_mesh(site: SiteFile, relative: str, field_name: str) -> trimesh.Trimesh:
    """Read a mesh file as it is, refuse it when broken, then let trimesh merge and clean it.

    trimesh's default processing silently drops NaN/inf vertices and the faces on them, so a
    corrupt mesh would plan as if a wall were missing: the raw vertices are checked first.
    """
    path = site.path_of(relative)
    if not path.is_file():
        raise SiteError(f"file not found: {path}", source=site.source_path, field=field_name)
    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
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
    check_finite_vertices(np.asarray(mesh.vertices), str(path), field_name)
    mesh.process()
    return mesh


def check_finite_vertices(vertices: np.ndarray, source: str, field_name: str) -> None:
    """``SiteError`` naming the first vertex (index and value) with a NaN or infinite coordinate."""
    bad = np.flatnonzero(~np.isfinite(vertices).all(axis=1))
    if bad.size:
        first = int(bad[0])
        value = ", ".join(f"{float(v):g}" for v in vertices[first])
        raise SiteError(
            f"vertex {first} is ({value}): a mesh's coordinates must be finite numbers "
            f"({bad.size} bad vertex{'es' if bad.size > 1 else ''})",
            source=source,
            field=field_name,
        )


def mesh_centre_lonlat(site: SiteFile, mesh: trimesh.Trimesh) -> tuple[float, float] | None:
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


def to_local_mesh(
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
