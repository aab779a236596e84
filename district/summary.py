"""The district summary: ``district.json``, ``district.md``, one KML and one GeoJSON, an overview picture.

Totals count photos, batteries (one flight is one battery) and flight hours. The surveys are
ordered nearest-neighbour from the depot (the site's ``takeoff``, else the origin), and the
vehicle-days follow from the flight time, a battery swap per flight and the transit between
take-off points (``WORKDAY_H``, ``SWAP_MIN``, ``TRANSIT_KM_H``: assumptions, named here).
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from district.runner import DISTRICT_JSON, DistrictRun, write_json_atomic
from planning.tile import Tile

__all__ = [
    "SWAP_MIN",
    "TRANSIT_KM_H",
    "WORKDAY_H",
    "nearest_neighbour_order",
    "totals",
    "write_district_json",
    "write_summary",
]

WORKDAY_H = 8.0  # a crew's flying day, set-up and breaks included in the other terms
SWAP_MIN = 5.0  # landing, battery swap, checks and take-off again, per flight after the first
TRANSIT_KM_H = 12.0  # moving the crew between take-off points in a city (walking with a case, or a van)
KML_NS = "http://www.opengis.net/kml/2.2"


def nearest_neighbour_order(
    points: dict[str, tuple[float, float]], depot: tuple[float, float]
) -> tuple[list[str], float]:
    """Survey order by nearest neighbour from the depot, and the transit length (m) including the way back.

    >>> nearest_neighbour_order({"a": (10.0, 0.0), "b": (1.0, 0.0)}, (0.0, 0.0))
    (['b', 'a'], 20.0)
    >>> nearest_neighbour_order({}, (0.0, 0.0))
    ([], 0.0)
    """
    ids = sorted(points)  # ties go to the smaller id
    xy = np.array([points[b] for b in ids], float).reshape(-1, 2)
    left = np.ones(len(ids), bool)
    here, order, length = np.asarray(depot, float), [], 0.0
    for _ in range(len(ids)):  # O(N) numpy per step: 10 000 surveys in about a second
        dist = np.where(left, np.hypot(*(xy - here).T), np.inf)
        k = int(np.argmin(dist))
        length += float(dist[k])
        here, left[k] = xy[k], False
        order.append(ids[k])
    return order, length + (float(np.hypot(*(here - np.asarray(depot, float)))) if order else 0.0)


def totals(
    run: DistrictRun, depot: tuple[float, float], *, order: bool = True
) -> tuple[dict[str, Any], list[str]]:
    """The district's totals and the survey order (``order=False``: neither order nor transit, which cost
    O(N^2): the running ``district.json`` leaves them to the final one)."""
    records = run.records
    planned = {b: r for b, r in records.items() if r["status"] == "planned"}
    sequence, transit_m = (
        nearest_neighbour_order(
            {b: tuple(r["takeoff_xy"]) for b, r in planned.items() if r.get("takeoff_xy")}, depot
        )
        if order
        else ([], 0.0)
    )
    flights = sum(r["flights"] for r in planned.values())
    flight_h = sum(r["flight_time_s"] for r in planned.values()) / 3600.0
    swaps_h = max(flights - len(planned), 0) * SWAP_MIN / 60.0
    transit_h = transit_m / 1000.0 / TRANSIT_KM_H
    plan_s = [r["plan_s"] for r in records.values() if r["status"] == "planned" and not r.get("resumed")]
    return {
        "buildings": len(records),
        "planned": len(planned),
        "failed": sum(1 for r in records.values() if r["status"] == "failed"),
        "resumed": sum(1 for r in records.values() if r.get("resumed")),
        "photos": sum(r["photos"] for r in planned.values()),
        "flights": flights,
        "batteries": flights,
        "flight_hours": round(flight_h, 2),
        "transit_km": round(transit_m / 1000.0, 2),
        "vehicle_days": round((flight_h + swaps_h + transit_h) / WORKDAY_H, 2),
        "plan_s_sum": round(sum(plan_s), 1),
        "plan_s_per_building": round(sum(plan_s) / len(plan_s), 2) if plan_s else None,
        "wall_s": round(run.wall_s, 1),
        "engine": run.engine,
        "cpus": run.cpus,
    }, sequence


def write_district_json(run: DistrictRun, tile: Tile, *, final: bool = True) -> Path:
    """``OUT/district.json``: every building's record, the totals and (``final``) the order.

    While the run goes on it is rewritten every few seconds without the order (see ``totals``).
    """
    depot = tile.geo.depot_xy or (0.0, 0.0)
    summary, order = totals(run, depot, order=final)
    records = {b: run.records[b] for b in tile.geo.target_ids if b in run.records}
    path = run.out / DISTRICT_JSON
    write_json_atomic(
        path,
        {
            "site": tile.geo.site.source_path,
            "depot_xy": list(depot),
            "buildings": records,
            "totals": summary,
            "order": order,
            "assumptions": {"workday_h": WORKDAY_H, "swap_min": SWAP_MIN, "transit_km_h": TRANSIT_KM_H},
        },
    )
    return path


def write_summary(run: DistrictRun, tile: Tile) -> list[Path]:
    """Every summary file: ``district.json``, ``.md``, ``.geojson``, ``.kml`` and ``.png``."""
    paths = [write_district_json(run, tile)]
    summary, order = totals(run, tile.geo.depot_xy or (0.0, 0.0))
    paths.append(_write_geojson(run, tile))
    paths.append(_write_kml(run, tile))
    paths.append(_write_picture(run, tile, order))
    paths.append(_write_markdown(run, tile, summary, order))
    return paths


def _planned_dirs(run: DistrictRun, tile: Tile) -> list[tuple[str, Path]]:
    return [
        (b, run.out / run.records[b]["dir"])
        for b in tile.geo.target_ids
        if b in run.records and run.records[b]["status"] == "planned"
    ]


def _write_geojson(run: DistrictRun, tile: Tile) -> Path:
    """Every survey's ``survey.geojson`` features in one collection, each tagged with its ``building_id``."""
    features = []
    for building_id, folder in _planned_dirs(run, tile):
        path = folder / "survey.geojson"
        if not path.is_file():
            continue
        for feature in json.loads(path.read_text(encoding="utf-8")).get("features", []):
            feature["properties"] = {**(feature.get("properties") or {}), "building_id": building_id}
            features.append(feature)
    out = run.out / "district.geojson"
    out.write_text(json.dumps({"type": "FeatureCollection", "features": features}) + "\n", encoding="utf-8")
    return out


def _write_kml(run: DistrictRun, tile: Tile) -> Path:
    """One KML document, a folder per building holding its ``survey.kml``'s contents."""
    ET.register_namespace("", KML_NS)
    ns = f"{{{KML_NS}}}"
    kml = ET.Element(f"{ns}kml")
    doc = ET.SubElement(kml, f"{ns}Document")
    ET.SubElement(doc, f"{ns}name").text = f"district {Path(tile.geo.site.source_path).parent.name}"
    for building_id, folder in _planned_dirs(run, tile):
        path = folder / "survey.kml"
        if not path.is_file():
            continue
        source = ET.parse(path).getroot().find(f"{ns}Document")
        if source is None:
            continue
        group = ET.SubElement(doc, f"{ns}Folder")
        ET.SubElement(group, f"{ns}name").text = building_id
        for child in source:
            if child.tag != f"{ns}name":
                group.append(child)
    ET.indent(kml)
    out = run.out / "district.kml"
    out.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(kml, encoding="unicode") + "\n",
        encoding="utf-8",
    )
    return out


def _write_picture(run: DistrictRun, tile: Tile, order: list[str]) -> Path:
    """Plan view: every building (targets by status), the take-off points, the survey order."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import shapely

    colours = {"planned": "#4caf50", "failed": "#e53935"}
    fig, ax = plt.subplots(figsize=(9, 9), dpi=110)
    for b in tile.geo.buildings:
        status = run.records.get(b.id, {}).get("status")
        colour = colours.get(status or "", "#bdbdbd")
        for poly in shapely.get_parts(b.footprint):
            x, y = poly.exterior.xy
            ax.fill(x, y, color=colour, alpha=0.8 if status else 0.5, linewidth=0.3, edgecolor="#424242")
    for ob in tile.geo.obstacles:
        x, y = shapely.get_parts(ob.footprint)[0].exterior.xy
        ax.fill(x, y, color="#2e7d32", alpha=0.25, linewidth=0)
    depot = tile.geo.depot_xy or (0.0, 0.0)
    pts = [depot] + [tuple(run.records[b]["takeoff_xy"]) for b in order] + [depot]
    ax.plot(
        [p[0] for p in pts], [p[1] for p in pts], "-", color="#1565c0", linewidth=0.8, label="survey order"
    )
    ax.plot([p[0] for p in pts[1:-1]], [p[1] for p in pts[1:-1]], "^", color="#1565c0", markersize=3)
    ax.plot(*depot, "s", color="black", label="depot")
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    failed = sum(1 for r in run.records.values() if r["status"] == "failed")
    planned = sum(1 for r in run.records.values() if r["status"] == "planned")
    ax.set_title(f"{planned} planned (green), {failed} failed (red), grey: not targets")
    ax.legend(loc="lower right")
    out = run.out / "district.png"
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


def _write_markdown(run: DistrictRun, tile: Tile, summary: dict[str, Any], order: list[str]) -> Path:
    """``district.md``: totals, then a row per building, failures with their one-line error."""
    depot = tile.geo.depot_xy or (0.0, 0.0)
    k = tile.geo.site.plan.k
    clearance = tile.geo.site.plan.min_clearance_m
    lines = [
        f"# District: {tile.geo.site.source_path}",
        "",
        f"- buildings: {summary['buildings']} targets, {summary['planned']} planned, "
        f"{summary['failed']} failed"
        f" ({summary['resumed']} kept from an earlier run)",
        f"- photos: {summary['photos']}; batteries (flights): {summary['batteries']}; "
        f"flight time: {summary['flight_hours']:.2f} h",
        f"- survey order: nearest neighbour from the depot ({depot[0]:.0f}, {depot[1]:.0f}) m, "
        f"{summary['transit_km']:.2f} km between take-off points",
        f"- vehicle-days: {summary['vehicle_days']:.2f} (one vehicle, {WORKDAY_H:g} h days, "
        f"{SWAP_MIN:g} min per "
        f"battery swap, {TRANSIT_KM_H:g} km/h between sites)",
        f"- planned on {summary['engine']} ({summary['cpus']} CPUs) in {summary['wall_s']:.1f} s; "
        f"planning time summed over buildings {summary['plan_s_sum']:.1f} s",
        f"- clearance: every flight written passed the safety check ({clearance:g} m from every solid of "
        "the site model, vertically too); a building whose flights do not is failed",
        "",
        f"| # | building | status | photos | flights | flight min | wall seen by >= {k} | plan s "
        "| notes | error |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    rank = {b: i + 1 for i, b in enumerate(order)}
    for building_id in tile.geo.target_ids:
        r = run.records.get(building_id)
        if r is None:
            lines.append(f"| | {building_id} | not run | | | | | | | |")
            continue
        cover = "" if r.get("coverage") is None else f"{100 * r['coverage']:.1f} %"
        error = (r.get("error") or "").replace("|", "\\|")
        note = f"{len(r.get('notes') or [])}" if r["status"] == "planned" else ""
        lines.append(
            f"| {rank.get(building_id, '')} | [{building_id}]({r['dir']}/) | {r['status']}"
            f"{' (kept)' if r.get('resumed') else ''} | {r['photos']} | {r['flights']} | "
            f"{r['flight_time_s'] / 60:.1f} | {cover} | {r['plan_s']:.1f} | {note} | {error} |"
        )
    lines += ["", "![overview](district.png)", ""]
    out = run.out / "district.md"
    out.write_text("\n".join(lines), encoding="utf-8")
    return out
