"""What the ``px4`` tests judge a run by: the planned survey and the run directory's own files."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
# A photo taken farther than this from its planned pose is not the planned view (the box survey's
# photos are 2-4 m apart along a wall): an outsider's bound, not the executor's acceptance radius.
MAX_HORIZONTAL_M = 3.0
MAX_VERTICAL_M = 2.0


@dataclass
class PlannedSurvey:
    """``archcapture plan`` output: the survey.json, its parsed content, planned photos by id."""

    path: Path
    data: dict[str, Any]
    photos: dict[str, dict[str, Any]]

    @property
    def takeoff_amsl_m(self) -> float:
        return float(self.data["takeoff"]["altitude_amsl_m"])

    @property
    def home(self) -> tuple[float, float, float]:
        t = self.data["takeoff"]
        return (t["latitude_deg"], t["longitude_deg"], t["altitude_amsl_m"])


def geotags(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "geotags.csv").open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def metres_between(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Horizontal distance on a sphere of the WGS-84 mean radius (enough over metres)."""
    r = 6_371_008.8
    dlat = math.radians(lat2 - lat1)
    dlon = math.radians(lon2 - lon1) * math.cos(math.radians((lat1 + lat2) / 2))
    return r * math.hypot(dlat, dlon)


def judge_run(run_dir: Path, survey: PlannedSurvey) -> dict[str, float]:
    """Every planned photo once in geotags.csv and geo.txt, each near its pose; returns the figures."""
    tags = geotags(run_dir)
    ids = [row["photo_id"] for row in tags]
    assert sorted(ids) == sorted(survey.photos), "geotags are not the planned photos, each once"
    lines = (run_dir / "geo.txt").read_text(encoding="utf-8").splitlines()
    assert lines[0] == "EPSG:4326"
    assert sorted(line.split()[0] for line in lines[1:]) == sorted(row["file_name"] for row in tags)
    assert len({row["file_name"] for row in tags}) == len(tags)
    horizontal, vertical, distance = [], [], []
    for row in tags:
        plan = survey.photos[row["photo_id"]]
        lat, lon = float(row["latitude_deg"]), float(row["longitude_deg"])
        horizontal.append(metres_between(lat, lon, plan["latitude_deg"], plan["longitude_deg"]))
        # In the plan's frame, AMSL: PX4's CAMERA_IMAGE_CAPTURED.relative_alt is the height over
        # EKF2's terrain estimate (camera_feedback.cpp), not over the take-off point; it was up to
        # 1.1 m off the AMSL one here, so the test reads the capture's AMSL altitude.
        planned_amsl = survey.takeoff_amsl_m + plan["relative_altitude_m"]
        vertical.append(abs(float(row["altitude_amsl_m"]) - planned_amsl))
        distance.append(math.hypot(horizontal[-1], vertical[-1]))
        # The geotag's height is above the plan's take-off point (its AMSL altitude in the plan's
        # frame), not PX4's relative_alt (height over its terrain estimate, which wanders by a metre).
        above_takeoff = float(row["altitude_amsl_m"]) - survey.takeoff_amsl_m
        height = float(row["relative_altitude_m"])
        assert abs(height - above_takeoff) < 0.001, (row["photo_id"], height, above_takeoff)
    worst = max(range(len(tags)), key=lambda i: horizontal[i])
    assert horizontal[worst] < MAX_HORIZONTAL_M, f"{ids[worst]} {horizontal[worst]:.2f} m from its pose"
    assert max(vertical) < MAX_VERTICAL_M, f"vertical error {max(vertical):.2f} m"
    horizontal.sort()
    distance.sort()
    return {
        "distance_3d_median_m": distance[len(distance) // 2],
        "distance_3d_max_m": distance[-1],
        "photos": len(tags),
        "flights": len({row["flight"] for row in tags}),
        "horizontal_median_m": horizontal[len(horizontal) // 2],
        "horizontal_max_m": horizontal[-1],
        "vertical_median_m": sorted(vertical)[len(vertical) // 2],
        "vertical_max_m": max(vertical),
    }
