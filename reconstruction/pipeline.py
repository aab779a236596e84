"""The reconstruction check, end to end: ground truth -> render the photos -> SfM -> measure -> report.

``reconstruct_poses`` is the chain for any list of photo poses (the benchmark feeds it baseline
plans); ``reconstruct_survey`` runs it on a survey's planned poses or on a run's. Realistic by
default (``reconstruction.realism``): the photos are rendered at TRUE poses (a run's simulator
truth log, else the given poses plus a seeded execution error), SfM is told GNSS-like priors, and
the camera error is measured against the true poses; ``CheckOptions.ideal_mode()`` renders at the
given poses with exact priors. The report is a pydantic model (``reconstruction.report``), written
as ``OUT/reconstruction.json`` beside the photos and the COLMAP models. ``OUT`` must be new or
empty: nothing is ever written over.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import numpy.typing as npt
from PIL import Image

from dataset.handover import check_output_dir
from missions.errors import InputError, SurveyFileError
from missions.model import Camera, MissionKind, Survey
from reconstruction.measure import Completeness, accuracy, camera_errors, completeness
from reconstruction.realism import (
    CheckOptions,
    execution_poses,
    find_truth_log,
    gnss_priors,
    run_poses,
    truth_log_poses,
)
from reconstruction.render import PhotoPose, Renderer, TextureCache, add_sensor_noise, intrinsics_for
from reconstruction.report import (
    CompletenessFigures,
    LevelCompleteness,
    MappingFigures,
    ReconstructionReport,
    RenderSettings,
    TriangulationBand,
)
from reconstruction.sfm import PRIOR_STDDEV_M, SfmModel, SfmSettings, run_sfm
from reconstruction.truth import SAMPLE_SPACING_M, GroundTruth, load_truth

__all__ = [
    "DEFAULT_WIDTH_PX",
    "JPEG_QUALITY",
    "REPORT_NAME",
    "mapping_figures",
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


def survey_truth(survey: Survey, survey_path: Path | None = None) -> GroundTruth:
    """The ground truth of the survey's site file, found by ``Survey.site_path`` (relative to survey.json)."""
    site = survey.site_path(survey_path)
    if site is None:
        raise SurveyFileError("the survey names no site file", field="site_file")
    if not site.is_file():
        raise SurveyFileError(f"its site file {site} is not found", field="site_file")
    return load_truth(site)


def _none_if_nan(value: float) -> float | None:
    return None if math.isnan(value) else value


def _completeness_figures(comp: Completeness, truth: GroundTruth) -> CompletenessFigures:
    return CompletenessFigures(
        tolerance_m=comp.tolerance_m,
        all=comp.overall,
        walls=_none_if_nan(comp.wall),
        roofs=_none_if_nan(comp.roof),
        levels=[
            LevelCompleteness(name=name, wall=_none_if_nan(wall), roof=_none_if_nan(roof))
            for name, wall, roof in zip(
                truth.level_names, comp.per_level_wall, comp.per_level_roof, strict=True
            )
        ],
    )


def _percentile(values: FloatArray, q: float) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


def mapping_figures(
    priors: str, models: Sequence[SfmModel], truth: GroundTruth, true_positions: dict[str, FloatArray]
) -> MappingFigures:
    """The figures of one mapping, every camera error against the TRUE positions."""
    errors = camera_errors(models, true_positions)
    geo = camera_errors(models, true_positions, georeferenced=True)
    acc = accuracy(models, truth)
    comps = completeness(models, truth)
    registered = len({n for m in models if m.aligned for n in m.image_names})
    return MappingFigures(
        priors=priors,
        registered=registered / len(true_positions),
        registered_photos=registered,
        models=len(models),
        model_sizes=[len(m.image_names) for m in models],
        camera_error_median_m=_percentile(errors, 50),
        camera_error_p90_m=_percentile(errors, 90),
        camera_error_max_m=float(errors.max()) if len(errors) else None,
        georeference_error_median_m=_percentile(geo, 50),
        georeference_error_p90_m=_percentile(geo, 90),
        points=acc.points,
        accuracy_mean_m=_none_if_nan(acc.mean_m),
        accuracy_median_m=_none_if_nan(acc.median_m),
        accuracy_p90_m=_none_if_nan(acc.p90_m),
        accuracy_p95_m=_none_if_nan(acc.p95_m),
        accuracy_rms_m=_none_if_nan(acc.rms_m),
        accuracy_rms_3view_m=_none_if_nan(acc.rms_3view_m),
        points_3view=acc.points_3view,
        accuracy_by_triangulation=[
            TriangulationBand(
                lo_deg=b.lo_deg,
                hi_deg=b.hi_deg,
                points=b.points,
                share=_none_if_nan(b.share),
                accuracy_median_m=_none_if_nan(b.median_m),
                accuracy_p90_m=_none_if_nan(b.p90_m),
            )
            for b in acc.by_triangulation
        ],
        completeness=[_completeness_figures(c, truth) for c in comps],
        surface_distance_mean_m=_none_if_nan(comps[0].surface_distance_mean_m) if comps else None,
    )


def _true_poses(
    poses: Sequence[PhotoPose], options: CheckOptions, poses_from: str
) -> tuple[list[PhotoPose], str]:
    """Where the photos are really taken: the poses given (ideal) or those plus an execution error."""
    if options.ideal:
        return list(poses), poses_from
    return execution_poses(list(poses), options.execution, options.seed), f"{poses_from}+error"


def _render(
    truth: GroundTruth,
    camera: Camera,
    true: Sequence[PhotoPose],
    out: Path,
    width_px: int,
    options: CheckOptions,
    textures: TextureCache | None = None,
) -> float:
    """Render every photo at its true pose into ``out/images``; the seconds it took (textures apart)."""
    intrinsics = intrinsics_for(camera, width_px)
    images = out / "images"
    images.mkdir(parents=True, exist_ok=True)
    lighting = options.lighting if not options.ideal else None
    with Renderer(
        truth, intrinsics, seed=options.seed, lighting=lighting, texture=options.texture, textures=textures
    ) as renderer:
        t0 = time.perf_counter()
        for index, (pose, photo) in enumerate(renderer.render_all(true)):
            photo = add_sensor_noise(photo, options.sensor_noise_dn, options.seed * 100003 + index)
            Image.fromarray(photo).save(images / pose.name, quality=JPEG_QUALITY)
        return time.perf_counter() - t0


def reconstruct_poses(
    truth: GroundTruth,
    camera: Camera,
    poses: Sequence[PhotoPose],
    out: Path,
    *,
    width_px: int = DEFAULT_WIDTH_PX,
    settings: SfmSettings | None = None,
    poses_from: str = "planned",
    options: CheckOptions | None = None,
    true_poses: Sequence[PhotoPose] | None = None,
    true_poses_from: str = "truth-log",
    notes: Sequence[str] = (),
    textures: TextureCache | None = None,
) -> ReconstructionReport:
    """Check ``poses`` (planned, or tagged by a run) of ``truth``: render, reconstruct, measure, report.

    The photos are rendered at ``true_poses`` when given (a simulator's truth log), else at
    ``poses`` plus the options' execution error (none in ideal mode). The priors SfM gets are
    ``poses``' positions plus the options' GNSS error, or, with ``true_poses``, the tagged
    positions as they are (a run's tags already carry its GNSS error). Each model is aligned to
    the priors (its georeferencing error is reported) and then registered to the true camera
    positions before its shape is measured (accuracy, completeness, camera error). ``textures``:
    a cache to share the truth's baked textures with the next check of the same ``truth``
    (``reconstruction.render.Renderer``).
    """
    if not poses:
        raise InputError("no photo poses to render")
    check_output_dir(out)
    options = options or CheckOptions()
    t_start = time.perf_counter()
    if true_poses is not None:
        true, source = list(true_poses), true_poses_from
        priors = np.array([p.position for p in poses], dtype=float)
    else:
        true, source = _true_poses(poses, options, poses_from)
        priors = gnss_priors(np.array([p.position for p in poses], dtype=float), options.gnss, options.seed)
    names = [p.name for p in true]
    true_positions = {p.name: p.position for p in true}
    times: dict[str, float] = {}
    render_s = _render(truth, camera, true, out, width_px, options, textures)
    times["texture_s"] = time.perf_counter() - t_start - render_s
    times["render_s"] = render_s
    intrinsics = intrinsics_for(camera, width_px)
    base = settings or SfmSettings()
    stddev = PRIOR_STDDEV_M if options.ideal else max(PRIOR_STDDEV_M, options.gnss.prior_stddev_m)
    sfm_settings = replace(base, prior_stddev_m=stddev)
    reference = np.array([true_positions[n] for n in names], dtype=float)
    found, sfm_times = run_sfm(
        out / "sfm",
        out / "images",
        names,
        priors,
        intrinsics,
        sfm_settings,
        modes=options.prior_modes,
        reference=reference,
    )
    times.update(sfm_times)
    t0 = time.perf_counter()
    results = [mapping_figures(mode, models, truth, true_positions) for mode, models in found.items()]
    times["measure_s"] = time.perf_counter() - t0
    prior_error = np.linalg.norm(priors - np.array([true_positions[n] for n in names]), axis=1)
    report = ReconstructionReport(
        site=truth.name,
        poses=poses_from,
        photos=len(poses),
        image_width_px=intrinsics.width_px,
        image_height_px=intrinsics.height_px,
        sift_features=sfm_settings.max_num_features,
        settings=RenderSettings(
            mode="ideal" if options.ideal else "realistic",
            true_poses=source,
            texture=options.texture,
            sun=bool(options.lighting.sun and not options.ideal),
            sensor_noise_dn=options.sensor_noise_dn,
            execution_error_m=(options.execution.horizontal_m, options.execution.vertical_m),
            execution_error_deg=(options.execution.yaw_deg, options.execution.pitch_deg),
            gnss_error_m=(options.gnss.horizontal_m, options.gnss.vertical_m),
            prior_error_median_m=float(np.median(prior_error)),
            seed=options.seed,
        ),
        sample_spacing_m=SAMPLE_SPACING_M,
        results=results,
        notes=list(notes),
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
    options: CheckOptions | None = None,
) -> ReconstructionReport:
    """The check of a survey: its planned poses, or the tagged ones of ``run_dir``.

    A run with the simulator's truth log (``simulator-truth.jsonl`` in or beside ``run_dir``) is
    rendered at its true poses; a run without one falls back to the error model, and the report's
    ``notes`` say so in one line.
    """
    check_output_dir(out)
    options = options or CheckOptions()
    truth = survey_truth(survey, survey_path)
    if run_dir is None:
        return reconstruct_poses(
            truth,
            survey.camera,
            survey_poses(survey),
            out,
            width_px=width_px,
            settings=settings,
            poses_from="planned",
            options=options,
        )
    tagged = run_poses(run_dir)
    log = find_truth_log(run_dir) if not options.ideal else None
    true = truth_log_poses(survey, tagged, log) if log is not None else None
    notes = (
        [f"{run_dir}: no simulator truth log; photos rendered at the geotags plus the execution error"]
        if log is None and not options.ideal
        else []
    )
    return reconstruct_poses(
        truth,
        survey.camera,
        tagged,
        out,
        width_px=width_px,
        settings=settings,
        poses_from="flown",
        options=options,
        true_poses=true,
        notes=notes,
    )
