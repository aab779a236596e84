"""The demo's site and survey: a shipped example site found by name, planned with a demo battery.

The demo must show battery swaps, so the survey has to need several flights: when one battery
and one upload would do, ``choose_drone_limits`` lowers the battery (and, if that is not enough,
the items per upload) until the split gives ``TARGET_FLIGHTS``. The sites are looked up in the
repository's ``examples/sites/`` (or ``ARCHCAPTURE_SITES``, which the Docker image sets).
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from pathlib import Path
from typing import Any

from missions.errors import InputError, PlanningError, SplitError
from missions.model import DroneLimits, Survey

__all__ = [
    "DEFAULT_SITE",
    "available_sites",
    "choose_drone_limits",
    "find_sites_dir",
    "plan_demo_survey",
    "resolve_site",
    "split_count",
]

DEFAULT_SITE = "helsinki-kamppi"  # a shipped real-data site (examples/sites/<name>/)
SITE_FILE_NAMES = ("site.yaml", "site.yml", "site.json")
SITES_ENV = "ARCHCAPTURE_SITES"  # overrides where the example sites are (the Docker image sets it)
TARGET_FLIGHTS = 3  # batteries the demo aims for; at least MIN_FLIGHTS
MIN_FLIGHTS = 2
MIN_MISSION_ITEMS = 8  # DroneLimits' lowest max_mission_items
ITEMS_SLACK = 6  # items above an even share per flight (each flight repeats take-off, land, transits)
ENDURANCE_MARGIN = 1.12  # battery endurance above the exact split point, so estimates are not tight


# --------------------------------------------------------------------------------------------
# Finding the example sites
# --------------------------------------------------------------------------------------------
def find_sites_dir() -> Path:
    """The folder of shipped example sites: ``$ARCHCAPTURE_SITES``, else the repository's.

    The package is installed editable from the repository (``make demo``), so the sites are
    found next to the package; a plain install (the Docker image) sets ``ARCHCAPTURE_SITES``.
    """
    env = os.environ.get(SITES_ENV)
    if env:
        path = Path(env)
        if not path.is_dir():
            raise InputError("is not a folder", source=env, field=SITES_ENV)
        return path
    repo_sites = Path(__file__).resolve().parents[1] / "examples" / "sites"
    if repo_sites.is_dir():
        return repo_sites
    raise InputError(
        f"no example sites found (looked in {repo_sites}); run from a clone of the repository "
        f"or set {SITES_ENV} to the examples/sites folder",
        field="--site",
    )


def _site_file_in(folder: Path) -> Path | None:
    """The site file of a site folder (``site.yaml`` or the folder's only YAML/JSON site)."""
    for name in SITE_FILE_NAMES:
        if (folder / name).is_file():
            return folder / name
    candidates = sorted(p for p in folder.glob("*.y*ml") if p.is_file())
    return candidates[0] if len(candidates) == 1 else None


def available_sites(sites_dir: Path | None = None) -> list[str]:
    """Names of the shipped sites (folders holding a site file), sorted."""
    root = sites_dir or find_sites_dir()
    return sorted(p.name for p in root.iterdir() if p.is_dir() and _site_file_in(p) is not None)


def resolve_site(name_or_path: str | None) -> Path:
    """The site file for ``--site``: a path to a file or folder, or the name of a shipped site."""
    given = name_or_path or DEFAULT_SITE
    path = Path(given)
    if path.is_file():
        return path
    if path.is_dir():
        found = _site_file_in(path)
        if found is None:
            raise InputError(f"no site file ({', '.join(SITE_FILE_NAMES)}) in this folder", source=given)
        return found
    sites_dir = find_sites_dir()
    folder = sites_dir / given
    if folder.is_dir() and (found := _site_file_in(folder)) is not None:
        return found
    names = available_sites(sites_dir)
    raise InputError(
        f"no such site file, folder or shipped site; shipped sites: {', '.join(names) or 'none'}",
        source=given,
        field="--site",
    )


# --------------------------------------------------------------------------------------------
# Planning with a demo battery
# --------------------------------------------------------------------------------------------
def split_count(survey: Survey, drone: DroneLimits) -> int | None:
    """How many flights ``drone`` needs for ``survey`` (None if a pose does not fit a battery)."""
    from missions.split import split_survey

    try:
        return len(split_survey(survey, drone))
    except SplitError:
        return None


def choose_drone_limits(survey: Survey) -> DroneLimits:
    """Drone limits with which the survey needs ``TARGET_FLIGHTS`` (at least 2) flights.

    The demo exists to show battery swaps, and a shipped site may fit one real battery. The
    survey's own limits are kept when they already need several flights. Otherwise the
    per-upload item limit (``max_mission_items``) is lowered, as a smaller autopilot's would be,
    until the splitter cuts the survey into enough flights: each flight then still has a full
    battery's margin, as a real survey flight should. Only when that cannot cut the survey is the
    battery endurance shortened instead.
    """
    from missions.split import split_survey

    drone = survey.drone
    flights = split_survey(survey, drone)
    if len(flights) >= MIN_FLIGHTS:
        return drone
    items = sum(f.mavlink_item_count for f in flights)
    for target in range(TARGET_FLIGHTS, MIN_FLIGHTS - 1, -1):
        limit = max(MIN_MISSION_ITEMS, math.ceil(items / target) + ITEMS_SLACK)
        candidate = drone.model_copy(update={"max_mission_items": limit})
        count = split_count(survey, candidate)
        if limit < drone.max_mission_items and count is not None and count >= MIN_FLIGHTS:
            return candidate
    total_s = sum(f.estimated_time_s for f in flights)
    usable = 1.0 - drone.battery_reserve
    for target in range(TARGET_FLIGHTS, MIN_FLIGHTS - 1, -1):
        endurance = max(31.0, ENDURANCE_MARGIN * total_s / target / usable)
        candidate = drone.model_copy(update={"flight_time_s": round(endurance, 1)})
        count = split_count(survey, candidate)
        if count is not None and count >= MIN_FLIGHTS:
            return candidate
    raise PlanningError(
        f"survey {survey.name!r} is too small to need {MIN_FLIGHTS} flights with any drone limits",
        field="drone",
    )


def plan_demo_survey(site_file: Path, plan_dir: Path) -> tuple[Survey, Any]:
    """Plan the site, set the demo battery, write survey, ``.plan`` files and the planner's report."""
    import planning
    from missions.export import write_outputs
    from planning.scene import load_scene

    scene = load_scene(str(site_file))
    survey = planning.plan_survey(scene)
    drone = choose_drone_limits(survey)
    survey = survey.model_copy(update={"drone": drone})
    scene = dataclasses.replace(scene, drone=drone)
    write_outputs(survey, plan_dir)
    try:
        from planning.report import write_report
    except ImportError:  # the planner's report is optional to the demo's own report
        print("demo: planning.report is not available; skipping the planner's report", file=sys.stderr)
    else:
        write_report(survey, scene, plan_dir)
    return survey, scene

