"""``scene.glb``: the survey in 3-D as one glTF binary, for the page and any glTF viewer or Blender.

Node tree (names are what the page, the tests and a Blender user see)::

    archcapture              ENU -> glTF's y-up (x east, y up, z south)
    ├── building             building-NN: the levels (or the building mesh), semi-transparent
    ├── obstacles            obstacle-NN and site-mesh, semi-transparent
    ├── coverage             coverage-walls (and coverage-roof): patches coloured by photo count;
    │                        coverage-unobservable: wall no safe place sees, purple
    ├── levels               level-<mission>: each mission's safe path at its altitude
    ├── flights              flight-NN (survey legs, solid) and flight-NN-transit (dashed)
    ├── frusta               photo-<item id>: one small camera frustum per photo, pointing where it looks
    ├── takeoff              the take-off marker
    └── geofence             the inclusion polygon on the ground, with posts

Everything the page shows on a click (photo number, position, heading, pitch, mission, flight)
is in the scene's ``extras`` under ``archcapture``, keyed by node name, so the file alone is the
whole view.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from trimesh.path.entities import Line
from trimesh.visual.material import PBRMaterial

from missions.model import Flight, FlightItem, FlightItemKind, ItemKind, Survey
from missions.split import split_survey
from viewer.inputs import Coverage, FloatArray, Solid, Unobservable, ViewInput

__all__ = [
    "FLIGHT_COLOURS",
    "GROUPS",
    "ROOT",
    "build_scene",
    "coverage_colours",
    "flight_segments",
    "frustum_matrix",
    "line_path",
    "linear_rgba",
    "node_name",
    "vertex_painted",
    "write_glb",
]

ROOT = "archcapture"
GROUPS = ("building", "obstacles", "coverage", "levels", "flights", "frusta", "takeoff", "geofence")
ENU_TO_GLTF = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [0, -1.0, 0, 0], [0, 0, 0, 1.0]])
FRUSTUM_DEPTH_M = 1.2  # small enough not to hide the wall, big enough to see where it looks
DASH_M, GAP_M = 1.0, 0.7  # transit legs drawn dashed
PATCH_LIFT_M = 0.06  # coverage quads stand off the wall so they do not flicker against it
UNOBSERVABLE_RGB = (142, 68, 173)  # purple: wall no safe place can see (red is wall no photo saw)
PATCH_FILL = 0.9  # quad side as a fraction of the patch size: a thin gap shows the grid
# tab10, so flights match the matplotlib pictures' colour order
FLIGHT_COLOURS = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)
BUILDING_RGBA = (0.78, 0.78, 0.80, 0.55)
OBSTACLE_RGBA = (0.55, 0.36, 0.24, 0.45)
TREE_RGBA = (0.25, 0.55, 0.25, 0.45)
SITE_MESH_RGBA = (0.6, 0.6, 0.55, 0.35)
TAKEOFF_RGBA = (0.1, 0.75, 0.2, 1.0)
GEOFENCE_RGB = (220, 30, 30)
FENCE_POSTS = 8  # the geofence is drawn as a cage: ground and ceiling rings and a few posts
LEVEL_RGB = (90, 90, 90)


def node_name(*parts: str) -> str:
    """A node name that survives three.js's sanitising (no dots, colons, slashes or spaces)."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", "-".join(parts))


def _material(rgba: Sequence[float], *, blend: bool) -> PBRMaterial:
    return PBRMaterial(  # type: ignore[no-untyped-call]
        baseColorFactor=[float(c) for c in rgba],
        metallicFactor=0.0,
        roughnessFactor=0.9,
        alphaMode="BLEND" if blend else "OPAQUE",
        doubleSided=True,
    )


def _painted(mesh: trimesh.Trimesh, rgba: Sequence[float], *, blend: bool = True) -> trimesh.Trimesh:
    mesh.visual = trimesh.visual.TextureVisuals(material=_material(rgba, blend=blend))  # type: ignore[no-untyped-call]
    return mesh


def _extrude(solid: Solid) -> trimesh.Trimesh | None:
    parts = []
    geoms = getattr(solid.footprint, "geoms", [solid.footprint])
    for poly in geoms:
        if poly.is_empty or poly.area < 1e-6:
            continue
        mesh = trimesh.creation.extrude_polygon(poly, max(solid.height_m - solid.min_height_m, 0.05))
        mesh.apply_translation([0.0, 0.0, solid.min_height_m])
        parts.append(mesh)
    return trimesh.util.concatenate(parts) if parts else None  # type: ignore[return-value]


def line_path(segments: FloatArray, rgb: Sequence[int]) -> trimesh.path.Path3D:
    """Line segments (N, 2, 3) as one glTF LINES primitive in one colour.

    Built directly, not with ``trimesh.load_path``, whose graph traversal took most of the view's time.
    """
    verts = np.asarray(segments, float).reshape(-1, 3)
    entities = [Line(points=[2 * i, 2 * i + 1]) for i in range(len(verts) // 2)]  # type: ignore[no-untyped-call]
    colours = np.tile([*rgb, 255], (len(entities), 1)).astype(np.uint8)
    return trimesh.path.Path3D(entities=entities, vertices=verts, colors=colours, process=False)


def _polyline(points: FloatArray, *, closed: bool = False) -> FloatArray:
    pts = np.asarray(points, float)
    if closed:
        pts = np.vstack([pts, pts[:1]])
    return np.stack([pts[:-1], pts[1:]], axis=1)


def _dashed(a: FloatArray, b: FloatArray) -> list[FloatArray]:
    """The dashes of the leg a -> b (the last dash is cut at b)."""
    length = float(np.linalg.norm(b - a))
    if length < 1e-6:
        return []
    out, s = [], 0.0
    while s < length:
        e = min(s + DASH_M, length)
        out.append(np.array([a + (b - a) * s / length, a + (b - a) * e / length]))
        s = e + GAP_M
    return out


def _xyz(item: FlightItem) -> FloatArray:
    return np.array([item.x_m, item.y_m, item.z_m])


def _is_survey_leg(a: FlightItem, b: FlightItem) -> bool:
    """A leg between two photo poses of one mission is surveying; climbs, transits and returns are not."""
    return a.kind is FlightItemKind.PHOTO and b.kind is FlightItemKind.PHOTO and a.mission_id == b.mission_id


def flight_segments(flight: Flight, takeoff: FloatArray) -> tuple[list[FloatArray], list[FloatArray]]:
    """(survey legs, transit dashes) of a flight, from the ground at the take-off point and back."""
    ground = np.array([takeoff[0], takeoff[1], 0.0])
    pts = [ground, *[_xyz(it) for it in flight.items]]
    kinds: list[FlightItem | None] = [None, *flight.items]
    if flight.items and flight.items[-1].kind is not FlightItemKind.LAND:
        pts.append(ground)
        kinds.append(None)
    survey, transit = [], []
    for i in range(len(pts) - 1):
        a, b = kinds[i], kinds[i + 1]
        if a is not None and b is not None and _is_survey_leg(a, b):
            survey.append(np.array([pts[i], pts[i + 1]]))
        else:
            transit += _dashed(pts[i], pts[i + 1])
    return survey, transit


def frustum_matrix(x_m: float, y_m: float, z_m: float, heading_deg: float, pitch_deg: float) -> FloatArray:
    """Camera frame (x right, y forward, z up) -> local ENU at the pose, for compass heading and pitch."""
    psi, th = math.radians(heading_deg), math.radians(pitch_deg)
    f = np.array([math.cos(th) * math.sin(psi), math.cos(th) * math.cos(psi), math.sin(th)])
    r = np.array([math.cos(psi), -math.sin(psi), 0.0])
    u = np.cross(r, f)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = r, f, u, (x_m, y_m, z_m)
    return m


def _frustum(hfov_deg: float, vfov_deg: float, rgb: Sequence[int]) -> trimesh.Trimesh:
    w = FRUSTUM_DEPTH_M * math.tan(math.radians(hfov_deg) / 2)
    h = FRUSTUM_DEPTH_M * math.tan(math.radians(vfov_deg) / 2)
    d = FRUSTUM_DEPTH_M
    verts = np.array([[0, 0, 0], [-w, d, -h], [w, d, -h], [w, d, h], [-w, d, h]], float)
    faces = np.array([[0, 2, 1], [0, 3, 2], [0, 4, 3], [0, 1, 4], [1, 2, 3], [1, 3, 4]])
    mesh = trimesh.Trimesh(verts, faces, process=False)
    return _painted(mesh, (rgb[0] / 255, rgb[1] / 255, rgb[2] / 255, 0.8))


def coverage_colours(views: Sequence[int] | np.ndarray, k: int) -> np.ndarray:
    """RGBA per patch: red for no photo, through orange and yellow, to green at K or more."""
    v = np.minimum(np.asarray(views, int), k)
    t = v / max(k, 1)
    red = np.where(t < 0.5, 230, np.round(230 - (t - 0.5) * 2 * 190))
    green = np.where(t < 0.5, np.round(40 + t * 2 * 170), np.round(210 - (t - 0.5) * 2 * 40))
    blue = np.full(len(v), 40)
    return np.stack([red, green, blue, np.full(len(v), 255)], axis=1).astype(np.uint8)


def linear_rgba(srgb: np.ndarray) -> np.ndarray:
    """sRGB bytes to the linear bytes glTF wants in COLOR_0 (else every viewer shows them too dark)."""
    c = np.asarray(srgb, float) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    lin[..., 3] = c[..., 3]
    out: np.ndarray = np.round(lin * 255.0).astype(np.uint8)
    return out


def vertex_painted(mesh: trimesh.Trimesh, srgb: np.ndarray) -> trimesh.Trimesh:
    """Per-vertex colours (sRGB bytes) on a matte material.

    glTF's default material is fully metallic, which every viewer draws nearly black without an
    environment map; so the colours go in as COLOR_0 (linear) of a white, non-metallic material.
    """
    mesh.visual = trimesh.visual.TextureVisuals(material=_material((1.0, 1.0, 1.0, 1.0), blend=False))  # type: ignore[no-untyped-call]
    mesh.visual.vertex_attributes["color"] = linear_rgba(srgb)
    return mesh


def _patch_mesh(centres: FloatArray, normals: FloatArray, size_m: float, srgb: np.ndarray) -> trimesh.Trimesh:
    """One quad per patch, lifted off its wall along the normal, each painted its own colour."""
    n = np.asarray(normals, float)
    c = np.asarray(centres, float) + PATCH_LIFT_M * n
    vertical = np.abs(n[:, 2]) < 0.7
    tangent = np.where(
        vertical[:, None], np.stack([-n[:, 1], n[:, 0], np.zeros(len(n))], axis=1), [1.0, 0, 0]
    )
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1), 1e-9)[:, None]
    up = np.cross(n, tangent)
    half = 0.5 * PATCH_FILL * size_m
    corners = [c - half * tangent - half * up, c + half * tangent - half * up]
    corners += [c + half * tangent + half * up, c - half * tangent + half * up]
    verts = np.stack(corners, axis=1).reshape(-1, 3)
    base = 4 * np.arange(len(c))[:, None]
    faces = np.vstack([base + np.array([0, 1, 2]), base + np.array([0, 2, 3])])
    mesh = trimesh.Trimesh(verts, faces, process=False)
    return vertex_painted(mesh, np.repeat(srgb, 4, axis=0))


def _coverage_mesh(cov: Coverage) -> trimesh.Trimesh:
    return _patch_mesh(cov.centres, cov.normals, cov.patch_size_m, coverage_colours(cov.views, cov.k))


def _unobservable_mesh(patches: Unobservable) -> trimesh.Trimesh:
    colours = np.tile([*UNOBSERVABLE_RGB, 255], (len(patches.centres), 1)).astype(np.uint8)
    return _patch_mesh(patches.centres, patches.normals, patches.patch_size_m, colours)


class _Builder:
    """Adds nodes under the groups and keeps the per-node metadata the page reads."""

    def __init__(self) -> None:
        self.scene = trimesh.Scene()
        self.scene.graph.update(frame_from=self.scene.graph.base_frame, frame_to=ROOT, matrix=ENU_TO_GLTF)
        for group in GROUPS:
            self.group(group)
        self.info: dict[str, dict[str, Any]] = {}

    def group(self, name: str, parent: str = ROOT) -> None:
        self.scene.graph.update(frame_from=parent, frame_to=name, matrix=np.eye(4))

    def add(self, group: str, name: str, geom: Any, transform: FloatArray | None = None, **info: Any) -> None:
        self.scene.add_geometry(
            geom,
            node_name=name,
            geom_name=name,
            parent_node_name=group,
            transform=np.eye(4) if transform is None else transform,
        )
        self.info[name] = {"group": group, **info}

    def instance(self, group: str, name: str, geom_name: str, transform: FloatArray, **info: Any) -> None:
        self.scene.graph.update(frame_from=group, frame_to=name, matrix=transform, geometry=geom_name)
        self.info[name] = {"group": group, **info}


def _solids(b: _Builder, view: ViewInput) -> None:
    for i, solid in enumerate(view.building, 1):
        mesh = _extrude(solid)
        if mesh is not None:
            b.add(
                "building", node_name(f"building-{i:02d}"), _painted(mesh, BUILDING_RGBA), label=solid.label
            )
    if view.building_mesh is not None and not view.building:
        b.add("building", "building-mesh", _painted(view.building_mesh.copy(), BUILDING_RGBA))
    for i, solid in enumerate(view.obstacles, 1):
        mesh = _extrude(solid)
        rgba = TREE_RGBA if "tree" in solid.label.lower() else OBSTACLE_RGBA
        if mesh is not None:
            b.add("obstacles", node_name(f"obstacle-{i:02d}"), _painted(mesh, rgba), label=solid.label)
    if view.site_mesh is not None:
        b.add("obstacles", "site-mesh", _painted(view.site_mesh.copy(), SITE_MESH_RGBA))


def _paths(b: _Builder, survey: Survey, flights: Sequence[Flight]) -> None:
    for m in survey.missions:
        if len(m.safe_path) >= 2:
            ring = np.column_stack([np.asarray(m.safe_path, float), np.full(len(m.safe_path), m.altitude_m)])
            closed = m.kind.value == "wall"
            b.add(
                "levels",
                node_name("level", m.id),
                line_path(_polyline(ring, closed=closed), LEVEL_RGB),
                mission=m.id,
                altitude_m=m.altitude_m,
            )
    take = np.array([survey.takeoff.x_m, survey.takeoff.y_m])
    for f in flights:
        rgb = FLIGHT_COLOURS[(f.index - 1) % len(FLIGHT_COLOURS)]
        legs, dashes = flight_segments(f, take)
        if legs:
            b.add("flights", f"flight-{f.index:02d}", line_path(np.array(legs), rgb), flight=f.index)
        if dashes:
            b.add(
                "flights", f"flight-{f.index:02d}-transit", line_path(np.array(dashes), rgb), flight=f.index
            )


def _frusta(b: _Builder, survey: Survey, flights: Sequence[Flight]) -> None:
    flight_of = {pid: f.index for f in flights for pid in f.photo_ids}
    number = 0
    for m in survey.missions:
        for item in m.items:
            if item.kind is not ItemKind.PHOTO:
                continue
            number += 1
            flight = flight_of.get(item.id, 0)
            geom = f"frustum-f{flight:02d}"
            if geom not in b.scene.geometry:
                rgb = FLIGHT_COLOURS[(flight - 1) % len(FLIGHT_COLOURS)]
                b.scene.geometry[geom] = _frustum(survey.camera.hfov_deg, survey.camera.vfov_deg, rgb)
            pitch = item.gimbal_pitch_deg
            b.instance(
                "frusta",
                node_name("photo", item.id),
                geom,
                frustum_matrix(item.x_m, item.y_m, item.z_m, item.heading_deg, pitch),
                number=number,
                id=item.id,
                mission=m.id,
                flight=flight,
                x_m=round(item.x_m, 2),
                y_m=round(item.y_m, 2),
                z_m=round(item.z_m, 2),
                heading_deg=round(item.heading_deg, 1),
                pitch_deg=round(pitch, 1),
                latitude_deg=item.latitude_deg,
                longitude_deg=item.longitude_deg,
            )


def _site_marks(b: _Builder, survey: Survey) -> None:
    t = survey.takeoff
    marker = trimesh.creation.cone(radius=0.8, height=2.0)
    marker.apply_translation([t.x_m, t.y_m, 0.0])
    b.add(
        "takeoff",
        "takeoff-point",
        _painted(marker, TAKEOFF_RGBA, blend=False),
        x_m=round(t.x_m, 2),
        y_m=round(t.y_m, 2),
        latitude_deg=t.latitude_deg,
        longitude_deg=t.longitude_deg,
    )
    fence = np.asarray(survey.geofence, float)
    top = max([m.altitude_m for m in survey.missions] + [5.0]) + 5.0
    ground = np.column_stack([fence, np.zeros(len(fence))])
    ceiling = ground + np.array([0.0, 0.0, top])
    corners = np.unique(np.linspace(0, len(ground) - 1, min(len(ground), FENCE_POSTS)).round().astype(int))
    posts = np.vstack(
        [np.stack([ground[corners], ceiling[corners]], axis=1), _polyline(ceiling, closed=True)]
    )
    b.add(
        "geofence",
        "geofence-polygon",
        line_path(np.vstack([_polyline(ground, closed=True), posts]), GEOFENCE_RGB),
        max_altitude_m=survey.max_altitude_m,
    )


def build_scene(view: ViewInput) -> trimesh.Scene:
    """The whole 3-D view of one planned survey as a trimesh scene (see the module docstring)."""
    survey = view.survey
    flights = split_survey(survey)
    b = _Builder()
    _solids(b, view)
    for cov in view.coverage:
        kind = "roof" if len(cov.normals) and float(np.mean(np.abs(cov.normals[:, 2]))) > 0.7 else "walls"
        b.add("coverage", f"coverage-{kind}", _coverage_mesh(cov), k=cov.k, patches=len(cov.views))
    hidden = [u for u in view.unobservable if len(u.centres)]
    for i, patches in enumerate(hidden, 1):
        name = "coverage-unobservable" if len(hidden) == 1 else f"coverage-unobservable-{i:02d}"
        b.add("coverage", name, _unobservable_mesh(patches), patches=len(patches.centres))
    _paths(b, survey, flights)
    _frusta(b, survey, flights)
    _site_marks(b, survey)
    k = survey.plan.k
    b.scene.metadata["archcapture"] = {
        "survey": survey.name,
        "k": survey.plan.k,
        "photos": len(survey.photo_ids),
        "missions": [{"id": m.id, "kind": m.kind.value, "altitude_m": m.altitude_m} for m in survey.missions],
        "flights": len(flights),
        "coverage_legend": [
            [int(v), "#" + "".join(f"{int(c):02x}" for c in rgba[:3])]
            for v, rgba in zip(range(k + 1), coverage_colours(range(k + 1), k), strict=True)
        ],
        "unobservable_colour": "#" + "".join(f"{c:02x}" for c in UNOBSERVABLE_RGB) if hidden else None,
        "nodes": b.info,
    }
    return b.scene


def write_glb(scene: trimesh.Scene, path: str | Path) -> Path:
    """Write the scene as a glTF binary (atomically: a half-written file never replaces a good one)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(scene.export(file_type="glb"))  # type: ignore[no-untyped-call]
    tmp.replace(path)
    return path
