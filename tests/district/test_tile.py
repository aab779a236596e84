"""Many buildings in one site file: grouping, targets, bad input, and the tile's one site model."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import shapely

from missions.errors import SiteError
from missions.site import read_tile
from planning.sitemodel import MODEL_MARGIN_M
from planning.tile import build_tile, neighbourhood_model, tile_scene

REPO = Path(__file__).resolve().parents[2]
TILE = REPO / "examples" / "sites" / "helsinki-district"
LON, LAT = 8.5456, 47.3977
M = 1e-5  # about 0.75 m of longitude and 1.1 m of latitude here


def box(x: float, y: float, w: float = 10.0, h: float = 10.0) -> list[list[list[float]]]:
    """A rectangle ``w`` x ``h`` (in units of M) at (x, y) (units of M) from (LON, LAT), as GeoJSON rings."""
    x0, y0 = LON + x * M, LAT + y * M
    x1, y1 = x0 + w * M, y0 + h * M
    return [[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]]


def feature(
    building: str | None, rings: list, height: float = 8.0, prop: str = "building_id", **more: object
) -> dict:
    props = {"height": height, **more}
    if building is not None:
        props[prop] = building
    return {"type": "Feature", "properties": props, "geometry": {"type": "Polygon", "coordinates": rings}}


def write(folder: Path, features: list[dict], extra: str = "") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "b.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    site = folder / "site.yaml"
    site.write_text(f"building: b.geojson\n{extra}")
    return site


def street(tmp_path: Path, extra: str = "") -> Path:
    """Three buildings: A (two parts, one set back on top), B 15 m east of A, C 300 m away."""
    return write(
        tmp_path,
        [
            feature("A", box(0, 0, 20, 20), 6.0),
            feature("A", box(5, 5, 10, 10), 12.0, **{"building:part": "yes"}),
            feature("B", box(40, 0), 9.0),
            feature("C", box(400, 0), 9.0),
        ],
        extra,
    )


def test_features_group_into_buildings_and_every_building_is_a_target(tmp_path: Path) -> None:
    geo = read_tile(street(tmp_path))
    assert geo is not None
    assert [b.id for b in geo.buildings] == ["A", "B", "C"] and geo.target_ids == ("A", "B", "C")
    assert [len(b.parts) for b in geo.buildings] == [2, 1, 1]


def test_a_file_without_ids_stays_one_building(tmp_path: Path) -> None:
    assert read_tile(write(tmp_path, [feature(None, box(0, 0)), feature(None, box(20, 0))])) is None


def test_building_id_property_names_another_property(tmp_path: Path) -> None:
    site = write(
        tmp_path,
        [feature("p1", box(0, 0), prop="identificatie"), feature("p2", box(40, 0), prop="identificatie")],
        "building_id_property: identificatie\n",
    )
    geo = read_tile(site)
    assert geo is not None and geo.target_ids == ("p1", "p2")


def test_targets_by_id_and_by_polygon(tmp_path: Path) -> None:
    geo = read_tile(street(tmp_path / "ids", "targets: {in: [B, C]}\n"))
    assert geo is not None and geo.target_ids == ("B", "C") and len(geo.buildings) == 3
    x0, y0, x1, y1 = LON - 5 * M, LAT - 5 * M, LON + 60 * M, LAT + 30 * M
    ring = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]
    geo = read_tile(street(tmp_path / "poly", f"targets: {{polygon: {json.dumps(ring)}}}\n"))
    assert geo is not None and geo.target_ids == ("A", "B")


def test_the_frame_does_not_move_with_the_targets(tmp_path: Path) -> None:
    """The default origin is the centre of every building, so filtering targets never moves a survey."""
    a = read_tile(street(tmp_path / "all"))
    b = read_tile(street(tmp_path / "one", "targets: {in: [C]}\n"))
    assert a is not None and b is not None
    assert (a.frame.latitude_deg, a.frame.longitude_deg) == (b.frame.latitude_deg, b.frame.longitude_deg)


def test_the_tile_model_is_built_once_and_each_building_reads_its_neighbourhood(tmp_path: Path) -> None:
    geo = read_tile(street(tmp_path))
    assert geo is not None
    tile = build_tile(geo)
    assert sorted(o for o in tile.owners if o) == ["A", "A", "B", "C"]
    model = neighbourhood_model(tile, "A")
    targets = [s for s in model.solids if s.target]
    others = [s.label for s in model.solids if not s.target]
    assert len(targets) == 2 and {s.top_m for s in targets} == {6.0, 12.0}
    assert others == ["building B"]  # C is 290 m away, beyond MODEL_MARGIN_M
    assert shapely.distance(geo.building("C").footprint, geo.building("A").footprint) > MODEL_MARGIN_M
    scene = tile_scene(tile, "B")
    assert scene.name == "B" and [o.label for o in scene.obstacles] == ["building A", "building A"]
    assert scene.takeoff_xy is None  # the site's takeoff is the district's depot


def test_the_shipped_tile_has_at_least_200_buildings() -> None:
    geo = read_tile(TILE / "site.yaml")
    assert geo is not None and len(geo.target_ids) >= 200 and len(geo.obstacles) > 0


@pytest.mark.parametrize(
    ("case", "field"),
    [
        ("prop_nobody_has", "building_id_property"),
        ("unknown_target", "targets.in[1]"),
        ("polygon_selects_nothing", "targets.polygon"),
        ("feature_without_id", "features[1].properties.building_id"),
        ("both_filters", "targets"),
        ("targets_without_ids", "targets"),
    ],
)
def test_bad_district_input_is_one_line_exit_2(tmp_path: Path, case: str, field: str) -> None:
    far = [
        [LON + 1e-3, LAT + 1e-3],
        [LON + 2e-3, LAT + 1e-3],
        [LON + 2e-3, LAT + 2e-3],
        [LON + 1e-3, LAT + 1e-3],
    ]
    sites = {
        "prop_nobody_has": lambda: street(tmp_path, "building_id_property: identificatie\n"),
        "unknown_target": lambda: street(tmp_path, "targets: {in: [A, Z]}\n"),
        "polygon_selects_nothing": lambda: street(tmp_path, f"targets: {{polygon: {json.dumps(far)}}}\n"),
        "feature_without_id": lambda: write(tmp_path, [feature("A", box(0, 0)), feature(None, box(40, 0))]),
        "both_filters": lambda: street(tmp_path, f"targets: {{in: [A], polygon: {json.dumps(far)}}}\n"),
        "targets_without_ids": lambda: write(tmp_path, [feature(None, box(0, 0))], "targets: {in: [A]}\n"),
    }
    site = sites[case]()
    done = subprocess.run(
        [sys.executable, "-m", "archcapture", "plan", str(site), "-o", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert f": {field}: " in lines[0], lines[0]
    with pytest.raises(SiteError):
        read_tile(site)


def test_target_option_needs_a_known_building(tmp_path: Path) -> None:
    site = street(tmp_path)
    done = subprocess.run(
        [sys.executable, "-m", "archcapture", "plan", str(site), "--target", "Q", "-o", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert done.returncode == 2 and "no building 'Q'" in done.stderr and "Traceback" not in done.stderr


def test_a_tile_with_a_reconnaissance_mesh_is_rasterised_once_and_clipped_per_building(
    tmp_path: Path,
) -> None:
    """A DSM-like heightfield over the whole tile (a 6 m block between A and B): each building's
    model holds the mesh's solids clipped to the box round it, and one standing far off is not in A's."""
    import numpy as np
    import trimesh

    site = street(tmp_path)
    geo0 = read_tile(site)
    assert geo0 is not None
    a, c = geo0.building("A").footprint, geo0.building("C").footprint
    xs = np.arange(a.bounds[0] - 20, c.bounds[2] + 20, 1.0)
    ys = np.arange(a.bounds[1] - 20, a.bounds[3] + 20, 1.0)
    xx, yy = np.meshgrid(xs, ys)
    between = geo0.building("B").footprint.centroid
    zz = np.where((abs(xx - (between.x - 10)) < 2) & (abs(yy - between.y) < 2), 6.0, 0.0)  # a kiosk
    ny, nx = zz.shape
    idx = np.arange(nx * ny).reshape(ny, nx)
    quads = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], axis=-1).reshape(-1, 4)
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    mesh = trimesh.Trimesh(np.column_stack([xx.ravel(), yy.ravel(), zz.ravel()]), faces, process=False)
    mesh.export(tmp_path / "dsm.obj")
    frame = geo0.frame
    site.write_text(
        f"origin: {{lat: {frame.latitude_deg}, lon: {frame.longitude_deg}}}\n"
        "building: b.geojson\nmesh: dsm.obj\n"
    )
    geo = read_tile(site)
    assert geo is not None and geo.site_mesh is not None
    tile = build_tile(geo)
    mesh_solids = [s for s in tile.model.solids if s.label == "mesh"]
    assert mesh_solids, "the kiosk is in the tile's model"
    model_a = neighbourhood_model(tile, "A")
    box_a = shapely.box(*a.buffer(MODEL_MARGIN_M).bounds)
    clipped = [s for s in model_a.solids if s.label == "mesh"]
    assert clipped and all(box_a.buffer(1e-6).covers(s.footprint) for s in clipped)
    model_c = neighbourhood_model(tile, "C")
    assert model_c.ground is tile.model.ground  # one terrain raster, shared, not copied
    assert sum(s.footprint.area for s in model_c.solids if s.label == "mesh") < sum(
        s.footprint.area for s in mesh_solids
    )
