"""A CityJSON file without ``building_id`` as a district tile: targets by id, polygon and radius.

The expected targets are computed here from ``city.json`` with plain JSON, shapely and pyproj:
each building's footprint is its LoD 0 surface (the reader takes the best-LoD solid's shadow),
its centre that polygon's centroid in RD New, the origin put into RD New by pyproj. A guard
keeps every centre well off each selection's edge, so the two footprints cannot disagree.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from pyproj import Transformer

from missions.site import read_tile

REPO = Path(__file__).resolve().parents[2]
SITE = REPO / "examples" / "sites" / "delft-cityjson"
ORIGIN = (52.0068362, 4.3218682, -0.73)  # lat, lon, alt (NAP): about the middle of the excerpt
GUARD_M = 2.0  # no centre this close to a selection's edge
RD = "EPSG:28992"  # the horizontal part of the file's EPSG:7415


def lod0_centres() -> dict[str, shapely.Point]:
    """Each Building's LoD 0 footprint centroid in RD New (metres), from the file's own transform."""
    data = json.loads((SITE / "city.json").read_text())
    t = data["transform"]
    verts = np.asarray(data["vertices"], float) * t["scale"] + np.asarray(t["translate"])
    centres = {}
    for object_id, obj in data["CityObjects"].items():
        if obj["type"] != "Building":
            continue
        [lod0] = [g for g in obj["geometry"] if g["lod"] == "0"]
        polygons = [
            shapely.Polygon(verts[s[0]][:, :2], [verts[r][:, :2] for r in s[1:]]) for s in lod0["boundaries"]
        ]
        centres[object_id] = shapely.union_all(polygons).centroid
    return centres


def origin_rd() -> shapely.Point:
    x, y = Transformer.from_crs("EPSG:4326", RD, always_xy=True).transform(ORIGIN[1], ORIGIN[0])
    return shapely.Point(x, y)


def write_site(tmp_path: Path, extra: str) -> Path:
    """The shipped example without its ``building_id`` (a tile), with ``extra`` lines added."""
    site = tmp_path / "site"
    shutil.copytree(SITE, site)
    lines = [
        line
        for line in (site / "site.yaml").read_text().splitlines()
        if not line.startswith(("building_id", "neighbour_radius_m"))
    ]
    (site / "site.yaml").write_text("\n".join([*lines, extra, ""]))
    return site / "site.yaml"


ORIGIN_LINE = f"origin: {{lat: {ORIGIN[0]}, lon: {ORIGIN[1]}, alt: {ORIGIN[2]}}}"


def within(radius_m: float) -> list[str]:
    """The ids whose centre lies within radius_m of the origin (guarded), in file order."""
    o = origin_rd()
    gaps = {i: c.distance(o) for i, c in lod0_centres().items()}
    assert all(abs(g - radius_m) > GUARD_M for g in gaps.values()), gaps
    return [i for i, g in gaps.items() if g <= radius_m]


def test_a_radius_selects_the_buildings_round_the_origin(tmp_path: Path) -> None:
    expected = within(20.0)
    assert 2 <= len(expected) <= 3
    tile = read_tile(write_site(tmp_path, f"{ORIGIN_LINE}\ntargets: {{radius_m: 20}}"))
    assert tile is not None
    assert list(tile.target_ids) == expected
    # every building is in the tile (the rest are obstacles) and its LoD mesh in the site mesh
    assert {b.id for b in tile.buildings} == set(lod0_centres())
    assert tile.site_mesh is not None
    assert tile.frame.altitude_amsl_m == pytest.approx(ORIGIN[2])


def test_targets_in_selects_by_cityobject_id(tmp_path: Path) -> None:
    ids = list(lod0_centres())
    wanted = [ids[-1], ids[0]]
    tile = read_tile(write_site(tmp_path, f"targets: {{in: [{wanted[0]}, {wanted[1]}]}}"))
    assert tile is not None
    assert list(tile.target_ids) == [ids[0], ids[-1]]  # in file order
    assert len(tile.buildings) == len(ids)


def test_a_polygon_selects_the_buildings_whose_centre_is_inside(tmp_path: Path) -> None:
    centres = lod0_centres()
    # a ring round the second building's centre, 12 m out, in lon/lat
    area = list(centres.values())[1].buffer(12.0, quad_segs=4)
    lon, lat = Transformer.from_crs(RD, "EPSG:4326", always_xy=True).transform(*area.exterior.xy)
    ring = ", ".join(f"[{a:.9f}, {b:.9f}]" for a, b in zip(lon, lat, strict=True))
    assert all(area.exterior.distance(c) > GUARD_M for c in centres.values())
    expected = [i for i, c in centres.items() if area.contains(c)]
    assert len(expected) >= 1
    tile = read_tile(write_site(tmp_path, f"targets: {{polygon: [{ring}]}}"))
    assert tile is not None
    assert list(tile.target_ids) == expected


def test_every_building_a_part_from_its_ground_to_its_top(tmp_path: Path) -> None:
    """Heights as for one target's neighbours: the prism stands 0 m above ground up to the LoD's rise."""
    data = json.loads((SITE / "city.json").read_text())
    t = data["transform"]
    z = np.asarray(data["vertices"], float)[:, 2] * t["scale"][2] + t["translate"][2]
    tile = read_tile(write_site(tmp_path, ""))
    assert tile is not None and len(tile.target_ids) == len(tile.buildings)  # no targets: all
    for b in tile.buildings:
        used = lod_indices(data, b.id, "2.2")
        [part] = b.parts
        assert part.min_height_m == 0.0
        assert part.height_m == pytest.approx(np.ptp(z[used]), abs=1e-6)


PLAN = [sys.executable, "-m", "archcapture", "plan"]


def lod_indices(data: dict[str, Any], building_id: str, lod: str) -> list[int]:
    """The vertex indices of a building's parts' geometry at ``lod``."""
    used: set[int] = set()

    def walk(x: Any) -> None:
        if isinstance(x, int):
            used.add(x)
        else:
            for y in x:
                walk(y)

    for child in data["CityObjects"][building_id]["children"]:
        for g in data["CityObjects"][child]["geometry"]:
            if g["lod"] == lod:
                walk(g["boundaries"])
    return sorted(used)


def run_plan(site: Path, out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*PLAN, str(site), "-o", str(out), "--serial", "--report", "none", "--no-progress", "--no-evaluate"],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=REPO,
    )


def test_a_radius_plans_a_survey_per_target(tmp_path: Path) -> None:
    expected = within(20.0)
    site = write_site(tmp_path, f"{ORIGIN_LINE}\ntargets: {{radius_m: 20}}")
    done = run_plan(site, tmp_path / "out")
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((tmp_path / "out" / "district.json").read_text())
    assert sorted(summary["buildings"]) == sorted(expected)
    for building_id in expected:
        assert summary["buildings"][building_id]["status"] == "planned", summary["buildings"][building_id]
        survey = json.loads((tmp_path / "out" / building_id / "survey.json").read_text())
        assert any(i["kind"] == "photo" for m in survey["missions"] for i in m["items"])


BAD = [
    ("radius without origin", "targets: {radius_m: 20}", "site.yaml: origin: targets.radius_m"),
    (
        "radius selecting nothing",
        f"{ORIGIN_LINE}\ntargets: {{radius_m: 3}}",
        "site.yaml: targets.radius_m: selects no",
    ),
    (
        "unknown id",
        "targets: {in: [NL.IMBAG.Pand.0]}",
        "site.yaml: targets.in[0]: 'NL.IMBAG.Pand.0' matches no",
    ),
    (
        "polygon selecting nothing",
        "targets: {polygon: [[4.0, 52.0], [4.001, 52.0], [4.001, 52.001], [4.0, 52.0]]}",
        "site.yaml: targets.polygon: selects no building of",
    ),
    ("a property", "building_id_property: identificatie", "site.yaml: building_id_property: a CityJSON tile"),
    ("two filters", f"{ORIGIN_LINE}\ntargets: {{radius_m: 20, in: [a]}}", "site.yaml: targets: "),
]


@pytest.mark.parametrize(("name", "extra", "expected"), BAD, ids=[b[0] for b in BAD])
def test_a_bad_selection_is_one_line_exit_2(tmp_path: Path, name: str, extra: str, expected: str) -> None:
    if name == "radius selecting nothing":
        assert within(3.0) == []
    done = run_plan(write_site(tmp_path, extra), tmp_path / "out")
    assert done.returncode == 2, (name, done.stdout, done.stderr)
    assert "Traceback" not in done.stderr
    [line] = done.stderr.strip().splitlines()
    assert expected in line, line
    assert not (tmp_path / "out").exists()


def test_a_radius_selects_in_a_geojson_tile_too(tmp_path: Path) -> None:
    """Three 8 m squares 0, 30 and 60 m east of the origin (placed with pyproj's geodesic): 45 m picks two."""
    from pyproj import Geod

    lat0, lon0 = 47.3977, 8.5456
    geod = Geod(ellps="WGS84")
    features = []
    for name, east_m in (("A", 0.0), ("B", 30.0), ("C", 60.0)):
        corners = []
        for dx, dy in ((-4, -4), (4, -4), (4, 4), (-4, 4), (-4, -4)):
            lon, lat, _ = geod.fwd(lon0, lat0, 90.0, east_m + dx)
            lon, lat, _ = geod.fwd(lon, lat, 0.0 if dy > 0 else 180.0, abs(dy))
            corners.append([lon, lat])
        features.append(
            {
                "type": "Feature",
                "properties": {"building_id": name, "height": 6.0},
                "geometry": {"type": "Polygon", "coordinates": [corners]},
            }
        )
    folder = tmp_path / "geojson"
    folder.mkdir()
    (folder / "b.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    site = folder / "site.yaml"
    site.write_text(f"building: b.geojson\norigin: {{lat: {lat0}, lon: {lon0}}}\ntargets: {{radius_m: 45}}\n")
    tile = read_tile(site)
    assert tile is not None and tile.target_ids == ("A", "B")
