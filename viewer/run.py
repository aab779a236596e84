"""A flown run in the 3-D view: the flown track and the photos taken, coloured by planned-vs-actual error.

Read from the run folder's files only: ``survey.json`` (the executor copies it there),
``geotags.csv`` (one row per photo taken, with the planned pose it realises and the error) and,
when the run recorded one, ``track.jsonl`` (the demo's true vehicle track, in the run folder or
beside it). Without a track, the flown track is drawn through the photos taken, in order.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from missions.errors import InputError
from missions.geodesy import LocalFrame
from missions.model import Survey
from viewer.glb import ROOT, frustum_matrix, line_path, node_name, vertex_painted
from viewer.inputs import FloatArray

__all__ = ["ERROR_SCALE_M", "TakenPhoto", "add_run", "error_colour", "read_geotags", "read_track"]

ERROR_SCALE_M = 2.0  # planned-vs-actual error drawn fully red (about the GPS error the plan allows for)
ERROR_BUCKETS = 8  # taken photos share one marker mesh per colour step
MARKER_RADIUS_M = 0.35
TRACK_RGB = (200, 20, 20)


@dataclass(frozen=True)
class TakenPhoto:
    """One photo as it was taken: where, looking where, and how far from its planned pose."""

    photo_id: str
    image: str
    flight: int
    mission: str
    x_m: float
    y_m: float
    z_m: float
    heading_deg: float
    pitch_deg: float
    error_m: float


def _float(row: dict[str, str], key: str) -> float | None:
    value = (row.get(key) or "").strip()
    return float(value) if value else None


def read_geotags(path: Path, survey: Survey) -> list[TakenPhoto]:
    """The photos in ``geotags.csv``; positions from its local x/y/z, else from lat/lon (survey frame)."""
    frame = LocalFrame(survey.origin.latitude_deg, survey.origin.longitude_deg, survey.origin.altitude_amsl_m)
    out = []
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            for i, row in enumerate(csv.DictReader(handle), start=2):
                try:
                    x, y, z = _float(row, "x_m"), _float(row, "y_m"), _float(row, "z_m")
                    if x is None or y is None or z is None:
                        lat, lon = float(row["latitude_deg"]), float(row["longitude_deg"])
                        xa, ya = frame.to_local(lat, lon)
                        x, y = float(xa), float(ya)
                        z = float(row["relative_altitude_m"]) + survey.takeoff.z_m
                    eh = _float(row, "error_horizontal_m") or 0.0
                    ev = _float(row, "error_vertical_m") or 0.0
                    out.append(
                        TakenPhoto(
                            photo_id=row["photo_id"],
                            image=row.get("file_name") or row.get("image_number") or "",
                            flight=int(row.get("flight") or 0),
                            mission=row.get("mission_id") or "",
                            x_m=x,
                            y_m=y,
                            z_m=z,
                            heading_deg=float(row.get("camera_yaw_deg") or 0.0),
                            pitch_deg=float(row.get("camera_pitch_deg") or 0.0),
                            error_m=float(np.hypot(eh, ev)),
                        )
                    )
                except (KeyError, ValueError) as exc:
                    raise InputError(f"line {i}: {exc}", source=str(path)) from exc
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", source=str(path)) from exc
    return out


def read_track(path: Path, survey: Survey) -> list[FloatArray]:
    """The armed stretches of ``track.jsonl`` as local (N, 3) polylines, one per flight."""
    frame = LocalFrame(survey.origin.latitude_deg, survey.origin.longitude_deg, survey.origin.altitude_amsl_m)
    flights: list[list[tuple[float, float, float]]] = []
    current: list[tuple[float, float, float]] = []
    with path.open(encoding="utf-8") as handle:
        for n, line in enumerate(handle, 1):
            if not line.strip():
                continue
            try:
                s: dict[str, Any] = json.loads(line)
                lat, lon, rel = (
                    float(s["latitude_deg"]),
                    float(s["longitude_deg"]),
                    float(s["relative_altitude_m"]),
                )
            except (ValueError, KeyError, TypeError) as exc:
                raise InputError(f"line {n}: not a track sample ({exc})", source=str(path)) from exc
            if s.get("armed"):
                x, y = frame.to_local(lat, lon)
                current.append((float(x), float(y), rel + survey.takeoff.z_m))
            elif current:
                flights.append(current)
                current = []
    if current:
        flights.append(current)
    return [np.array(f) for f in flights if len(f) >= 2]


def error_colour(error_m: float) -> tuple[int, int, int]:
    """Green for a photo taken where planned, through yellow, to red at ``ERROR_SCALE_M`` and beyond."""
    t = min(max(error_m / ERROR_SCALE_M, 0.0), 1.0)
    return (round(40 + 190 * min(1.0, 2 * t)), round(190 - 150 * max(0.0, 2 * t - 1)), 40)


def _group(scene: trimesh.Scene, name: str) -> None:
    if name not in scene.graph.nodes:
        scene.graph.update(frame_from=ROOT, frame_to=name, matrix=np.eye(4))


def add_run(scene: trimesh.Scene, survey: Survey, taken: list[TakenPhoto], track: list[FloatArray]) -> None:
    """Add the groups ``flown`` (track lines) and ``taken`` (one marker per photo) to a planned scene."""
    meta = scene.metadata.setdefault("archcapture", {})
    nodes: dict[str, Any] = meta.setdefault("nodes", {})
    _group(scene, "flown")
    _group(scene, "taken")
    if not track and taken:  # no recorded track: through the photos taken, flight by flight
        for f in sorted({p.flight for p in taken}):
            pts = np.array([[p.x_m, p.y_m, p.z_m] for p in taken if p.flight == f])
            if len(pts) >= 2:
                track.append(pts)
        meta["track_source"] = "photos taken"
    else:
        meta["track_source"] = "track.jsonl"
    for i, pts in enumerate(track, 1):
        path = line_path(np.stack([pts[:-1], pts[1:]], axis=1), TRACK_RGB)
        name = f"flown-{i:02d}"
        scene.add_geometry(path, node_name=name, geom_name=name, parent_node_name="flown")
        nodes[name] = {"group": "flown", "flight": i}
    for p in taken:
        bucket = min(int(p.error_m / ERROR_SCALE_M * (ERROR_BUCKETS - 1) + 0.5), ERROR_BUCKETS - 1)
        geom = f"taken-marker-{bucket}"
        if geom not in scene.geometry:
            marker = trimesh.creation.icosphere(subdivisions=1, radius=MARKER_RADIUS_M)
            rgb = error_colour(bucket / (ERROR_BUCKETS - 1) * ERROR_SCALE_M)
            scene.geometry[geom] = vertex_painted(marker, np.tile([*rgb, 255], (len(marker.vertices), 1)))
        name = node_name("taken", p.photo_id)
        scene.graph.update(
            frame_from="taken",
            frame_to=name,
            geometry=geom,
            matrix=frustum_matrix(p.x_m, p.y_m, p.z_m, p.heading_deg, p.pitch_deg),
        )
        nodes[name] = {
            "group": "taken",
            "id": p.photo_id,
            "image": p.image,
            "flight": p.flight,
            "mission": p.mission,
            "x_m": round(p.x_m, 2),
            "y_m": round(p.y_m, 2),
            "z_m": round(p.z_m, 2),
            "heading_deg": round(p.heading_deg, 1),
            "pitch_deg": round(p.pitch_deg, 1),
            "error_m": round(p.error_m, 2),
        }
    meta["taken"] = len(taken)
    meta["error_scale_m"] = ERROR_SCALE_M
