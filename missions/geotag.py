"""The geotag record: one confirmed photo, where and how it was taken, and how far off its plan.

The executor builds it from CAMERA_IMAGE_CAPTURED and keeps it in its journal; the dataset
hand-over reads it back from that file. One model, so that the two cannot drift apart.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict

__all__ = ["Geotag"]


class Geotag(BaseModel):
    """One photo's record: what the executor writes to its journal and publishes over MQTT, and what
    the dataset hand-over reads back (the journal is the file between the two)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    photo_id: str
    image_number: int  # the journal's running number (unique per run)
    file_name: str
    # the camera's own image index (CAMERA_IMAGE_CAPTURED.image_index, 0-based); None when unknown
    image_index: int | None = None
    # file_name is the one the camera reported (CAMERA_IMAGE_CAPTURED.file_url); None in a journal
    # written before the field existed
    named_by_camera: bool | None = None
    flight: int
    utc: str
    latitude_deg: float
    longitude_deg: float
    altitude_amsl_m: float
    relative_altitude_m: float
    camera_yaw_deg: float
    camera_pitch_deg: float
    camera_roll_deg: float
    vehicle_heading_deg: float | None = None
    source: Literal["camera", "telemetry"] = "camera"
    mission_id: str | None = None
    planned_latitude_deg: float | None = None
    planned_longitude_deg: float | None = None
    planned_relative_altitude_m: float | None = None
    planned_altitude_amsl_m: float | None = None  # the plan's frame: take-off AMSL + relative
    planned_heading_deg: float | None = None
    planned_gimbal_pitch_deg: float | None = None
    error_horizontal_m: float | None = None
    error_vertical_m: float | None = None  # AMSL: altitude_amsl_m - planned_altitude_amsl_m
    error_3d_m: float | None = None
    error_heading_deg: float | None = None
    error_gimbal_pitch_deg: float | None = None
    x_m: float | None = None
    y_m: float | None = None
    z_m: float | None = None

    @property
    def camera_named(self) -> bool:
        """True when the file name came from the camera, not the executor's placeholder
        ``IMG_<image_number:04d>.JPG`` (the record says so; an older one only by another name)."""
        if self.named_by_camera is not None:
            return self.named_by_camera
        return self.file_name != f"IMG_{self.image_number:04d}.JPG"
