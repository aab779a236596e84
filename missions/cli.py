"""Sub-commands ``schema``, ``export`` and ``check``: the survey model's side of the command line.

Thin on purpose: each parses its arguments, calls the library and prints a short summary;
failures are ``ArchcaptureError`` subclasses that ``archcapture.cli.main`` prints as one line
(bad input exits 2, an unsafe flight 4, an unsplittable survey 3).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from missions.errors import InputError, SafetyError
from missions.export.outputs import ALL_FORMATS, FORMATS, write_outputs
from missions.export.wpml import WPML_DRONES
from missions.io import load_survey, looks_like_survey
from missions.model import Survey
from missions.safety import check_flight
from missions.site import SiteFile, SiteGeometry, read_site, read_structured
from missions.split import split_survey

__all__ = ["register"]


def _schema(args: argparse.Namespace) -> int:
    model = SiteFile if args.site else Survey
    text = json.dumps(model.model_json_schema(), indent=2)
    if args.output:
        Path(args.output).write_text(text + "\n", encoding="utf-8")
    else:
        print(text)
    return 0


def _export(args: argparse.Namespace) -> int:
    survey = load_survey(args.survey)
    formats = tuple(args.formats) if args.formats else FORMATS
    out = write_outputs(
        survey, args.out, formats=formats, check=not args.no_check, wpml_drone=args.wpml_drone
    )
    print(f"{survey.name}: {len(out.flights)} flight(s), {len(survey.photo_ids)} photos -> {args.out}")
    for flight in out.flights:
        print(
            f"  flight-{flight.index:02d}: {len(flight.photo_ids)} photos, {flight.mavlink_item_count} MAVLink "
            f"items, {flight.estimated_time_s:.0f} s of {flight.budget_s:.0f} s"
        )
    for kmz in out.kmz:
        print(f"  {kmz} (DJI WPML, {WPML_DRONES[args.wpml_drone].name})")
    return 0


def _site_summary(geo: SiteGeometry) -> list[str]:
    site, camera = geo.site, geo.site.camera.to_camera()
    lines = [
        f"site {geo.name}: valid ({site.source_path})",
        f"  origin {geo.frame.latitude_deg:.7f}, {geo.frame.longitude_deg:.7f}, ground "
        f"{geo.frame.altitude_amsl_m:g} m AMSL",
    ]
    if geo.building:
        top = max(p.height_m for p in geo.building)
        area = sum(p.footprint.area for p in geo.building if p.min_height_m == 0.0)
        lines.append(
            f"  building: {len(geo.building)} part(s), top {top:g} m, ground footprint {area:.0f} m2"
        )
    if geo.building_mesh is not None:
        lines.append(
            f"  building mesh: {len(geo.building_mesh.faces)} faces, top {geo.building_mesh.bounds[1][2]:.1f} m"
        )
    if geo.site_mesh is not None:
        lines.append(f"  site mesh: {len(geo.site_mesh.faces)} faces")
    lines.append(f"  obstacles: {len(geo.obstacles)}")
    lines.append(
        "  takeoff: "
        + (
            "chosen by the planner"
            if geo.takeoff_xy is None
            else f"x {geo.takeoff_xy[0]:.1f} m, y {geo.takeoff_xy[1]:.1f} m"
        )
    )
    gsd = camera.gsd_cm_px(site.plan.distance_m)
    lines.append(
        f"  camera {camera.name}: {camera.hfov_deg:.1f} x {camera.vfov_deg:.1f} deg"
        + ("" if gsd is None else f", {gsd:.2f} cm/px at {site.plan.distance_m:g} m")
    )
    lines.append(
        f"  plan: K {site.plan.k}, distance {site.plan.distance_m:g} m, clearance "
        f"{site.plan.min_clearance_m:g} m; drone: {site.drone.flight_time_s:g} s battery, "
        f"{site.drone.max_mission_items} items"
    )
    lines += [f"  note: {note}" for note in geo.notes]
    return lines


def _check_survey(path: Path) -> int:
    survey = load_survey(path)
    flights = split_survey(survey)
    print(
        f"survey {survey.name}: {len(survey.missions)} mission(s), {len(survey.photo_ids)} photos, "
        f"{len(flights)} flight(s)"
    )
    bad = []
    for flight in flights:
        result = check_flight(flight, survey)
        print(
            f"  {result.summary()} ({len(flight.photo_ids)} photos, {flight.mavlink_item_count} MAVLink items, "
            f"{flight.estimated_time_s:.0f} s of {flight.budget_s:.0f} s)"
        )
        for violation in result.violations:
            print(f"    {violation.message}")
        if not result.ok:
            bad.append(result)
    if bad:
        first = bad[0].violations[0]
        raise SafetyError(
            f"{sum(len(b.violations) for b in bad)} violation(s); first: {first.message}",
            source=str(path),
            field=f"flight {bad[0].flight_index:02d}",
        )
    return 0


def _check(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if path.is_dir():
        found = [
            path / n for n in ("site.yaml", "site.yml", "site.json", "survey.json") if (path / n).is_file()
        ]
        if not found:
            raise InputError("is a folder without site.yaml, site.json or survey.json", source=str(path))
        path = found[0]
    data = read_structured(path) if path.suffix.lower() == ".json" else None
    if looks_like_survey(data):
        return _check_survey(path)
    for line in _site_summary(read_site(path)):
        print(line)
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``schema``, ``export`` and ``check``."""
    schema = subparsers.add_parser(
        "schema",
        help="print the JSON Schema of survey.json (or of the site file)",
        description="Print the JSON Schema of survey.json, the file the planner writes and the executor reads; "
        "with --site, of the site file a user writes.",
    )
    schema.add_argument("--site", action="store_true", help="the site file's schema instead of the survey's")
    schema.add_argument("-o", "--output", metavar="FILE", help="write to FILE instead of standard output")
    schema.set_defaults(func=_schema)

    export = subparsers.add_parser(
        "export",
        help="write .plan/.waypoints/KML/GeoJSON (or DJI WPML .kmz) files of a survey",
        description="Split a survey.json into flights (one battery each) and write OUT/plans/flight-NN.plan and "
        ".waypoints, OUT/missions/<id>.*, OUT/survey.kml and OUT/survey.geojson; with --format wpml, "
        "OUT/wpml/flight-NN.kmz (DJI WPML) for the aircraft --wpml-drone. Every flight is safety-checked "
        "first.",
    )
    export.add_argument("survey", metavar="SURVEY", help="a survey.json written by 'archcapture plan'")
    export.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder")
    export.add_argument(
        "--format",
        dest="formats",
        action="append",
        choices=ALL_FORMATS,
        help=f"only this format (repeatable; default {', '.join(FORMATS)}; wpml only when asked)",
    )
    export.add_argument(
        "--wpml-drone",
        default="m3e",
        choices=sorted(WPML_DRONES),
        help="the DJI aircraft of --format wpml (its enum values and gimbal range; default m3e)",
    )
    export.add_argument(
        "--no-check",
        action="store_true",
        help="skip the safety check (never for flying: for inspecting a bad plan)",
    )
    export.set_defaults(func=_export)

    check = subparsers.add_parser(
        "check",
        help="validate a site file (and its files) or a survey (and its flights' safety)",
        description="Validate a site file with every file it references (GeoJSON, meshes) and print a summary, "
        "or split a survey.json and safety-check every flight. Exit 0 when valid, 2 for bad input, "
        "4 for an unsafe flight.",
    )
    check.add_argument("file", metavar="SITE_OR_SURVEY", help="site.yaml / site.json, or survey.json")
    check.set_defaults(func=_check)
