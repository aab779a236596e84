"""The ``archcapture reconstruct`` sub-command: render a survey's photos, reconstruct them, measure."""

from __future__ import annotations

import argparse
from pathlib import Path

from missions.io import load_survey
from reconstruction.pipeline import DEFAULT_WIDTH_PX, reconstruct_survey
from reconstruction.report import ReconstructionReport

__all__ = ["register", "summary_lines"]


def _pct(share: float | None) -> str:
    return "-" if share is None else f"{100 * share:.1f} %"


def _cm(metres: float | None) -> str:
    return "-" if metres is None else f"{100 * metres:.1f} cm"


def summary_lines(report: ReconstructionReport) -> list[str]:
    """What the command prints without --json."""
    lines = [
        f"{report.site}: {report.photos} {report.poses} photos, {_pct(report.registered)} registered in "
        f"{report.models} model(s) of {', '.join(map(str, report.model_sizes)) or '0'} photos",
        f"  camera error median {_cm(report.camera_error_median_m)}, max {_cm(report.camera_error_max_m)}",
        f"  accuracy of {report.points} points: mean {_cm(report.accuracy_mean_m)}, "
        f"RMS {_cm(report.accuracy_rms_m)}, "
        f"p95 {_cm(report.accuracy_p95_m)}, median {_cm(report.accuracy_median_m)}",
        f"  completeness within {report.completeness_tolerance_m:g} m: {_pct(report.completeness)} "
        f"(wall {_pct(report.completeness_wall)}, roof {_pct(report.completeness_roof)}); "
        f"surface to nearest point: mean {_cm(report.surface_distance_mean_m)}",
    ]
    lines += [f"    {lv.name}: wall {_pct(lv.wall)}, roof {_pct(lv.roof)}" for lv in report.levels]
    return lines


def _reconstruct(args: argparse.Namespace) -> int:
    survey_path = Path(args.survey)
    report = reconstruct_survey(
        load_survey(survey_path),
        Path(args.out),
        survey_path=survey_path,
        run_dir=Path(args.run) if args.run else None,
        width_px=args.width,
    )
    print(report.model_dump_json(indent=2) if args.json else "\n".join(summary_lines(report)))
    return 0


def _width(text: str) -> int:
    value = int(text)
    if not 200 <= value <= 4000:
        raise argparse.ArgumentTypeError(f"{value} px is outside 200..4000")
    return value


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``reconstruct``."""
    parser = subparsers.add_parser(
        "reconstruct",
        help="check a survey by a real reconstruction of rendered photos of its site",
        description="Render the photos a survey takes (its planned poses, or the flown ones of --run) of a "
        "textured ground truth built from the survey's site file, reconstruct them with pycolmap (SIFT, "
        "spatial pairing from the geotags, incremental mapping), align to the geotags and measure: "
        "registered share, camera error, point accuracy (mean, RMS, p95, median), completeness of wall "
        "and roof per level (a point within 0.2 m of samples every 0.25 m), and the number of models. "
        "OUT (new or empty) gets the photos, the COLMAP model and reconstruction.json.",
    )
    parser.add_argument("survey", metavar="SURVEY.json", help="a survey written by 'archcapture plan'")
    parser.add_argument("-o", "--out", required=True, metavar="OUT", help="new folder for photos and models")
    parser.add_argument("--run", metavar="RUN_DIR", help="render the poses flown in this run (its geotags)")
    parser.add_argument(
        "--width",
        type=_width,
        default=DEFAULT_WIDTH_PX,
        help=f"image width in px (default {DEFAULT_WIDTH_PX})",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object with every figure")
    parser.set_defaults(func=_reconstruct)
