"""Write each photo's geotag into the image file itself, with exiftool: EXIF GPS and DJI-style XMP angles.

Why these tags: OpenDroneMap, Pix4D, Metashape and RealityCapture read the position from EXIF
GPS and the camera's attitude from DJI's XMP namespace (``drone-dji``): ``GimbalYawDegree``,
``GimbalPitchDegree`` (0 horizontal, -90 nadir), ``GimbalRollDegree``, ``FlightYawDegree`` (the
vehicle's heading) and ``RelativeAltitude`` (above take-off). DJI writes yaw in [-180, 180].

Tags are written only into the project's copies (``-overwrite_original`` on the copy, so
exiftool leaves no ``_original`` files); the card's files are never opened for writing.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from dataset.card import ExiftoolError, exiftool_helper
from missions.geotag import Geotag

__all__ = ["dji_degrees", "geotag_fields", "write_tags"]


def dji_degrees(compass_deg: float) -> float:
    """A compass angle in DJI's range [-180, 180).

    >>> dji_degrees(270.0), dji_degrees(90.0), dji_degrees(180.0)
    (-90.0, 90.0, -180.0)
    """
    return (compass_deg + 180.0) % 360.0 - 180.0


def geotag_fields(tag: Geotag) -> dict[str, str]:
    """The exiftool assignments of one geotag (values as text, exactly as written)."""
    lat, lon, alt = tag.latitude_deg, tag.longitude_deg, tag.altitude_amsl_m
    heading = tag.vehicle_heading_deg if tag.vehicle_heading_deg is not None else tag.camera_yaw_deg
    return {
        "EXIF:GPSLatitude": f"{abs(lat):.9f}",
        "EXIF:GPSLatitudeRef": "N" if lat >= 0 else "S",
        "EXIF:GPSLongitude": f"{abs(lon):.9f}",
        "EXIF:GPSLongitudeRef": "E" if lon >= 0 else "W",
        "EXIF:GPSAltitude": f"{abs(alt):.3f}",
        "EXIF:GPSAltitudeRef": "0" if alt >= 0 else "1",
        "EXIF:GPSMapDatum": "WGS-84",
        "XMP-drone-dji:AbsoluteAltitude": f"{alt:+.3f}",
        "XMP-drone-dji:RelativeAltitude": f"{tag.relative_altitude_m:+.3f}",
        "XMP-drone-dji:GimbalYawDegree": f"{dji_degrees(tag.camera_yaw_deg):+.2f}",
        "XMP-drone-dji:GimbalPitchDegree": f"{tag.camera_pitch_deg:+.2f}",
        "XMP-drone-dji:GimbalRollDegree": f"{tag.camera_roll_deg:+.2f}",
        "XMP-drone-dji:FlightYawDegree": f"{dji_degrees(heading):+.2f}",
    }


def write_tags(pairs: Sequence[tuple[Path, Geotag]]) -> None:
    """Write each geotag into its file (one exiftool process for all)."""
    import exiftool.exceptions

    helper = exiftool_helper()
    try:
        for path, tag in pairs:
            try:
                helper.set_tags([str(path)], geotag_fields(tag), params=["-overwrite_original"])
            except exiftool.exceptions.ExifToolException as exc:
                said = (getattr(exc, "stderr", "") or "").strip().splitlines()
                why = said[0] if said else str(exc)
                raise ExiftoolError(f"exiftool could not write the tags: {why}", source=str(path)) from exc
    finally:
        helper.terminate()
