"""The camera's card: the image files in a folder and their EXIF capture times, read by exiftool.

Why exiftool (``libimage-exiftool-perl``, through ``pyexiftool``): it reads and writes every
maker's EXIF and XMP, DJI's drone namespace included, and keeps one process open for a whole
card instead of one per file.

A file that is not a whole image (empty, truncated, its header overwritten) is kept on the
list with ``damage`` saying why: exiftool's own error on the file, else Pillow decoding a JPEG
at 1/8 scale (``draft``: the whole entropy-coded stream is read, a truncated one fails, at a
fraction of a full decode's time). The hand-over leaves such files out, ties every other one
and then names them (``dataset.handover``).

The capture time is ``EXIF:DateTimeOriginal`` plus ``SubSecTimeOriginal`` when present, shifted
by ``OffsetTimeOriginal`` when the camera wrote one; otherwise it is the camera's clock as it
was set, and the matcher solves the offset (``dataset.matching``).
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from missions.errors import ArchcaptureError, InputError

__all__ = ["IMAGE_SUFFIXES", "CardImage", "ExiftoolError", "exiftool_helper", "jpeg_damage", "read_card"]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".tif", ".tiff", ".dng")
JPEG_SUFFIXES = (".jpg", ".jpeg")
ERROR_TAGS = ("ExifTool:Error",)  # exiftool's verdict on a file it cannot parse (empty, not an image)
# exiftool's composite joins DateTimeOriginal, SubSecTimeOriginal and OffsetTimeOriginal as one string
TIME_TAGS = ("EXIF:DateTimeOriginal", "Composite:SubSecDateTimeOriginal")
EXIF_TIME = re.compile(
    r"(?P<stamp>\d{4}:\d\d:\d\d \d\d:\d\d:\d\d)(?:\.(?P<fraction>\d+))?(?P<zone>Z|[+-]\d\d:\d\d)?"
)


class ExiftoolError(ArchcaptureError):
    """exiftool is missing or failed on a file (exit 1: the machine, not the input)."""


@dataclass(frozen=True)
class CardImage:
    """One image file: where it is, the name it gets in the project, and when the camera says it was taken."""

    path: Path
    name: str  # unique in the project: the file name, or folder_name when two folders hold the same name
    time_s: float | None  # POSIX seconds by the camera's clock, None without EXIF time
    damage: str | None = None  # why the file is not a whole image (then it is left out), None when it is


def exiftool_helper() -> Any:
    """A started ``exiftool.ExifToolHelper`` (one process for many files); ExiftoolError without exiftool."""
    import exiftool

    try:
        helper = exiftool.ExifToolHelper(check_execute=True)
        helper.run()
    except (FileNotFoundError, OSError) as exc:
        raise ExiftoolError(
            f"exiftool cannot be started ({exc}); install it: apt-get install libimage-exiftool-perl"
        ) from exc
    return helper


def parse_exif_time(text: str) -> float | None:
    """POSIX seconds of an EXIF date-time ``YYYY:MM:DD HH:MM:SS[.fff][+hh:mm]`` (UTC when zoned).

    >>> parse_exif_time("2026:12:16 10:00:05.25") - parse_exif_time("2026:12:16 10:00:00")
    5.25
    >>> parse_exif_time("2026:12:16 12:00:00+02:00") == parse_exif_time("2026:12:16 10:00:00")
    True
    >>> parse_exif_time("0000:00:00 00:00:00") is None
    True
    """
    match = EXIF_TIME.fullmatch(text.strip())
    if match is None:
        return None
    try:
        stamp = datetime.strptime(match["stamp"], "%Y:%m:%d %H:%M:%S").replace(tzinfo=UTC)
    except ValueError:
        return None
    seconds = stamp.timestamp() + (float("0." + match["fraction"]) if match["fraction"] else 0.0)
    if match["zone"] and match["zone"] != "Z":
        sign = -1.0 if match["zone"][0] == "-" else 1.0
        hours, minutes = match["zone"][1:].split(":")
        seconds -= sign * timedelta(hours=int(hours), minutes=int(minutes)).total_seconds()
    return seconds


def jpeg_damage(path: Path) -> str | None:
    """Why a JPEG file cannot be decoded whole (truncated, not a JPEG), or None when it decodes.

    Pillow refuses a truncated stream unless ``ImageFile.LOAD_TRUNCATED_IMAGES`` is set; this
    never sets it. ``draft`` asks libjpeg for a 1/8-scale decode: every byte is still read.
    """
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as image:
            if image.format != "JPEG":
                return f"not a JPEG file (Pillow reads it as {image.format})"
            image.draft("RGB", (max(1, image.width // 8), max(1, image.height // 8)))
            image.load()
    except UnidentifiedImageError:
        return "not an image file (no JPEG header)"
    except (OSError, SyntaxError, ValueError) as exc:  # Pillow's decoder errors: truncated, broken
        return f"the image data is broken ({str(exc).strip() or type(exc).__name__})"
    return None


def _damage(path: Path, tags: dict[str, Any]) -> str | None:
    """exiftool's error on the file, else (for a JPEG) what decoding it finds."""
    error = tags.get("ExifTool:Error")
    if isinstance(error, str) and error:
        return f"exiftool: {error}"
    if path.suffix.lower() in JPEG_SUFFIXES:
        return jpeg_damage(path)
    return None


def _files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


def _names(files: list[Path], folder: Path) -> list[str]:
    """Project names: the file name, or ``parent_name`` where two folders hold the same file name."""
    counts = Counter(p.name for p in files)
    return [p.name if counts[p.name] == 1 else "_".join(p.relative_to(folder).parts) for p in files]


def read_card(folder: Path) -> list[CardImage]:
    """Every image file under ``folder`` with its capture time; InputError for no folder or no images."""
    if not folder.is_dir():
        raise InputError("not a folder of images", source=str(folder))
    files = _files(folder)
    if not files:
        raise InputError(f"no image files ({', '.join(IMAGE_SUFFIXES)}) in this folder", source=str(folder))
    import exiftool.exceptions

    helper = exiftool_helper()
    helper.check_execute = False  # exiftool exits 1 when any file has an error; each one's is read below
    try:
        metadata = helper.get_tags([str(p) for p in files], tags=[*TIME_TAGS, *ERROR_TAGS])
    except exiftool.exceptions.ExifToolException as exc:
        raise ExiftoolError(f"exiftool failed: {exc}", source=str(folder)) from exc
    finally:
        helper.terminate()
    by_file = {Path(m["SourceFile"]).resolve(): m for m in metadata}
    images = []
    for path, name in zip(files, _names(files, folder), strict=True):
        tags = by_file.get(path.resolve(), {})
        original = tags.get("Composite:SubSecDateTimeOriginal", tags.get("EXIF:DateTimeOriginal"))
        time_s = parse_exif_time(original) if isinstance(original, str) else None
        images.append(CardImage(path, name, time_s, _damage(path, tags)))
    return images
