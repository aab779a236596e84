"""The reconstruction check's report: what ``reconstruct --json`` prints and ``reconstruction.json`` holds.

A pydantic model because it crosses a file and a pipe. Shares are in [0, 1]; lengths in metres;
a figure that cannot be measured (no registered photo, no point on the building) is ``null``.

One report holds what the photos were (how many, from which poses, how they were rendered and
how far the priors were off) and one ``MappingFigures`` per mapping run on them: ``mapper`` (the
position priors inside the mapper) and/or ``none`` (the mapper without priors; they only chose
the pairs and aligned the result). ``report.figures(mode)`` picks one.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "CompletenessFigures",
    "LevelCompleteness",
    "MappingFigures",
    "ReconstructionReport",
    "RenderSettings",
    "TriangulationBand",
]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class LevelCompleteness(_Frozen):
    """Completeness of one level's walls and roof (``null`` where the level has none to see)."""

    name: str
    wall: float | None
    roof: float | None


class CompletenessFigures(_Frozen):
    """Shares of the surface samples with a reconstructed point within ``tolerance_m``."""

    tolerance_m: float
    all: float
    walls: float | None
    roofs: float | None
    levels: list[LevelCompleteness]


class TriangulationBand(_Frozen):
    """The accuracy of the points whose widest triangulation angle is in [lo_deg, hi_deg)."""

    lo_deg: float
    hi_deg: float
    points: int
    share: float | None = Field(description="of the building's points")
    accuracy_median_m: float | None
    accuracy_p90_m: float | None


class MappingFigures(_Frozen):
    """The figures of one mapping of the photos."""

    priors: str = Field(description="mapper: priors in the mapper; none: pairing and alignment only")
    registered: float = Field(description="share of the photos registered in an aligned model")
    registered_photos: int
    models: int = Field(description="how many separate models the SfM made")
    model_sizes: list[int] = Field(description="registered photos per model, largest first")
    camera_error_median_m: float | None = Field(
        description="registered camera centre vs its TRUE position, the model registered to the truth"
    )
    camera_error_p90_m: float | None
    camera_error_max_m: float | None
    georeference_error_median_m: float | None = Field(
        description="camera centre vs its TRUE position with the model aligned to the priors only"
    )
    georeference_error_p90_m: float | None
    points: int = Field(description="reconstructed points on or near the building")
    accuracy_mean_m: float | None = Field(description="distance of those points to the true surface")
    accuracy_median_m: float | None
    accuracy_p90_m: float | None
    accuracy_p95_m: float | None
    accuracy_rms_m: float | None
    accuracy_rms_3view_m: float | None = Field(description="RMS over points seen in >= 3 photos")
    points_3view: int
    accuracy_by_triangulation: list[TriangulationBand] = Field(
        default_factory=list,
        description="the accuracy by each point's widest angle between two of its views (reports "
        "before 2026-12-25 have none)",
    )
    completeness: list[CompletenessFigures] = Field(description="at 0.05, 0.1, 0.2 and 0.5 m")
    surface_distance_mean_m: float | None = Field(
        description="mean distance from the true wall and roof to the nearest point (capped at 5 m): "
        "the missing side of the Hausdorff distance"
    )

    def at(self, tolerance_m: float) -> CompletenessFigures:
        """The completeness within ``tolerance_m`` (one of the tolerances measured)."""
        for figures in self.completeness:
            if abs(figures.tolerance_m - tolerance_m) < 1e-9:
                return figures
        raise KeyError(f"no completeness measured at {tolerance_m} m")


class RenderSettings(_Frozen):
    """How the photos were made and how wrong their priors were (so a report can be repeated)."""

    mode: str = Field(description="realistic or ideal")
    true_poses: str = Field(
        description="where the photos were rendered from: truth-log (the simulator's), "
        "planned+error, flown+error (a run without a truth log), planned or flown (ideal)"
    )
    texture: str
    sun: bool
    sensor_noise_dn: float
    execution_error_m: tuple[float, float] = Field(description="1-sigma horizontal, vertical (0: none)")
    execution_error_deg: tuple[float, float] = Field(description="1-sigma yaw, pitch")
    gnss_error_m: tuple[float, float] = Field(description="priors' 1-sigma horizontal, vertical")
    prior_error_median_m: float = Field(description="measured: priors vs true positions, median")
    seed: int


class ReconstructionReport(_Frozen):
    """Every figure of one reconstruction check."""

    site: str
    poses: str = Field(description="planned (the survey's poses) or flown (a run's geotags)")
    photos: int
    image_width_px: int
    image_height_px: int
    sift_features: int = Field(description="SIFT features kept per photo (the pipeline's budget)")
    settings: RenderSettings
    sample_spacing_m: float
    results: list[MappingFigures] = Field(description="one per mapping (priors mapper / none)")
    notes: list[str] = Field(default_factory=list)
    times_s: dict[str, float]

    def figures(self, priors: str | None = None) -> MappingFigures:
        """The figures of the mapping with ``priors`` (default: the first one run)."""
        for result in self.results:
            if priors is None or result.priors == priors:
                return result
        raise KeyError(f"no mapping with priors {priors!r} in this report")
