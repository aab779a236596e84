"""The reconstruction check: render a survey's photos of a textured ground truth, run SfM, measure the result.

Ground truth from the site file (``reconstruction.truth``), realism (true poses, GNSS-like priors:
``reconstruction.realism``), photos by moderngl on a headless EGL context (``reconstruction.render``),
SfM by pycolmap on the CPU (``reconstruction.sfm``), figures against the truth
(``reconstruction.measure``), the chain and its report (``reconstruction.pipeline``).
"""

from reconstruction.pipeline import reconstruct_poses, reconstruct_survey, survey_poses
from reconstruction.realism import CheckOptions, ExecutionError, GnssError
from reconstruction.render import Lighting, PhotoPose
from reconstruction.report import MappingFigures, ReconstructionReport
from reconstruction.truth import GroundTruth, load_truth

__all__ = [
    "CheckOptions",
    "ExecutionError",
    "GnssError",
    "GroundTruth",
    "Lighting",
    "MappingFigures",
    "PhotoPose",
    "ReconstructionReport",
    "load_truth",
    "reconstruct_poses",
    "reconstruct_survey",
    "survey_poses",
]
