"""Measure a reconstruction against the ground truth: registration, camera error, accuracy, completeness.

* **registered**: photos in any aligned model / photos taken; the models' sizes say whether
  the survey came out as one piece (a roof grid that never joins the walls makes two).
* **camera error**: distance of each registered camera centre from where the photo was really
  taken, after the model is registered to the true camera positions (the shape's error), and the
  georeferencing error, after its alignment to the priors (what a user without ground control
  gets: the priors' error shows here).
* **accuracy** (the paper's measure): distance of each reconstructed point of the building
  (inside its bounding box grown by ``ACCURACY_MARGIN_M``) to the nearest true surface of the
  scene; mean, RMS, 90th and 95th percentile, plus robust figures (the median, and the RMS over points
  seen in at least 3 photos), because a few two-view points far off drive the RMS; and the same
  broken down by each point's triangulation angle (``TRIANGULATION_BANDS_DEG``): points seen
  only from photos close together (turned in place) are the error's usual source.
* **completeness**: the share of wall and roof samples (every 0.25 m, see ``reconstruction.truth``)
  with a reconstructed point within each of ``COMPLETENESS_TOLERANCES_M`` (0.05 / 0.1 / 0.2 /
  0.5 m, the thresholds of UrbanScene3D-style benchmarks), walls, roofs and all, per level; and
  the mean distance from the samples to the nearest reconstructed point (the other side of the
  Hausdorff distance: what is *missing* counts here, which point accuracy alone never shows;
  a sample farther than ``SURFACE_DISTANCE_CAP_M`` counts as that far).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import trimesh
from scipy.spatial import cKDTree

from reconstruction.sfm import SfmModel
from reconstruction.truth import GroundTruth

__all__ = [
    "ACCURACY_MARGIN_M",
    "COMPLETENESS_TOLERANCES_M",
    "COMPLETENESS_TOLERANCE_M",
    "SURFACE_DISTANCE_CAP_M",
    "TRIANGULATION_BANDS_DEG",
    "Accuracy",
    "BandAccuracy",
    "Completeness",
    "accuracy",
    "camera_errors",
    "completeness",
]

FloatArray = npt.NDArray[np.float64]

COMPLETENESS_TOLERANCE_M = 0.2  # the headline tolerance: a sample is reached by a point this close
COMPLETENESS_TOLERANCES_M = (0.05, 0.1, 0.2, 0.5)
ACCURACY_MARGIN_M = 1.0  # points this far outside the building's box are not the building's
MIN_TRACK_ROBUST = 3
SURFACE_DISTANCE_CAP_M = 5.0  # a surface with no point near it counts this far, so one gap cannot dominate
# triangulation-angle bands (deg): under 5 and 5-10 are weak (Smith et al. 2018 centre their
# triangulation score on 11.25 deg), 10-20 fair, 20 and over good
TRIANGULATION_BANDS_DEG = (0.0, 5.0, 10.0, 20.0, 180.0)


@dataclass(frozen=True)
class BandAccuracy:
    """The accuracy of the points whose widest triangulation angle is in [lo_deg, hi_deg)."""

    lo_deg: float
    hi_deg: float
    points: int
    share: float  # of the building's points
    median_m: float
    p90_m: float


@dataclass(frozen=True)
class Accuracy:
    """Distances of reconstructed building points to the true surface, in metres (NaN: no points)."""

    points: int
    mean_m: float
    rms_m: float
    p90_m: float
    p95_m: float
    median_m: float
    rms_3view_m: float
    points_3view: int
    by_triangulation: tuple[BandAccuracy, ...]


@dataclass(frozen=True)
class Completeness:
    """Shares of wall and roof samples reached within ``tolerance_m``, overall and per level (NaN
    where a level has none)."""

    tolerance_m: float
    overall: float
    wall: float
    roof: float
    per_level_wall: tuple[float, ...]
    per_level_roof: tuple[float, ...]
    surface_distance_mean_m: float  # samples to the nearest point, capped at SURFACE_DISTANCE_CAP_M


def camera_errors(
    models: Sequence[SfmModel], truth_positions: dict[str, FloatArray], *, georeferenced: bool = False
) -> FloatArray:
    """Distance of every registered, aligned camera centre from its true position (``georeferenced``:
    in the frame the priors gave, where that alignment worked)."""
    errors = []
    for m in models:
        if not (m.aligned and m.image_names):
            continue
        centres = m.georeferenced_centres if georeferenced else m.camera_centres
        true = np.array([truth_positions[n] for n in m.image_names])
        distance = np.linalg.norm(centres - true, axis=1)
        errors.append(distance[np.isfinite(distance)])
    return np.concatenate(errors) if errors else np.zeros(0)


def _aligned_points(models: Sequence[SfmModel]) -> tuple[FloatArray, npt.NDArray[np.int64], FloatArray]:
    """The aligned models' points, their track lengths and their triangulation angles."""
    aligned = [m for m in models if m.aligned]
    if not aligned:
        return np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0)
    return (
        np.concatenate([m.points for m in aligned]),
        np.concatenate([m.track_lengths for m in aligned]),
        np.concatenate([m.triangulation_deg for m in aligned]),
    )


def _bands(distance: FloatArray, angles: FloatArray) -> tuple[BandAccuracy, ...]:
    """The accuracy per triangulation band (NaN figures where a band has no point)."""
    edges = TRIANGULATION_BANDS_DEG
    band = np.clip(np.searchsorted(edges, angles, side="right") - 1, 0, len(edges) - 2)  # the top takes 180
    out = []
    for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        d = distance[band == i]
        _, _, p90, _, median = _nan_stats(d)
        share = len(d) / len(distance) if len(distance) else float("nan")
        out.append(BandAccuracy(lo, hi, len(d), share, median, p90))
    return tuple(out)


def _nan_stats(values: FloatArray) -> tuple[float, float, float, float, float]:
    """Mean, RMS, p90, p95 and median (NaN without values)."""
    if len(values) == 0:
        return (float("nan"),) * 5
    return (
        float(values.mean()),
        float(np.sqrt((values**2).mean())),
        float(np.percentile(values, 90)),
        float(np.percentile(values, 95)),
        float(np.median(values)),
    )


def accuracy(models: Sequence[SfmModel], truth: GroundTruth) -> Accuracy:
    """Point-to-surface distances of the building's reconstructed points."""
    points, tracks, angles = _aligned_points(models)
    low, high = truth.building_bounds[0] - ACCURACY_MARGIN_M, truth.building_bounds[1] + ACCURACY_MARGIN_M
    inside = np.all((points >= low) & (points <= high), axis=1)
    points, tracks, angles = points[inside], tracks[inside], angles[inside]
    if len(points):
        _, distance, _ = trimesh.proximity.closest_point(truth.scene_mesh, points)  # type: ignore[no-untyped-call]
        distance = np.asarray(distance, dtype=float)
    else:
        distance = np.zeros(0)
    mean, rms, p90, p95, median = _nan_stats(distance)
    robust = distance[tracks >= MIN_TRACK_ROBUST]
    rms3 = float(np.sqrt((robust**2).mean())) if len(robust) else float("nan")
    return Accuracy(len(distance), mean, rms, p90, p95, median, rms3, len(robust), _bands(distance, angles))


def _share(mask: npt.NDArray[np.bool_], reached: npt.NDArray[np.bool_]) -> float:
    count = int(mask.sum())
    return float(reached[mask].sum()) / count if count else float("nan")


def completeness(
    models: Sequence[SfmModel],
    truth: GroundTruth,
    tolerances_m: Sequence[float] = COMPLETENESS_TOLERANCES_M,
) -> tuple[Completeness, ...]:
    """Which wall and roof samples have a reconstructed point within each of ``tolerances_m``."""
    samples = truth.samples
    points, _, _ = _aligned_points(models)
    if len(points):
        distance, _ = cKDTree(points).query(samples.points, distance_upper_bound=SURFACE_DISTANCE_CAP_M)
        distance = np.minimum(distance, SURFACE_DISTANCE_CAP_M)
    else:
        distance = np.full(len(samples.points), SURFACE_DISTANCE_CAP_M)
    wall, roof = ~samples.is_roof, samples.is_roof
    levels = range(len(truth.level_names))
    mean = float(distance.mean()) if len(distance) else float("nan")
    out = []
    for tolerance in tolerances_m:
        reached = distance <= tolerance
        out.append(
            Completeness(
                tolerance_m=float(tolerance),
                overall=_share(np.ones_like(reached), reached),
                wall=_share(wall, reached),
                roof=_share(roof, reached),
                per_level_wall=tuple(_share(wall & (samples.level == i), reached) for i in levels),
                per_level_roof=tuple(_share(roof & (samples.level == i), reached) for i in levels),
                surface_distance_mean_m=mean,
            )
        )
    return tuple(out)
