"""Geotags: one record per photo, built from CAMERA_IMAGE_CAPTURED, exported for ODM, COLMAP, OpenMVG.

A record ties a capture to the planned pose it realises and says how far off it was, so the
reconstruction gets position priors and the report can colour photos by error.

Exports (all from the journal, so they can be regenerated at any time):

* ``geo.txt`` for OpenDroneMap: first line ``EPSG:4326``, then ``image lon lat alt yaw pitch roll``
  (alt AMSL metres, angles in degrees, pitch -90 = nadir as ODM's DJI-style convention);
* ``geotags.csv``: every field;
* ``colmap_priors.txt``: ``image x y z`` in the survey's local ENU frame, for
  ``colmap model_aligner --ref_images_path colmap_priors.txt --ref_is_gps 0`` (OpenMVG: the same
  positions go into ``openMVG_main_SfMInit_ImageListing`` via EXIF, or ``-P`` with ``geo.txt`` data).

>>> tag = Geotag(photo_id="w1", image_number=1, file_name="IMG_0001.JPG", flight=1, utc="2026-01-01T00:00:00Z",
...              latitude_deg=47.0, longitude_deg=8.0, altitude_amsl_m=510.0, relative_altitude_m=20.0,
...              camera_yaw_deg=90.0, camera_pitch_deg=-10.0, camera_roll_deg=0.0)
>>> geo_txt_lines([tag])
['EPSG:4326', 'IMG_0001.JPG 8.000000000 47.000000000 510.000 90.00 -10.00 0.00']
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

from missions.geodesy import LocalFrame, distance_m
from missions.geotag import Geotag
from missions.model import Survey

__all__ = [
    "capture_fields",
    "export_all",
    "geo_txt_lines",
    "quaternion_to_euler_deg",
    "write_colmap_priors",
    "write_csv",
    "write_geo_txt",
]


def quaternion_to_euler_deg(q: Sequence[float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in degrees of a MAVLink quaternion (w, x, y, z), yaw in [0, 360)."""
    w, x, y, z = (float(v) for v in q)
    roll = math.degrees(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
    pitch = math.degrees(math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))
    yaw = math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))) % 360.0
    return roll, pitch, yaw


def image_top_heading_deg(q: Sequence[float]) -> float:
    """Compass heading of the image's top edge for a MAVLink attitude quaternion (w, x, y, z).

    Well defined at nadir, where Euler yaw and roll are not (gimbal lock): the camera's up
    axis (body -z) rotated into NED points along the heading the photo was taken with.

    >>> round(image_top_heading_deg([0.7071068, 0.0, -0.7071068, 0.0]))  # nadir, facing north
    0
    """
    w, x, y, z = (float(v) for v in q)
    north = -2.0 * (x * z + w * y)
    east = -2.0 * (y * z - w * x)
    return math.degrees(math.atan2(east, north)) % 360.0


def angle_diff_deg(a: float, b: float) -> float:
    """Signed smallest difference a - b in (-180, 180]."""
    d = (a - b + 180.0) % 360.0 - 180.0
    return 180.0 if d == -180.0 else d


def capture_fields(fields: dict[str, object]) -> dict[str, float | str | None]:
    """Plain units from a CAMERA_IMAGE_CAPTURED message's fields (degE7 -> deg, mm -> m)."""

    def num(key: str) -> float:
        value = fields.get(key, 0)
        return float(value) if isinstance(value, int | float) else 0.0

    url = fields.get("file_url")
    return {
        "latitude_deg": num("lat") / 1e7,
        "longitude_deg": num("lon") / 1e7,
        "altitude_amsl_m": num("alt") / 1000.0,
        "relative_altitude_m": num("relative_alt") / 1000.0,
        "time_utc_us": num("time_utc"),
        "image_index": num("image_index"),
        "capture_result": num("capture_result"),
        "file_url": url if isinstance(url, str) and url else None,
    }


def planned_error(
    tag: tuple[float, float, float], planned: tuple[float, float, float]
) -> tuple[float, float]:
    """Horizontal (geodesic) and vertical error of a capture (lat, lon, rel alt) against its plan."""
    horizontal = distance_m(tag[0], tag[1], planned[0], planned[1])
    return horizontal, tag[2] - planned[2]


def local_position(survey: Survey, lat: float, lon: float, rel_alt: float) -> tuple[float, float, float]:
    """The capture position in the survey's local ENU frame."""
    frame = LocalFrame(survey.origin.latitude_deg, survey.origin.longitude_deg, survey.origin.altitude_amsl_m)
    x, y = frame.to_local(lat, lon)
    return float(x), float(y), rel_alt + survey.takeoff.z_m


def geo_txt_lines(tags: Sequence[Geotag]) -> list[str]:
    """The lines of an OpenDroneMap ``geo.txt`` (projection first)."""
    lines = ["EPSG:4326"]
    for tag in tags:
        lines.append(
            f"{tag.file_name} {tag.longitude_deg:.9f} {tag.latitude_deg:.9f} {tag.altitude_amsl_m:.3f} "
            f"{tag.camera_yaw_deg:.2f} {tag.camera_pitch_deg:.2f} {tag.camera_roll_deg:.2f}"
        )
    return lines


def write_geo_txt(tags: Sequence[Geotag], path: Path) -> Path:
    """Write ``geo.txt`` atomically (a reader never sees half a file)."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text("\n".join(geo_txt_lines(tags)) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


def write_csv(tags: Sequence[Geotag], path: Path) -> Path:
    """Every field of every geotag as CSV."""
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(Geotag.model_fields))
        writer.writeheader()
        for tag in tags:
            writer.writerow(tag.model_dump())
    tmp.replace(path)
    return path


def write_colmap_priors(tags: Sequence[Geotag], path: Path) -> Path:
    """``image x y z`` local ENU metres, the reference file of ``colmap model_aligner``."""
    rows = [f"{t.file_name} {t.x_m:.3f} {t.y_m:.3f} {t.z_m:.3f}" for t in tags if t.x_m is not None]
    tmp = path.with_suffix(".tmp")
    tmp.write_text("\n".join(rows) + ("\n" if rows else ""), encoding="utf-8")
    tmp.replace(path)
    return path


def export_all(tags: Sequence[Geotag], run_dir: Path) -> dict[str, Path]:
    """geo.txt, geotags.csv and colmap_priors.txt in ``run_dir``."""
    return {
        "geo.txt": write_geo_txt(tags, run_dir / "geo.txt"),
        "geotags.csv": write_csv(tags, run_dir / "geotags.csv"),
        "colmap_priors.txt": write_colmap_priors(tags, run_dir / "colmap_priors.txt"),
    }
