"""From a flown run and the camera's card to a project a reconstruction tool opens as it is.

``build_dataset(RUN_DIR, IMAGES_DIR, OUT)`` reads the run's geotags (read-only), the card's
images and their EXIF times, matches them (``dataset.matching``) and writes:

::

    OUT/images/              copies of the matched images, the geotag written into each (dataset.tags)
    OUT/geo.txt              OpenDroneMap geo file with the real image names (dataset.odm)
    OUT/image_groups.txt     one group per flight
    OUT/colmap/database.db   COLMAP database: the images and a position prior each (dataset.colmap)
    OUT/colmap/priors.txt    name x y z, local ENU, for colmap model_aligner
    OUT/dataset.json         the report: matches, missing, extra, clock offset and residuals per flight

Nothing is ever written over: ``OUT`` must be new or empty, and everything is built in a
sibling folder first and moved into place at the end, so a failure leaves no half project.
The card and the run are only read.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np

from dataset.card import CardImage, read_card
from dataset.colmap import priors_lines, write_colmap_database
from dataset.journal import read_geotags, read_run_survey
from dataset.matching import MatchResult, match_images
from dataset.odm import geo_txt_lines, image_groups_lines
from dataset.report import DamagedImage, DatasetReport, FlightMatch, ImageMatch
from dataset.tags import write_tags
from missions.errors import InputError, SurveyFileError
from missions.geotag import Geotag

__all__ = ["DEFAULT_ACCURACY_M", "build_dataset", "check_output_dir", "damage_error"]

DEFAULT_ACCURACY_M = 2.0  # GNSS accuracy when the run's survey gives none
REPORT_NAME = "dataset.json"


def check_output_dir(out: Path) -> None:
    """Refuse an output folder that exists and is not empty (nothing is ever written over)."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError("exists and is not an empty folder; choose a new one", source=str(out))


def _accuracy_m(run_dir: Path) -> float:
    """The survey's GNSS error (its plan's ``gps_error_m``), else the default."""
    try:
        error = read_run_survey(run_dir).plan.gps_error_m
    except SurveyFileError:
        return DEFAULT_ACCURACY_M
    return error if error > 0 else DEFAULT_ACCURACY_M


def _local_positions(pairs: list[tuple[str, Geotag]], run_dir: Path) -> np.ndarray:
    missing = [tag.photo_id for _, tag in pairs if tag.x_m is None or tag.y_m is None or tag.z_m is None]
    if missing:
        raise SurveyFileError(
            f"geotag {missing[0]} has no local position (x_m, y_m, z_m)", source=str(run_dir)
        )
    return np.array([[tag.x_m, tag.y_m, tag.z_m] for _, tag in pairs], dtype=float)


def _write_project(work: Path, result: MatchResult, run_dir: Path) -> int:
    """Everything of the project into ``work``; returns the number of pose priors written."""
    images = work / "images"
    images.mkdir()
    pairs = [(m.image.name, m.tag) for m in result.matches]
    for match in result.matches:
        shutil.copy2(match.image.path, images / match.image.name)
    write_tags([(images / name, tag) for name, tag in pairs])
    accuracy = _accuracy_m(run_dir)
    (work / "geo.txt").write_text(
        "\n".join(geo_txt_lines(pairs, accuracy_m=accuracy)) + "\n", encoding="utf-8"
    )
    (work / "image_groups.txt").write_text("\n".join(image_groups_lines(pairs)) + "\n", encoding="utf-8")
    colmap = work / "colmap"
    colmap.mkdir()
    names = [name for name, _ in pairs]
    positions = _local_positions(pairs, run_dir)
    (colmap / "priors.txt").write_text("\n".join(priors_lines(names, positions)) + "\n", encoding="utf-8")
    return write_colmap_database(colmap / "database.db", images, names, positions, accuracy)


def _report(
    run_dir: Path,
    images_dir: Path,
    out: Path,
    result: MatchResult,
    priors: int,
    card: list[CardImage],
) -> DatasetReport:
    matches = [
        ImageMatch(
            photo_id=m.tag.photo_id,
            flight=m.tag.flight,
            image=m.image.name,
            source=str(m.image.path),
            method=m.method,
            residual_s=m.residual_s,
        )
        for m in result.matches
    ]
    files = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    return DatasetReport(
        run_dir=str(run_dir),
        images_dir=str(images_dir),
        out=str(out),
        geotags=len(result.matches) + len(result.missing),
        images=len(card),
        matched=len(matches),
        by_file_url=sum(m.method == "file_url" for m in matches),
        by_time=sum(m.method == "time" for m in matches),
        missing=[t.photo_id for t in result.missing],
        extra=[img.name for img in result.extra],
        damaged=_damaged(card),
        flights=[
            FlightMatch(
                flight=c.flight,
                method=c.method,
                geotags=c.geotags,
                matched=c.matched,
                clock_offset_s=c.offset_s,
                residual_rms_s=c.residual_rms_s,
                residual_max_s=c.residual_max_s,
            )
            for c in result.flights
        ],
        matches=matches,
        pose_priors=priors,
        files=[*files, REPORT_NAME],
    )


def _damaged(card: list[CardImage]) -> list[DamagedImage]:
    return [DamagedImage(source=str(img.path), why=img.damage) for img in card if img.damage]


def _damaged_line(damaged: list[DamagedImage], matched: int, out: Path | None) -> InputError:
    """One line: the first damaged file and why, how many in all, and what became of the others."""
    more = f" (and {len(damaged) - 1} more, listed in dataset.json)" if len(damaged) > 1 else ""
    rest = (
        f"; left out, the other files tied to {matched} geotags in {out}"
        if out is not None
        else "; no image file on the card is whole, nothing written"
    )
    return InputError(f"not a whole image: {damaged[0].why}{more}{rest}", source=damaged[0].source)


def damage_error(report: DatasetReport) -> InputError | None:
    """The error to exit with after a project was written without the card's damaged files, else None."""
    return _damaged_line(report.damaged, report.matched, Path(report.out)) if report.damaged else None


def build_dataset(run_dir: Path, images_dir: Path, out: Path) -> DatasetReport:
    """Match, tag and write the project (module docstring); InputError for bad input, before writing."""
    check_output_dir(out)
    tags = read_geotags(run_dir)
    card = read_card(images_dir)
    usable = [img for img in card if img.damage is None]
    if not usable:
        raise _damaged_line(_damaged(card), 0, None)
    result = match_images(tags, usable)
    if not result.matches:
        raise InputError(
            f"no image matched any of the run's {len(tags)} geotags (by file name or by time)",
            source=str(images_dir),
        )
    parent = out.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    try:
        priors = _write_project(work, result, run_dir)
        report = _report(run_dir, images_dir, work, result, priors, card)
        report = report.model_copy(update={"out": str(out)})
        (work / REPORT_NAME).write_text(report.model_dump_json(indent=2) + "\n", encoding="utf-8")
        check_output_dir(out)  # still new or empty: nobody wrote there meanwhile
        if out.exists():
            out.rmdir()
        work.replace(out)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return report
