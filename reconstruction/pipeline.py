"""The reconstruction check, end to end: ground truth -> render the photos -> SfM -> measure -> report.

``reconstruct_poses`` is the chain for any list of photo poses (the benchmark feeds it
baseline plans); ``survey_poses`` and ``run_poses`` give the planned poses of a survey and the
flown ones of a run. The report is a pydantic model (``reconstruction.report``), written as
``OUT/reconstruction.json`` beside the photos and the COLMAP model. ``OUT`` must be new or
empty: nothing is ever written over.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt
from PIL import Image

from dataset.handover import check_output_dir
from dataset.journal import read_geotags
from missions.errors import InputError, SurveyFileError
from missions.model import Camera, MissionKind, Survey
from reconstruction.measure import COMPLETENESS_TOLERANCE_M, accuracy, camera_errors, completeness
from reconstruction.render import PhotoPose, Renderer, intrinsics_for
from reconstruction.report import LevelCompleteness, ReconstructionReport
from reconstruction.sfm import SfmSettings, run_sfm
from reconstruction.truth import SAMPLE_SPACING_M, GroundTruth, load_truth

__all__ = [
    "DEFAULT_WIDTH_PX",
    "JPEG_QUALITY",
    "reconstruct_poses",
    "reconstruct_survey",
    "run_poses",
    "survey_poses",
    "survey_truth",
]

FloatArray = npt.NDArray[np.float64]

DEFAULT_WIDTH_PX = 1200  # inside the 1000-1600 px: SIFT time grows with the pixels
JPEG_QUALITY = 92
REPORT_NAME = "reconstruction.json"


def survey_poses(survey: Survey, kinds: set[MissionKind] | None = None) -> list[PhotoPose]:
    """The planned photo poses of every mission (or those of ``kinds``), in flying order.

    The camera heading is the vehicle's plus the gimbal's yaw.
    """
    return [
        PhotoPose(
            f"{item.id}.jpg",
            np.array([item.x_m, item.y_m, item.z_m], dtype=float),
            (item.heading_deg + item.gimbal_yaw_deg) % 360.0,
            item.gimbal_pitch_deg,
        )
        for mission in survey.missions
        if kinds is None or mission.kind in kinds
        for item in mission.photos
    ]


def run_poses(run_dir: Path) -> list[PhotoPose]:
    """The flown photo poses of a run, as its geotags recorded them (local frame, camera angles)."""
    poses = []
    for tag in read_geotags(run_dir):
        if tag.x_m is None or tag.y_m is None or tag.z_m is None:
            raise SurveyFileError(f"geotag {tag.photo_id} has no local position", source=str(run_dir))
        poses.append(
            PhotoPose(
                f"{Path(tag.file_name).stem}.jpg",
                np.array([tag.x_m, tag.y_m, tag.z_m], dtype=float),
                tag.camera_yaw_deg,
                tag.camera_pitch_deg,
                tag.camera_roll_deg,
            )
        )
    return poses


def survey_truth(survey: Survey, survey_path: Path | None = None) -> GroundTruth:
    """The ground truth of the survey's site file (a relative path: as given, then beside the survey)."""
    if not survey.site_file:
        raise SurveyFileError("the survey names no site file", field="site_file")
    candidates = [Path(survey.site_file)]
    if survey_path is not None:
        candidates.append(survey_path.parent / survey.site_file)
    for candidate in candidates:
        if candidate.is_file():
            return load_truth(candidate)
    raise SurveyFileError(f"its site file {survey.site_file} is not found", field="site_file")


def _none_if_nan(value: float) -> float | None:
    return None if math.isnan(value) else value


def reconstruct_poses(
    truth: GroundTruth,
    camera: Camera,
    poses: Sequence[PhotoPose],
    out: Path,
    *,
    width_px: int = DEFAULT_WIDTH_PX,
    settings: SfmSettings | None = None,
    poses_from: str = "planned",
) -> ReconstructionReport:
    """Render ``poses`` of ``truth`` into ``out/images``, reconstruct them, measure and write the report."""
    if not poses:
        raise InputError("no photo poses to render")
    check_output_dir(out)
    intrinsics = intrinsics_for(camera, width_px)
    images = out / "images"
    images.mkdir(parents=True, exist_ok=True)
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    with Renderer(truth, intrinsics) as renderer:
        times["texture_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        for pose, photo in renderer.render_all(poses):
            Image.fromarray(photo).save(images / pose.name, quality=JPEG_QUALITY)
        times["render_s"] = time.perf_counter() - t0
    names = [p.name for p in poses]
    positions = np.array([p.position for p in poses], dtype=float)
    models, sfm_times = run_sfm(out / "sfm", images, names, positions, intrinsics, settings)
    times.update(sfm_times)
    t0 = time.perf_counter()
    truth_positions = dict(zip(names, positions, strict=True))
    errors = camera_errors(models, truth_positions)
    acc = accuracy(models, truth)
    comp = completeness(models, truth)
    times["measure_s"] = time.perf_counter() - t0
    registered = len({n for m in models if m.aligned for n in m.image_names})
    report = ReconstructionReport(
        site=truth.name,
        poses=poses_from,
        photos=len(poses),
        image_width_px=intrinsics.width_px,
        image_height_px=intrinsics.height_px,
        registered=registered / len(poses),
        registered_photos=registered,
        models=len(models),
        model_sizes=[len(m.image_names) for m in models],
        camera_error_median_m=float(np.median(errors)) if len(errors) else None,
        camera_error_max_m=float(errors.max()) if len(errors) else None,
        points=acc.points,
        accuracy_mean_m=_none_if_nan(acc.mean_m),
        accuracy_rms_m=_none_if_nan(acc.rms_m),
        accuracy_p95_m=_none_if_nan(acc.p95_m),
        accuracy_median_m=_none_if_nan(acc.median_m),
        accuracy_rms_3view_m=_none_if_nan(acc.rms_3view_m),
        points_3view=acc.points_3view,
        completeness=comp.overall,
        completeness_wall=_none_if_nan(comp.wall),
        completeness_roof=_none_if_nan(comp.roof),
        completeness_tolerance_m=COMPLETENESS_TOLERANCE_M,
        surface_distance_mean_m=_none_if_nan(comp.surface_distance_mean_m),
        sample_spacing_m=SAMPLE_SPACING_M,
        levels=[
            LevelCompleteness(name=name, wall=_none_if_nan(wall), roof=_none_if_nan(roof))
            for name, wall, roof in zip(
                truth.level_names, comp.per_level_wall, comp.per_level_roof, strict=True
            )
        ],
        times_s={k: round(v, 2) for k, v in times.items()},
    )
    (out / REPORT_NAME).write_text(report.model_dump_json(indent=2) + "\n", encoding="utf-8")
    return report


def reconstruct_survey(
    survey: Survey,
    out: Path,
    *,
    survey_path: Path | None = None,
    run_dir: Path | None = None,
    width_px: int = DEFAULT_WIDTH_PX,
    settings: SfmSettings | None = None,
) -> ReconstructionReport:
    """The check of a survey: its planned poses, or the flown ones of ``run_dir``."""
    check_output_dir(out)
    truth = survey_truth(survey, survey_path)
    poses = run_poses(run_dir) if run_dir is not None else survey_poses(survey)
    return reconstruct_poses(
        truth,
        survey.camera,
        poses,
        out,
        width_px=width_px,
        settings=settings,
        poses_from="flown" if run_dir is not None else "planned",
    )
