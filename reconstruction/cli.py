"""The ``archcapture reconstruct`` sub-command: render a survey's photos, reconstruct them, measure."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from missions.io import load_survey
from reconstruction.pipeline import DEFAULT_WIDTH_PX, reconstruct_survey
from reconstruction.realism import PRIOR_MODES, RTK_SIGMA_M, CheckOptions, ExecutionError, GnssError
from reconstruction.report import MappingFigures, ReconstructionReport
from reconstruction.sfm import SfmSettings
from reconstruction.texture import TEXTURES

__all__ = ["options_from_args", "register", "summary_lines"]


WEAK_TRIANGULATION_DEG = 10.0  # points seen under less are named in the summary (photos with little baseline)


def _pct(share: float | None) -> str:
    return "-" if share is None else f"{100 * share:.1f} %"


def _cm(metres: float | None) -> str:
    return "-" if metres is None else f"{100 * metres:.1f} cm"


def _mapping_lines(report: ReconstructionReport, f: MappingFigures) -> list[str]:
    lines = [
        f"  priors {f.priors}: {_pct(f.registered)} registered in {f.models} model(s) of "
        f"{', '.join(map(str, f.model_sizes)) or '0'} photos",
        f"    camera error vs truth: median {_cm(f.camera_error_median_m)}, p90 {_cm(f.camera_error_p90_m)}, "
        f"max {_cm(f.camera_error_max_m)}; georeferenced by the priors: median "
        f"{_cm(f.georeference_error_median_m)}",
        f"    accuracy of {f.points} points: mean {_cm(f.accuracy_mean_m)}, "
        f"median {_cm(f.accuracy_median_m)}, p90 {_cm(f.accuracy_p90_m)}, p95 {_cm(f.accuracy_p95_m)}",
    ]
    weak = [b for b in f.accuracy_by_triangulation if b.hi_deg <= WEAK_TRIANGULATION_DEG and b.points]
    if weak:
        share = sum(b.share or 0.0 for b in weak)
        lines.append(
            f"    points triangulated under {WEAK_TRIANGULATION_DEG:g} deg: {_pct(share)}"
            + "".join(f"; {b.lo_deg:g}-{b.hi_deg:g} deg p90 {_cm(b.accuracy_p90_m)}" for b in weak)
        )
    for c in f.completeness:
        lines.append(
            f"    completeness within {c.tolerance_m:g} m: all {_pct(c.all)}, walls {_pct(c.walls)}, "
            f"roofs {_pct(c.roofs)}"
        )
    lines.append(f"    surface to nearest point: mean {_cm(f.surface_distance_mean_m)}")
    return lines


def summary_lines(report: ReconstructionReport) -> list[str]:
    """What the command prints without --json."""
    s = report.settings
    lines = [
        f"{report.site}: {report.photos} {report.poses} photos ({s.mode}: rendered at {s.true_poses}, "
        f"texture {s.texture}, priors off by {_cm(s.prior_error_median_m)} median, seed {s.seed})"
    ]
    for figures in report.results:
        lines += _mapping_lines(report, figures)
    return lines


def options_from_args(args: argparse.Namespace) -> CheckOptions:
    """The check's options from the command line (``--ideal`` keeps the old exact mode)."""
    if args.ideal:
        return CheckOptions.ideal_mode(priors=args.priors, texture=args.texture, seed=args.seed)
    gnss = GnssError(*RTK_SIGMA_M) if args.rtk else GnssError(args.gnss_h_m, args.gnss_v_m)
    execution = ExecutionError(
        args.pose_error_h_m, args.pose_error_v_m, args.pose_error_deg, args.pose_error_deg
    )
    return CheckOptions(
        execution=execution, gnss=gnss, priors=args.priors, texture=args.texture, seed=args.seed
    )


def _reconstruct(args: argparse.Namespace) -> int:
    survey_path = Path(args.survey)
    report = reconstruct_survey(
        load_survey(survey_path),
        Path(args.out),
        survey_path=survey_path,
        run_dir=Path(args.run) if args.run else None,
        width_px=args.width,
        settings=SfmSettings(max_num_features=args.features),
        options=options_from_args(args),
    )
    for note in report.notes:
        print(note, file=sys.stderr)
    print(report.model_dump_json(indent=2) if args.json else "\n".join(summary_lines(report)))
    return 0


def _width(text: str) -> int:
    value = int(text)
    if not 200 <= value <= 4000:
        raise argparse.ArgumentTypeError(f"{value} px is outside 200..4000")
    return value


def _features(text: str) -> int:
    value = int(text)
    if not 500 <= value <= 50000:
        raise argparse.ArgumentTypeError(f"{value} features is outside 500..50000")
    return value


def _metres(text: str) -> float:
    value = float(text)
    if not 0.0 <= value <= 50.0:
        raise argparse.ArgumentTypeError(f"{text} is outside 0..50")
    return value


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``reconstruct``."""
    parser = subparsers.add_parser(
        "reconstruct",
        help="check a survey by a real reconstruction of rendered photos of its site",
        description="Render the photos a survey takes of a textured, sunlit ground truth built from the "
        "survey's site file (with its reconnaissance mesh or DEM), reconstruct them with pycolmap (SIFT, "
        "spatial pairing from the priors, incremental mapping), align to the priors and measure against "
        "the truth: registered share, models, camera error against the TRUE poses, point accuracy, "
        "completeness of walls and roofs at 0.05/0.1/0.2/0.5 m. Realistic by default: photos at true "
        "poses (a run's simulator truth log, else the poses plus an execution error), GNSS-like priors. "
        "OUT (new or empty) gets the photos, the COLMAP models and reconstruction.json.",
    )
    parser.add_argument("survey", metavar="SURVEY.json", help="a survey written by 'archcapture plan'")
    parser.add_argument("-o", "--out", required=True, metavar="OUT", help="new folder for photos and models")
    parser.add_argument("--run", metavar="RUN_DIR", help="check the poses flown in this run (its geotags)")
    parser.add_argument(
        "--width",
        type=_width,
        default=DEFAULT_WIDTH_PX,
        help=f"image width in px (default {DEFAULT_WIDTH_PX})",
    )
    parser.add_argument(
        "--features",
        type=_features,
        default=SfmSettings().max_num_features,
        help=f"SIFT features kept per photo (default {SfmSettings().max_num_features}; ODM keeps 10000: "
        "with --width 1600 the check is a surveyor's pipeline, and slower)",
    )
    parser.add_argument(
        "--ideal",
        action="store_true",
        help="the exact check: photos at the given poses, exact priors, flat light, no sensor noise",
    )
    parser.add_argument(
        "--priors",
        choices=PRIOR_MODES,
        default="mapper",
        help="mapper: position priors in the mapper; none: only for pairing and alignment (as without "
        "RTK); both: one matching, two mappings, two sets of figures (default mapper)",
    )
    parser.add_argument(
        "--texture", choices=TEXTURES, default="noise", help="noise, or a repeating window facade"
    )
    parser.add_argument(
        "--rtk", action="store_true", help=f"RTK priors ({RTK_SIGMA_M[0]:g} / {RTK_SIGMA_M[1]:g} m)"
    )
    g, e = GnssError(), ExecutionError()
    parser.add_argument(
        "--gnss-h-m",
        type=_metres,
        default=g.horizontal_m,
        help=f"priors' horizontal 1-sigma (default {g.horizontal_m:g})",
    )
    parser.add_argument(
        "--gnss-v-m",
        type=_metres,
        default=g.vertical_m,
        help=f"priors' vertical 1-sigma (default {g.vertical_m:g})",
    )
    parser.add_argument(
        "--pose-error-h-m",
        type=_metres,
        default=e.horizontal_m,
        help=f"execution error, horizontal 1-sigma (default {e.horizontal_m:g})",
    )
    parser.add_argument(
        "--pose-error-v-m",
        type=_metres,
        default=e.vertical_m,
        help=f"execution error, vertical 1-sigma (default {e.vertical_m:g})",
    )
    parser.add_argument(
        "--pose-error-deg",
        type=_metres,
        default=e.yaw_deg,
        help=f"execution error in yaw and pitch, 1-sigma (default {e.yaw_deg:g})",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the errors, textures and noise (default 0)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object with every figure")
    parser.set_defaults(func=_reconstruct)
