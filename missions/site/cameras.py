"""Cameras of a site file: presets from the makers' data sheets, or given by fields of view or sensor.

>>> camera = CameraSpec(preset="dji-phantom-4-pro").to_camera()
>>> round(camera.hfov_deg, 1), round(camera.vfov_deg, 1), camera.image_width_px
(73.7, 53.1, 5472)
"""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from missions.model import Camera

__all__ = ["CAMERA_PRESETS", "CameraPreset", "CameraSpec"]


class CameraPreset(BaseModel):
    """A known camera: sensor size, focal length and image size (all from the makers' data sheets)."""

    model_config = ConfigDict(frozen=True)

    sensor_width_mm: float
    sensor_height_mm: float
    focal_length_mm: float
    image_width_px: int
    image_height_px: int


CAMERA_PRESETS: dict[str, CameraPreset] = {
    "dji-phantom-4-pro": CameraPreset(
        sensor_width_mm=13.2,
        sensor_height_mm=8.8,
        focal_length_mm=8.8,
        image_width_px=5472,
        image_height_px=3648,
    ),
    "dji-mavic-3": CameraPreset(
        sensor_width_mm=17.3,
        sensor_height_mm=13.0,
        focal_length_mm=12.3,
        image_width_px=5280,
        image_height_px=3956,
    ),
}


def _fov_deg(size_mm: float, focal_mm: float) -> float:
    return math.degrees(2.0 * math.atan(size_mm / (2.0 * focal_mm)))


class CameraSpec(BaseModel):
    """A camera given by preset name, by fields of view, or by sensor + focal length + image size."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    preset: str | None = None
    name: str | None = None
    hfov_deg: float | None = Field(default=None, gt=1.0, lt=179.0)
    vfov_deg: float | None = Field(default=None, gt=1.0, lt=179.0)
    sensor_width_mm: float | None = Field(default=None, gt=0.0)
    sensor_height_mm: float | None = Field(default=None, gt=0.0)
    focal_length_mm: float | None = Field(default=None, gt=0.0)
    image_width_px: int | None = Field(default=None, gt=0)
    image_height_px: int | None = Field(default=None, gt=0)

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, value: str | None) -> str | None:
        if value is not None and value.lower() not in CAMERA_PRESETS:
            raise ValueError(
                f"unknown camera preset {value!r}; valid presets: {', '.join(sorted(CAMERA_PRESETS))}"
            )
        return None if value is None else value.lower()

    @model_validator(mode="after")
    def _complete(self) -> CameraSpec:
        if self.preset is not None:
            return self
        has_fov = self.hfov_deg is not None and self.vfov_deg is not None
        has_sensor = None not in (self.sensor_width_mm, self.sensor_height_mm, self.focal_length_mm)
        if not (has_fov or has_sensor):
            raise ValueError(
                "give a preset, or hfov_deg and vfov_deg, or sensor_width_mm, sensor_height_mm and focal_length_mm"
            )
        return self

    def to_camera(self) -> Camera:
        """The model's Camera with fields of view computed from the sensor when needed."""
        fields: dict[str, Any] = self.model_dump(exclude={"preset", "name"}, exclude_none=True)
        if self.preset is not None:
            fields = {**CAMERA_PRESETS[self.preset].model_dump(), **fields}
        if "hfov_deg" not in fields:
            fields["hfov_deg"] = _fov_deg(fields["sensor_width_mm"], fields["focal_length_mm"])
        if "vfov_deg" not in fields:
            fields["vfov_deg"] = _fov_deg(fields["sensor_height_mm"], fields["focal_length_mm"])
        return Camera(name=self.name or self.preset or "custom", **fields)
