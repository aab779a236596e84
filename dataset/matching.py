"""Match the card's image files to the run's geotags: by the camera's file name, by the camera's image
index, else by capture time.

First, over the whole run, **by image index**: a geotag carries the camera's own image index
(``CAMERA_IMAGE_CAPTURED.image_index``, counted on by the camera across batteries and executor
restarts), and a camera numbers its files in the same order (``IMG_0042.JPG``). The one offset
between file number and index that most geotags agree on (at least :data:`MIN_INDEX_MATCHES`, and
more than half of them) ties each such geotag to its file, whatever the executor did in between
(a kill -9 and resume, captures recovered by index, a photo taken twice: its extra file stays an
*extra*). Then, for the geotags left, per flight, in this order:

1. **By name.** When the camera reported its file name (``CAMERA_IMAGE_CAPTURED.file_url``,
   which a MAVLink camera sends), the geotag carries it. If any geotag of the flight finds its
   file on the card, the flight is matched by name only: a named geotag whose file is absent is
   *missing*, never paired with some other file by time.
2. **By time.** Otherwise the camera's clock offset is solved from the whole flight: every
   difference (geotag time - image time) is a candidate, the offset is the one most geotags
   agree with within the tolerance (a sliding window over the sorted differences), refined as
   the median of the matched residuals; among near-equal candidates the one pairing the most
   geotags wins, then the one with the smaller residuals, then the offset of the flight solved before
   (the surest, with the most geotags, is solved first: a camera's clock seldom jumps between
   batteries). Then geotags and images are paired one to one by
   ``scipy.optimize.linear_sum_assignment`` on the time residual; a pair farther apart than the
   tolerance is not a pair. A re-taken photo (the executor refused a capture and flew the pose
   again) leaves an image with no geotag near its time: it stays an *extra*.

No image is ever paired with two geotags, nor two images with one geotag.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import PurePosixPath

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment

from dataset.card import CardImage
from missions.errors import InputError
from missions.geotag import Geotag

__all__ = [
    "MIN_TIME_MATCHES",
    "FlightClock",
    "Match",
    "MatchResult",
    "match_images",
    "solve_clock_offset",
    "time_tolerance_s",
]

FloatArray = npt.NDArray[np.float64]

MAX_CANDIDATES = 200  # offsets tried per flight
RESIDUAL_STEP = 0.25  # of the tolerance: residuals closer than this are a tie
MIN_TIME_MATCHES = 3  # an offset agreed by fewer geotags than this (or all of them) is not trusted
MIN_INDEX_MATCHES = 3  # the same for the file-number offset of the image-index matching
_FILE_NUMBER = re.compile(r"(\d+)$")
TOLERANCE_SHARE = 0.45  # of the median gap between photos
TOLERANCE_RANGE_S = (0.5, 2.0)  # EXIF without sub-seconds is off by up to 1 s


@dataclass(frozen=True)
class Match:
    """One geotag with its image file."""

    tag: Geotag
    image: CardImage
    method: str  # "file_url", "image_index" or "time"
    residual_s: float | None  # geotag time - (image time + offset), time matches only


@dataclass(frozen=True)
class FlightClock:
    """How one flight was matched, and the camera clock's offset it was solved with."""

    flight: int
    method: str  # "file_url", "image_index", "time" or "none"
    geotags: int
    matched: int
    offset_s: float | None  # add to the camera clock to get UTC
    residual_rms_s: float | None
    residual_max_s: float | None


@dataclass(frozen=True)
class MatchResult:
    """Every match, the geotags with no image, the images with no geotag, and each flight's clock."""

    matches: tuple[Match, ...]
    missing: tuple[Geotag, ...]
    extra: tuple[CardImage, ...]
    flights: tuple[FlightClock, ...]


def utc_seconds(tag: Geotag) -> float:
    """POSIX seconds of a geotag's UTC time."""
    return datetime.fromisoformat(tag.utc.replace("Z", "+00:00")).timestamp()


def time_tolerance_s(tag_times: FloatArray) -> float:
    """How far an image's corrected time may be from its geotag's: a share of the gap between photos.

    >>> time_tolerance_s(np.array([0.0, 4.0, 8.0, 12.0]))
    1.8
    >>> time_tolerance_s(np.array([0.0, 0.5]))
    0.5
    """
    gaps = np.diff(np.sort(tag_times))
    gaps = gaps[gaps > 0]
    share = TOLERANCE_SHARE * float(np.median(gaps)) if len(gaps) else TOLERANCE_RANGE_S[1]
    return float(np.clip(share, *TOLERANCE_RANGE_S))


def _assign(tag_t: FloatArray, img_t: FloatArray, offset: float, tol: float) -> list[tuple[int, int]]:
    """One-to-one pairs (tag index, image index) within ``tol`` after the offset, least total residual."""
    cost = np.abs(tag_t[:, None] - (img_t[None, :] + offset))
    rows, cols = linear_sum_assignment(np.where(cost <= tol, cost, 1e6))
    return [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if cost[r, c] <= tol]


def _refined(
    tag_t: FloatArray, img_t: FloatArray, offset: float, tol: float
) -> tuple[float, list[tuple[int, int]]]:
    """Pairs at ``offset``, then the offset as the median of their residuals and the pairs again (twice)."""
    pairs = _assign(tag_t, img_t, offset, tol)
    for _ in range(2):
        if not pairs:
            break
        offset = float(np.median([tag_t[t] - img_t[i] for t, i in pairs]))
        pairs = _assign(tag_t, img_t, offset, tol)
    return offset, sorted(pairs)


def solve_clock_offset(
    tag_t: FloatArray, img_t: FloatArray, tol: float, reference_s: float | None = None
) -> tuple[float, list[tuple[int, int]]]:
    """The camera clock offset most geotags agree with, and the pairs it gives.

    Every window of the sorted differences holding nearly the most pairs is a candidate; the
    one pairing the most geotags one to one wins, then the one with the smallest residuals (photos
    are evenly spaced, so an offset one photo off can pair as many, but worse), then the offset
    nearest ``reference_s`` (another flight's, when known).

    >>> tags = np.array([100.0, 103.0, 107.0, 110.0])
    >>> imgs = np.array([50.0, 91.0, 94.0, 95.5, 98.0, 101.0])  # clock 9 s slow, a stray at 50 and 95.5
    >>> offset, pairs = solve_clock_offset(tags, imgs, 1.0)
    >>> round(offset, 3), pairs
    (9.0, [(0, 1), (1, 2), (2, 4), (3, 5)])
    """
    diffs = np.sort((tag_t[:, None] - img_t[None, :]).ravel())
    ends = np.searchsorted(diffs, diffs + 2 * tol, side="right")
    counts = ends - np.arange(len(diffs))
    starts = np.flatnonzero(counts >= max(1, int(counts.max()) - 1))
    candidates = sorted({round(float(np.median(diffs[i : ends[i]])), 2) for i in starts})
    best: tuple[tuple[float, ...], float, list[tuple[int, int]]] | None = None
    for candidate in candidates[:MAX_CANDIDATES]:
        offset, pairs = _refined(tag_t, img_t, candidate, tol)
        residual = float(np.abs([tag_t[t] - img_t[i] - offset for t, i in pairs]).mean()) if pairs else tol
        near = abs(offset - reference_s) if reference_s is not None else 0.0
        score = (-len(pairs), round(residual / (RESIDUAL_STEP * tol)), round(near / (2 * tol)))
        if best is None or score < best[0]:
            best = (score, offset, pairs)
    assert best is not None  # there is always at least one difference
    return best[1], best[2]


def _by_name(
    flight: int, tags: list[Geotag], images: dict[str, CardImage], used: set[str]
) -> tuple[list[Match], list[Geotag], FlightClock] | None:
    """Name matches of a flight, or None when no geotag of it finds its file (then: by time)."""
    named = [t for t in tags if t.camera_named]
    found = [t for t in named if PurePosixPath(t.file_name).name in images]
    if not found:
        return None
    matches, missing = [], []
    for tag in named:
        image = images.get(PurePosixPath(tag.file_name).name)
        if image is None or image.name in used:
            missing.append(tag)
            continue
        used.add(image.name)
        matches.append(Match(tag, image, "file_url", None))
    clock = FlightClock(flight, "file_url", len(tags), len(matches), None, None, None)
    return matches, missing, clock


def file_number(image: CardImage) -> int | None:
    """The number a camera gave the file (``IMG_0042.JPG`` -> 42), None without one."""
    found = _FILE_NUMBER.search(image.path.stem)
    return int(found.group(1)) if found else None


def _by_index(
    tags: Sequence[Geotag], images: Sequence[CardImage], used: set[str]
) -> tuple[list[Match], set[int]] | None:
    """Index matches over the whole run (see the module docstring); None when no offset is trusted.

    >>> from pathlib import Path
    >>> from missions.geotag import Geotag
    >>> tag = lambda n, i: Geotag(photo_id=f"p{n}", image_number=n, file_name="-", named_by_camera=False, image_index=i, flight=1,
    ...     utc="2026-01-01T00:00:00Z", latitude_deg=0, longitude_deg=0, altitude_amsl_m=0,
    ...     relative_altitude_m=0, camera_yaw_deg=0, camera_pitch_deg=0, camera_roll_deg=0)
    >>> cards = [CardImage(Path(f"DSC{k:05d}.JPG"), f"DSC{k:05d}.JPG", None) for k in range(100, 106)]
    >>> found, _ = _by_index([tag(1, 0), tag(2, 1), tag(3, 3), tag(4, 4)], cards, set())  # index 2: an extra
    >>> [(m.tag.photo_id, m.image.name) for m in found]
    [('p1', 'DSC00100.JPG'), ('p2', 'DSC00101.JPG'), ('p3', 'DSC00103.JPG'), ('p4', 'DSC00104.JPG')]
    """
    indexed = [t for t in tags if t.image_index is not None and not t.camera_named]
    numbered = {n: img for img in images if img.name not in used and (n := file_number(img)) is not None}
    if not indexed or not numbered:
        return None
    votes = Counter(n - t.image_index for t in indexed for n in numbered if n - t.image_index >= 0)  # type: ignore[operator]
    if not votes:
        return None
    offset, agreed = votes.most_common(1)[0]
    if agreed < min(MIN_INDEX_MATCHES, len(indexed)) or 2 * agreed <= len(indexed):
        return None
    matches = []
    tied: set[int] = set()
    for tag in indexed:
        image = numbered.get(tag.image_index + offset)  # type: ignore[operator]
        if image is None or image.name in used:
            continue
        used.add(image.name)
        tied.add(id(tag))
        matches.append(Match(tag, image, "image_index", None))
    return matches, tied


def _by_time(
    flight: int, tags: list[Geotag], pool: list[CardImage], reference_s: float | None
) -> tuple[list[Match], list[Geotag], FlightClock]:
    """Time matches of a flight against the images not matched yet."""
    timed = [img for img in pool if img.time_s is not None]
    if not tags or not timed:
        return [], list(tags), FlightClock(flight, "none", len(tags), 0, None, None, None)
    tag_t = np.array([utc_seconds(t) for t in tags])
    img_t = np.array([img.time_s for img in timed], dtype=float)
    tol = time_tolerance_s(tag_t)
    offset, pairs = solve_clock_offset(tag_t, img_t, tol, reference_s)
    if len(pairs) < min(MIN_TIME_MATCHES, len(tags)):
        return [], list(tags), FlightClock(flight, "none", len(tags), 0, None, None, None)
    residuals = np.array([tag_t[t] - img_t[i] - offset for t, i in pairs])
    matches = [Match(tags[t], timed[i], "time", float(r)) for (t, i), r in zip(pairs, residuals, strict=True)]
    paired = {t for t, _ in pairs}
    missing = [tag for k, tag in enumerate(tags) if k not in paired]
    rms = float(np.sqrt((residuals**2).mean()))
    clock = FlightClock(flight, "time", len(tags), len(matches), offset, rms, float(np.abs(residuals).max()))
    return matches, missing, clock


def match_images(tags: Sequence[Geotag], images: Sequence[CardImage]) -> MatchResult:
    """Pair geotags and images flight by flight (see the module docstring)."""
    unique = {img.path.name: img for img in images if img.name == img.path.name}
    used: set[str] = set()
    matches: list[Match] = []
    missing: list[Geotag] = []
    clocks: dict[int, FlightClock] = {}
    by_time: dict[int, list[Geotag]] = {}
    indexed = _by_index(tags, images, used)
    tied: set[int] = set()
    if indexed is not None:
        matches, tied = indexed
        for flight in sorted({m.tag.flight for m in matches}):
            n = sum(1 for m in matches if m.tag.flight == flight)
            total = sum(1 for t in tags if t.flight == flight)
            clocks[flight] = FlightClock(flight, "image_index", total, n, None, None, None)
    for flight in sorted({t.flight for t in tags}):
        flight_tags = [t for t in tags if t.flight == flight and id(t) not in tied]
        if not flight_tags:
            continue
        named = _by_name(flight, flight_tags, unique, used)
        if named is None:
            by_time[flight] = flight_tags
            continue
        found, lost, clocks[flight] = named
        matches += found
        missing += lost
        unnamed = [t for t in flight_tags if not t.camera_named]
        if unnamed:
            by_time[flight] = unnamed
    reference: float | None = None
    for flight, flight_tags in sorted(by_time.items(), key=lambda item: -len(item[1])):  # the surest first
        pool = [img for img in images if img.name not in used]
        untimed = [img for img in pool if img.time_s is None]
        if untimed:
            raise InputError(
                "has no EXIF capture time (DateTimeOriginal), and its flight's geotags carry no camera file "
                "name: it cannot be matched",
                source=str(untimed[0].path),
            )
        found, lost, clock = _by_time(flight, flight_tags, pool, reference)
        clocks[flight] = clocks.get(flight, clock)
        reference = clock.offset_s if reference is None else reference
        used.update(m.image.name for m in found)
        matches += found
        missing += lost
    extra = tuple(img for img in images if img.name not in used)
    matches.sort(key=lambda m: m.tag.image_number)
    return MatchResult(tuple(matches), tuple(missing), extra, tuple(clocks[f] for f in sorted(clocks)))
