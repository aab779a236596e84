"""Structure from Motion with pycolmap on the CPU: SIFT, spatial pairs from the geotags, incremental mapping.

The settings are the ones measured fast enough on two shared cores (docs/reconstruction.md):

* SIFT at ``first_octave = 0`` (the default -1 doubles the image first and is 2-3x slower; the
  rendered photos are sharp, so the finest octave adds little);
* pairs from the position priors (``match_spatial``, ``SPATIAL_NEIGHBOURS`` nearest within
  ``SPATIAL_MAX_DISTANCE_M``), never exhaustive: exhaustive grows with the square of the photos;
* the intrinsics fixed (the photos are rendered with a known pinhole), lighter local and global
  bundle adjustment;
* with ``priors="mapper"`` the position priors also enter the mapper (``use_prior_position``,
  robust loss), as with RTK or a GNSS-aware pipeline; with ``"none"`` the mapper never sees them
  (they choose the pairs and align the result afterwards), as COLMAP/ODM users without RTK work.
  One feature extraction and one matching serve every mapping asked for.

Every model the mapper makes is kept: how many there are, and how big, is one of the measures.
Each is aligned to the priors afterwards (a RANSAC similarity from camera centres, its threshold
grown with the priors' error).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from dataset.colmap import write_pose_priors
from missions.errors import ArchcaptureError
from reconstruction.render import Intrinsics

__all__ = [
    "SPATIAL_MAX_DISTANCE_M",
    "SPATIAL_NEIGHBOURS",
    "SfmError",
    "SfmModel",
    "SfmSettings",
    "run_sfm",
    "widest_angles_deg",
]

FloatArray = npt.NDArray[np.float64]

SPATIAL_NEIGHBOURS = 10
SPATIAL_MAX_DISTANCE_M = 40.0
PRIOR_STDDEV_M = 0.5  # position prior uncertainty given to the mapper when the priors are exact
ALIGN_MIN_ERROR_M = 1.0  # the alignment's RANSAC threshold at least, else 2.5 sigma of the priors


class SfmError(ArchcaptureError):
    """pycolmap failed on the photos (not bad user input): exit 1."""


@dataclass(frozen=True)
class SfmSettings:
    """The knobs of one SfM run (defaults: the measured ones)."""

    first_octave: int = 0
    max_num_features: int = 4096
    guided_matching: bool = False
    neighbours: int = SPATIAL_NEIGHBOURS
    max_distance_m: float = SPATIAL_MAX_DISTANCE_M
    threads: int = max(1, min(2, os.cpu_count() or 1))
    seed: int = 0
    prior_stddev_m: float = PRIOR_STDDEV_M  # what the mapper is told of the priors' error


@dataclass(frozen=True)
class SfmModel:
    """One reconstructed model: registered photos with their camera centres, and the sparse points.

    Two frames: ``georeferenced_centres`` are the camera centres after the similarity to the
    position priors (what a user without ground control gets); ``camera_centres`` and ``points``
    are in the frame of the reference positions when given (the true poses: the model registered
    to the truth before its shape is measured, as benchmarks do), else the priors' frame.
    """

    image_names: tuple[str, ...]
    camera_centres: FloatArray  # (M, 3), in the measuring frame
    points: FloatArray  # (P, 3), in the measuring frame
    track_lengths: npt.NDArray[np.int64]  # (P,) views per point
    triangulation_deg: FloatArray  # (P,) the widest angle between two of a point's views
    aligned: bool  # False: fewer than 3 photos could be aligned, left in its own frame
    georeferenced_centres: FloatArray  # (M, 3) after alignment to the priors (NaN: that failed)


def _pycolmap() -> Any:
    import pycolmap

    return pycolmap


def _extract(database: Path, images: Path, names: Sequence[str], k: Intrinsics, s: SfmSettings) -> None:
    pycolmap = _pycolmap()
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    reader.camera_params = f"{k.fx},{k.fy},{k.cx},{k.cy}"
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = s.threads
    extraction.sift.first_octave = s.first_octave
    extraction.sift.max_num_features = s.max_num_features
    pycolmap.extract_features(
        str(database),
        str(images),
        image_names=list(names),
        camera_mode=pycolmap.CameraMode.SINGLE,
        reader_options=reader,
        extraction_options=extraction,
        device=pycolmap.Device.cpu,
    )


def _match(database: Path, s: SfmSettings) -> None:
    pycolmap = _pycolmap()
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = s.threads
    matching.guided_matching = s.guided_matching
    pairing = pycolmap.SpatialPairingOptions()
    pairing.max_num_neighbors = s.neighbours
    pairing.max_distance = s.max_distance_m
    pairing.ignore_z = False
    pairing.num_threads = s.threads
    pycolmap.match_spatial(
        str(database), matching_options=matching, pairing_options=pairing, device=pycolmap.Device.cpu
    )


def _mapper_options(s: SfmSettings, use_priors: bool) -> Any:
    pycolmap = _pycolmap()
    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads = s.threads
    options.random_seed = s.seed
    options.ba_refine_focal_length = False
    options.ba_refine_principal_point = False
    options.ba_refine_extra_params = False
    options.ba_local_max_num_iterations = 15
    options.ba_global_max_num_iterations = 30
    options.ba_global_max_refinements = 2
    options.ba_global_frames_ratio = 1.3
    options.ba_global_points_ratio = 1.3
    options.min_model_size = 3
    options.use_prior_position = use_priors
    options.use_robust_loss_on_prior_position = use_priors
    options.extract_colors = False
    return options


def _align(reconstruction: Any, by_name: dict[str, FloatArray], max_error_m: float) -> bool:
    """Move ``reconstruction`` by the RANSAC similarity that best puts its cameras at ``by_name``."""
    pycolmap = _pycolmap()
    known = [img.name for img in reconstruction.images.values() if img.has_pose and img.name in by_name]
    if len(known) < 3:
        return False
    ransac = pycolmap.RANSACOptions()
    ransac.max_error = max_error_m
    sim = pycolmap.align_reconstruction_to_locations(
        reconstruction, known, np.array([by_name[n] for n in known]), 3, ransac
    )
    if sim is None:
        return False
    reconstruction.transform(sim)
    return True


def _centres(reconstruction: Any) -> FloatArray:
    images = [img for img in reconstruction.images.values() if img.has_pose]
    return np.array([img.projection_center() for img in images], dtype=float).reshape(-1, 3)


def _model(
    reconstruction: Any,
    names: Sequence[str],
    positions: FloatArray,
    max_error_m: float,
    reference: FloatArray | None,
) -> SfmModel:
    """Align one pycolmap model to the priors, then (for measuring) to the reference, and read it out."""
    geo = _align(reconstruction, dict(zip(names, positions, strict=True)), max_error_m)
    geo_centres = _centres(reconstruction) if geo else np.full((len(_centres(reconstruction)), 3), np.nan)
    aligned = geo
    if reference is not None:
        aligned = _align(reconstruction, dict(zip(names, reference, strict=True)), ALIGN_MIN_ERROR_M) or geo
    images = [img for img in reconstruction.images.values() if img.has_pose]
    points = reconstruction.points3D.values()
    xyz = np.array([p.xyz for p in points], dtype=float).reshape(-1, 3)
    tracks = np.array([p.track.length() for p in points], dtype=np.int64)
    centres = _centres(reconstruction)
    return SfmModel(
        tuple(img.name for img in images),
        centres,
        xyz,
        tracks,
        _triangulation_angles(points, images, centres, xyz),
        aligned,
        geo_centres,
    )


def widest_angles_deg(
    points: FloatArray, tracks: Sequence[npt.NDArray[np.int64]], centres: FloatArray
) -> FloatArray:
    """Each point's widest angle (degrees) between the rays to two of the cameras that see it
    (``tracks[i]``: rows of ``centres``); 0 for a point seen from fewer than two.

    Why: a point's error grows as its views close up (a baseline of 1 m at 10 m is 6 deg), and
    photos turned in place see the same points with no baseline at all; COLMAP keeps points down
    to 1.5 deg (``filter_min_tri_angle``). The benchmark breaks its accuracy down by this angle
    to say where a plan's error is."""
    out = np.zeros(len(points))
    for n, rows in enumerate(tracks):
        if len(rows) < 2:
            continue
        rays = centres[rows] - points[n]
        rays /= np.linalg.norm(rays, axis=1)[:, None]
        out[n] = float(np.degrees(np.arccos(np.clip((rays @ rays.T).min(), -1.0, 1.0))))
    return out


def _triangulation_angles(
    points: Iterable[Any], images: Sequence[Any], centres: FloatArray, xyz: FloatArray
) -> FloatArray:
    """``widest_angles_deg`` of a pycolmap model's ``points`` (at ``xyz``), seen by its posed
    ``images`` (centred at ``centres``, in their order): the angles are read in whichever frame
    the model is in, since a similarity does not change them."""
    row_of = {img.image_id: r for r, img in enumerate(images)}
    tracks = [
        np.array([row_of[e.image_id] for e in p.track.elements if e.image_id in row_of], dtype=np.int64)
        for p in points
    ]
    return widest_angles_deg(xyz, tracks, centres)


def run_sfm(
    work_dir: Path,
    image_dir: Path,
    names: Sequence[str],
    positions: FloatArray,
    intrinsics: Intrinsics,
    settings: SfmSettings | None = None,
    *,
    modes: Sequence[str] = ("mapper",),
    reference: FloatArray | None = None,
) -> tuple[dict[str, list[SfmModel]], dict[str, float]]:
    """Every model pycolmap reconstructs from the photos ``names`` in ``image_dir``, per prior mode.

    ``positions`` (N, 3) are the position priors in the local frame: they pair the photos, align
    each model, and (mode ``mapper``) anchor the mapper. One extraction and matching; one mapping
    per mode into ``work_dir/sparse-MODE``. ``reference`` (N, 3), the true positions, is only for
    measuring: each model is registered to it after its alignment to the priors. Returns each
    mode's models (largest first) and the time of each stage in seconds.
    """
    import time

    s = settings or SfmSettings()
    pycolmap = _pycolmap()
    pycolmap.set_random_seed(s.seed)
    work_dir.mkdir(parents=True, exist_ok=True)
    database = work_dir / "database.db"
    if database.exists():
        database.unlink()
    times: dict[str, float] = {}
    found: dict[str, Any] = {}
    try:
        t0 = time.perf_counter()
        _extract(database, image_dir, names, intrinsics, s)
        write_pose_priors(database, names, positions, s.prior_stddev_m)
        times["features_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        _match(database, s)
        times["matching_s"] = time.perf_counter() - t0
        for mode in modes:
            t0 = time.perf_counter()
            sparse = work_dir / f"sparse-{mode}"
            sparse.mkdir(exist_ok=True)
            found[mode] = pycolmap.incremental_mapping(
                str(database), str(image_dir), str(sparse), _mapper_options(s, use_priors=mode == "mapper")
            )
            times[f"mapping_{mode}_s"] = time.perf_counter() - t0
    except (RuntimeError, ValueError) as exc:
        raise SfmError(f"pycolmap failed: {exc}", source=str(work_dir)) from exc
    max_error = max(ALIGN_MIN_ERROR_M, 2.5 * s.prior_stddev_m)
    out: dict[str, list[SfmModel]] = {}
    for mode, recs in found.items():
        models = [_model(rec, names, positions, max_error, reference) for rec in recs.values()]
        out[mode] = sorted(models, key=lambda m: len(m.image_names), reverse=True)
    return out, times
