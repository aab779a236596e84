"""The reconstruction check: render a survey's photos of a textured ground truth, run SfM, measure the result.

Ground truth from the site file (``reconstruction.truth``), photos by pyrender on OSMesa
(``reconstruction.render``), SfM by pycolmap on the CPU (``reconstruction.sfm``), figures against
the truth (``reconstruction.measure``), the chain and its report (``reconstruction.pipeline``).
"""

from reconstruction.pipeline import reconstruct_poses, reconstruct_survey, survey_poses
from reconstruction.report import ReconstructionReport
from reconstruction.truth import GroundTruth, load_truth

__all__ = [
    "GroundTruth",
    "ReconstructionReport",
    "load_truth",
    "reconstruct_poses",
    "reconstruct_survey",
    "survey_poses",
]
