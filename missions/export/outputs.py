"""``write_outputs``: everything ``archcapture plan`` writes about a survey, in one folder.

::

    OUT/survey.json                      the survey (the executor's input)
    OUT/plans/flight-01.plan|.waypoints  one pair per flight, in flying order, and nothing else:
                                         a user or a tool can fly the folder as it is
    OUT/missions/<id>.plan|.waypoints|.geojson   each mission flown whole (for viewing/editing)
    OUT/survey.kml, OUT/survey.geojson   flight paths and photo poses for GIS tools
    OUT/wpml/flight-01.kmz               DJI WPML, one KMZ per flight (only when asked: ``wpml``)

Every flight is safety-checked (``missions.safety``) before anything is written, so an unsafe
plan never reaches a ``.plan`` file.
"""

from __future__ import annotations

import shutil
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path

from missions.errors import InputError
from missions.export.geo import flights_geojson, mission_geojson, write_geojson, write_kml
from missions.export.qgc import write_plan
from missions.export.wpl import write_wpl
from missions.export.wpml import WPML_DRONES, check_wpml_limits, write_kmz
from missions.io import save_survey
from missions.model import DroneLimits, Flight, Survey
from missions.safety import assert_flight_safe
from missions.split import mission_flight, split_survey

__all__ = ["ALL_FORMATS", "FORMATS", "OutputFiles", "write_outputs"]


@dataclass(frozen=True)
class OutputFiles:
    """What ``write_outputs`` wrote."""

    survey: Path
    flights: tuple[Flight, ...]
    plans: tuple[Path, ...]
    waypoints: tuple[Path, ...]
    missions: tuple[Path, ...] = field(default=())
    kml: Path | None = None
    geojson: Path | None = None
    kmz: tuple[Path, ...] = field(default=())


OUR_SUFFIXES = (".plan", ".waypoints", ".geojson", ".kmz")


def _fresh_dir(path: Path) -> Path:
    """An empty folder: an older run's flights must not linger next to the new ones.

    Only a folder holding nothing but files archcapture writes is emptied; anything else there
    is the user's, and stops the export with an error rather than being deleted.
    """
    if path.exists():
        foreign = [p.name for p in path.iterdir() if not (p.is_file() and p.suffix in OUR_SUFFIXES)]
        if foreign or not path.is_dir():
            raise InputError(
                f"holds files archcapture did not write ({', '.join(sorted(foreign)[:3])}); "
                "choose another output folder",
                source=str(path),
            )
        shutil.rmtree(path)
    path.mkdir(parents=True)
    return path


FORMATS = ("plan", "wpl", "kml", "geojson")  # the default set (what ``plan`` writes)
ALL_FORMATS = (*FORMATS, "wpml")  # wpml on request: a DJI aircraft flies it, not PX4


def write_outputs(
    survey: Survey,
    out_dir: str | Path,
    drone: DroneLimits | None = None,
    *,
    check: bool = True,
    formats: Collection[str] = FORMATS,
    wpml_drone: str = "m3e",
) -> OutputFiles:
    """Split ``survey`` (with ``drone`` if given, which is then recorded in survey.json) and write its files.

    ``formats`` picks among ``plan``, ``wpl``, ``kml``, ``geojson`` (default these four) and
    ``wpml`` (KMZ for the DJI aircraft ``wpml_drone``, a key of ``WPML_DRONES``);
    ``survey.json`` is always written. ``check`` runs the safety check of every flight first
    (``SafetyError`` naming the leg, nothing written); the WPML limits are checked first too.
    """
    unknown = sorted(set(formats) - set(ALL_FORMATS))
    if unknown:
        raise InputError(
            f"unknown export format(s) {', '.join(unknown)}; valid: {', '.join(ALL_FORMATS)}",
            field="--format",
        )
    if "wpml" in formats and wpml_drone not in WPML_DRONES:
        raise InputError(
            f"unknown WPML aircraft {wpml_drone!r}; valid: {', '.join(sorted(WPML_DRONES))}",
            field="--wpml-drone",
        )
    if drone is not None:
        survey = survey.model_copy(update={"drone": drone})
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    flights = split_survey(survey)
    if check:
        for flight in flights:
            assert_flight_safe(flight, survey)
    if "wpml" in formats:
        for flight in flights:
            check_wpml_limits(flight, survey, WPML_DRONES[wpml_drone], survey.drone)
    survey_path = save_survey(survey, out / "survey.json")
    plans_dir = _fresh_dir(out / "plans")
    plans, wpls = [], []
    for flight in flights:
        stem = f"flight-{flight.index:02d}"
        if "plan" in formats:
            plans.append(write_plan(flight, survey, plans_dir / f"{stem}.plan"))
        if "wpl" in formats:
            wpls.append(write_wpl(flight, survey, plans_dir / f"{stem}.waypoints"))
    missions_dir = _fresh_dir(out / "missions")
    mission_files: list[Path] = []
    for mission in survey.missions:
        if not mission.photos:
            continue
        whole = mission_flight(survey, mission.id)
        if "plan" in formats:
            mission_files.append(write_plan(whole, survey, missions_dir / f"{mission.id}.plan"))
        if "wpl" in formats:
            mission_files.append(write_wpl(whole, survey, missions_dir / f"{mission.id}.waypoints"))
        if "geojson" in formats:
            mission_files.append(
                write_geojson(mission_geojson(survey, mission, whole), missions_dir / f"{mission.id}.geojson")
            )
    kmz: list[Path] = []
    if "wpml" in formats:
        wpml_dir = _fresh_dir(out / "wpml")
        for flight in flights:
            kmz.append(
                write_kmz(
                    flight, survey, wpml_dir / f"flight-{flight.index:02d}.kmz", WPML_DRONES[wpml_drone]
                )
            )
    kml = write_kml(survey, flights, out / "survey.kml") if "kml" in formats else None
    geojson = (
        write_geojson(flights_geojson(survey, flights), out / "survey.geojson")
        if "geojson" in formats
        else None
    )
    return OutputFiles(
        survey_path, tuple(flights), tuple(plans), tuple(wpls), tuple(mission_files), kml, geojson, tuple(kmz)
    )
