"""OpenDroneMap's project files: ``geo.txt`` with the real image names, and ``image_groups.txt``.

``geo.txt`` (ODM's ``--geo`` file): the projection on the first line (``EPSG:4326``), then one
line per image ``name lon lat alt yaw pitch roll horizontal_accuracy vertical_accuracy``,
altitude AMSL in metres, angles in degrees (pitch -90 = nadir, as ODM reads DJI's), accuracies
in metres. ``image_groups.txt`` (ODM's split-merge groups): ``name group``, one group per
flight, so a flight flown in different light or after a battery swap stays together.

>>> from missions.geotag import Geotag
>>> tag = Geotag(photo_id="w1", image_number=1, file_name="IMG_00001.jpg", flight=2,
...     utc="2026-01-01T00:00:00Z", latitude_deg=47.0, longitude_deg=8.0, altitude_amsl_m=510.0,
...     relative_altitude_m=20.0, camera_yaw_deg=90.0, camera_pitch_deg=-10.0, camera_roll_deg=0.0)
>>> geo_txt_lines([("DJI_0042.JPG", tag)], accuracy_m=2.0)
['EPSG:4326', 'DJI_0042.JPG 8.000000000 47.000000000 510.000 90.00 -10.00 0.00 2.00 2.00']
>>> image_groups_lines([("DJI_0042.JPG", tag)])
['DJI_0042.JPG flight-02']
"""

from __future__ import annotations

from collections.abc import Sequence

from missions.geotag import Geotag

__all__ = ["geo_txt_lines", "group_name", "image_groups_lines"]


def group_name(flight: int) -> str:
    """The image group of a flight."""
    return f"flight-{flight:02d}"


def geo_txt_lines(pairs: Sequence[tuple[str, Geotag]], *, accuracy_m: float) -> list[str]:
    """The lines of ``geo.txt`` for (image name, geotag) pairs, projection first."""
    lines = ["EPSG:4326"]
    for name, tag in pairs:
        lines.append(
            f"{name} {tag.longitude_deg:.9f} {tag.latitude_deg:.9f} {tag.altitude_amsl_m:.3f} "
            f"{tag.camera_yaw_deg:.2f} {tag.camera_pitch_deg:.2f} {tag.camera_roll_deg:.2f} "
            f"{accuracy_m:.2f} {accuracy_m:.2f}"
        )
    return lines


def image_groups_lines(pairs: Sequence[tuple[str, Geotag]]) -> list[str]:
    """The lines of ``image_groups.txt``: each image's flight."""
    return [f"{name} {group_name(tag.flight)}" for name, tag in pairs]
