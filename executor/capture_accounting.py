"""Every camera image accounted for, by the camera's own image index.

The camera numbers its images (CAMERA_IMAGE_CAPTURED.image_index) whoever listens: captures made
while no executor ran (kill -9, a SIGTERM hand-over) or whose message was lost on the link leave a
gap in the indices the executor saw. A capture with index *n* after *m* < *n - 1* means the images
*m + 1 .. n - 1* were taken: each is asked for again by index (MAV_CMD_REQUEST_MESSAGE, param2 =
index) and tied to its pose by 3-D view, or, if the vehicle cannot send it, recorded as
*unrecovered* with its index. ``camera_images.csv`` in the run directory lists every index once:
``geotag`` (with its photo), ``duplicate`` (a second image of a pose already geotagged, e.g. PX4
re-triggering on resume), ``extra`` (tied to no pose), ``unrecovered``.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

from executor.journal import Journal

__all__ = ["GapTracker", "camera_images", "write_camera_images"]

STATUS_OF_EVENT = {
    "geotag": "geotag",
    "capture_duplicate": "duplicate",
    "capture_unmatched": "extra",
    "capture_unrecovered": "unrecovered",
    "capture_refused": "refused",  # off its planned view: the pose was flown again
}


@dataclass
class GapTracker:
    """Indices seen live; the ones skipped are due to be asked for (and then given up)."""

    last: int = -1
    seen: set[int] = field(default_factory=set)
    asked: dict[int, float] = field(default_factory=dict)  # index -> deadline (monotonic)

    def saw(self, index: int) -> list[int]:
        """Record ``index``; the skipped indices to ask for now (none before the first one seen)."""
        self.seen.add(index)
        self.asked.pop(index, None)
        gap = [i for i in range(self.last + 1, index) if i not in self.seen and i not in self.asked] if self.last >= 0 else []
        self.last = max(self.last, index)
        return gap

    def overdue(self, now: float) -> list[int]:
        """Asked-for indices whose answer did not come in time (each returned once)."""
        late = [i for i, deadline in self.asked.items() if now >= deadline]
        for i in late:
            del self.asked[i]
        return late


def camera_images(journal: Journal) -> list[dict[str, object]]:
    """One row per camera index the run knows of (the last word on an index wins)."""
    rows: dict[int, dict[str, object]] = {}
    for t, kind, detail in journal.events():
        status = STATUS_OF_EVENT.get(kind)
        index = detail.get("index")
        if status is None or not isinstance(index, int):
            continue
        if kind == "geotag" and "photo_id" not in detail:
            continue
        if rows.get(index, {}).get("status") == "geotag":
            continue  # a geotag is final
        rows[index] = {"image_index": index, "status": status, "photo_id": detail.get("photo_id", ""), "t": t}
    tags = {t.image_index: t for t in journal.geotags() if t.image_index is not None}
    # The geotag itself is the last word: its row and its "geotag" event are two writes, and a kill -9
    # between them left the image "duplicate" when it was asked for again after the resume.
    for index, tag in tags.items():
        if rows.get(index, {}).get("status") != "geotag":
            rows[index] = {"image_index": index, "status": "geotag", "photo_id": tag.photo_id, "t": 0.0}
    for index, row in rows.items():
        tag = tags.get(index)
        row["file_name"] = tag.file_name if tag is not None and row["status"] == "geotag" else ""
    return [rows[i] for i in sorted(rows)]


def write_camera_images(journal: Journal, run_dir: Path) -> Path:
    """``camera_images.csv``: every camera index once, with what became of it."""
    path = run_dir / "camera_images.csv"
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=["image_index", "status", "photo_id", "file_name"])
        writer.writeheader()
        for row in camera_images(journal):
            writer.writerow({k: row[k] for k in writer.fieldnames})
    tmp.replace(path)
    return path
