"""The ``archcapture dataset`` sub-command: a run and the camera's card become an ODM/COLMAP project."""

from __future__ import annotations

import argparse
from pathlib import Path

from dataset.handover import build_dataset, damage_error
from dataset.report import DatasetReport

__all__ = ["register", "summary_lines"]


def summary_lines(report: DatasetReport) -> list[str]:
    """What the command prints: the totals, each flight's clock, what is missing and extra."""
    lines = [
        f"matched {report.matched} of {report.geotags} geotags to {report.images} image files "
        f"({report.by_file_url} by the camera's file name, {report.by_time} by time) -> {report.out}"
    ]
    for flight in report.flights:
        clock = ""
        if flight.clock_offset_s is not None:
            clock = (
                f", camera clock offset {flight.clock_offset_s:+.2f} s, residuals RMS "
                f"{flight.residual_rms_s:.2f} s, max {flight.residual_max_s:.2f} s"
            )
        lines.append(f"  flight {flight.flight}: {flight.matched}/{flight.geotags} by {flight.method}{clock}")
    if report.missing:
        lines.append(f"  no image for {len(report.missing)} geotags: {', '.join(report.missing)}")
    for damaged in report.damaged:
        lines.append(f"  left out, not a whole image: {damaged.source}: {damaged.why}")
    if report.extra:
        lines.append(
            f"  {len(report.extra)} image files claimed by no geotag (left out): {', '.join(report.extra)}"
        )
    return lines


def _dataset(args: argparse.Namespace) -> int:
    report = build_dataset(Path(args.run_dir), Path(args.images_dir), Path(args.out))
    if args.json:
        print(report.model_dump_json(indent=2))
    else:
        print("\n".join(summary_lines(report)), flush=True)
    error = damage_error(report)
    if error is not None:  # the project holds every other file; the damaged ones are named, exit 2
        raise error
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``dataset``."""
    parser = subparsers.add_parser(
        "dataset",
        help="match a run's geotags to the camera's image files and write an ODM/COLMAP project",
        description="Match every image file under IMAGES_DIR to its geotag in RUN_DIR's journal (by the "
        "camera's file name where it reported one, else by EXIF time with the camera clock's offset solved "
        "per flight), then write OUT/images (copies, geotag written into each with exiftool: EXIF GPS and "
        "DJI XMP angles), OUT/geo.txt, OUT/image_groups.txt, OUT/colmap/database.db with position priors "
        "and OUT/dataset.json. OUT must be new or empty; the run and the card are only read.",
    )
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run folder written by 'archcapture fly'")
    parser.add_argument("images_dir", metavar="IMAGES_DIR", help="the camera's images (searched recursively)")
    parser.add_argument("-o", "--out", required=True, metavar="OUT", help="new project folder")
    parser.add_argument("--json", action="store_true", help="print the whole report as JSON")
    parser.set_defaults(func=_dataset)
