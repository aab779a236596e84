"""The reconstruction check's report: what ``reconstruct --json`` prints and ``reconstruction.json`` holds.

A pydantic model because it crosses a file and a pipe. Shares are in [0, 1]; lengths in metres;
a figure that cannot be measured (no registered photo, no point on the building) is ``null``.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["LevelCompleteness", "ReconstructionReport"]


class LevelCompleteness(BaseModel):
    """Completeness of one level's walls and roof (``null`` where the level has none to see)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str
    wall: float | None
    roof: float | None


class ReconstructionReport(BaseModel):
    """Every figure of one reconstruction check."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    site: str
    poses: str = Field(description="planned (the survey's poses) or flown (a run's geotags)")
    photos: int
    image_width_px: int
    image_height_px: int
    registered: float = Field(description="share of the photos registered in an aligned model")
    registered_photos: int
    models: int = Field(description="how many separate models the SfM made")
    model_sizes: list[int] = Field(description="registered photos per model, largest first")
    camera_error_median_m: float | None
    camera_error_max_m: float | None
    points: int = Field(description="reconstructed points on or near the building")
    accuracy_mean_m: float | None = Field(description="mean distance of those points to the true surface")
    accuracy_rms_m: float | None
    accuracy_p95_m: float | None
    accuracy_median_m: float | None = Field(description="robust: the median distance")
    accuracy_rms_3view_m: float | None = Field(description="robust: RMS over points seen in >= 3 photos")
    points_3view: int
    completeness: float = Field(
        description="share of wall and roof samples with a point within the tolerance"
    )
    completeness_wall: float | None
    completeness_roof: float | None
    completeness_tolerance_m: float
    surface_distance_mean_m: float | None = Field(
        description="mean distance from the true wall and roof to the nearest point (capped at 5 m): "
        "the missing side of the Hausdorff distance"
    )
    sample_spacing_m: float
    levels: list[LevelCompleteness]
    times_s: dict[str, float]
