"""The crowded-site judge must catch what it is there to catch, on hand-made sites and plans.

A 10 x 8 m, 6 m block in a 0.5 m DSM (local ENU) with a tree crown 1.5 m off its south wall, a
DSM-only neighbour 4 m east of it and a DSM-only wall 1 m north of it; flight files are written
by hand in QGroundControl's format. Nothing here comes from the planner.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from pyproj import Transformer

sys.path.insert(0, str(Path(__file__).resolve().parent))
import crowded_checks as checks

LAT0, LON0, ALT0 = 47.0, 8.0, 400.0
LOCAL = f"+proj=aeqd +lat_0={LAT0} +lon_0={LON0} +x_0=0 +y_0=0 +datum=WGS84 +units=m"
TO_WGS = Transformer.from_crs(LOCAL, "EPSG:4326", always_xy=True)
TREE = (0.0, -7.0, 1.5, 3.0, 8.0)  # x, y, crown radius, crown base, top


def _lonlat(x: float, y: float) -> tuple[float, float]:
    lon, lat = TO_WGS.transform(x, y)
    return float(lon), float(lat)


def _ring(coords: list[tuple[float, float]]) -> list[list[float]]:
    pts = [list(_lonlat(x, y)) for x, y in coords]
    return [*pts, pts[0]]


def _dsm(slope: float = 0.0) -> trimesh.Trimesh:
    xs = np.arange(-25.0, 25.01, 0.5)
    gx, gy = np.meshgrid(xs, xs)
    z = slope * gx  # the ground
    z = np.where((np.abs(gx) <= 5) & (np.abs(gy) <= 4), 6.0, z)  # the target
    z = np.where((gx >= 9) & (gx <= 19) & (gy >= -3) & (gy <= 6), 10.0, z)  # neighbour 4 m east
    z = np.where((np.abs(gx) <= 5) & (gy >= 5) & (gy <= 7), 8.0, z)  # a wall 1 m north
    x0, y0, r, base, top = TREE
    r2 = ((gx - x0) ** 2 + (gy - y0) ** 2) / r**2
    z = np.where(r2 <= 1.0, np.maximum(z, base + (top - base) * np.sqrt(np.clip(1 - r2, 0, None))), z)
    n = len(xs)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return trimesh.Trimesh(np.column_stack([gx.ravel(), gy.ravel(), z.ravel()]), faces, process=False)


def _site(
    folder: Path, levels: list[tuple[list[tuple[float, float]], float]], extra: str = "", slope: float = 0.0
) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    feats = [
        {
            "type": "Feature",
            "properties": {"name": f"L{i}", "height": h},
            "geometry": {"type": "Polygon", "coordinates": [_ring(c)]},
        }
        for i, (c, h) in enumerate(levels)
    ]
    (folder / "building.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    _dsm(slope).export(folder / "dsm.obj")
    (folder / "site.yaml").write_text(
        f"origin: {{lat: {LAT0}, lon: {LON0}, alt: {ALT0}}}\nbuilding: building.geojson\nmesh: dsm.obj\n"
        "camera: {preset: dji-phantom-4-pro}\n"
        "plan: {k: 3, distance_m: 8, min_clearance_m: 2, gps_error_m: 1}\n" + extra
    )
    return folder / "site.yaml"


BOX = [(-5.0, -4.0), (5.0, -4.0), (5.0, 4.0), (-5.0, 4.0)]


def _plan(out: Path, home: tuple[float, float], path: list[tuple], fence: list | None = None) -> None:
    """One flight: take-off at home to the first altitude, then (x, y, alt[, heading, pitch]) with a
    photo wherever a heading is given, and a landing at home."""
    items = []
    hx, hy = home
    lon, lat = _lonlat(hx, hy)
    items.append({"command": 22, "frame": 3, "params": [0, 0, 0, None, lat, lon, path[0][2]]})
    for p in path:
        lon, lat = _lonlat(p[0], p[1])
        heading = p[3] if len(p) > 3 else None
        if heading is not None:
            items.append({"command": 1000, "frame": 2, "params": [p[4], 0.0, None, None, 12, 0, 0]})
        items.append({"command": 16, "frame": 3, "params": [0, 0.5, 0, heading, lat, lon, p[2]]})
        if heading is not None:
            items.append({"command": 2000, "frame": 2, "params": [0, 0, 1, 0, 0, 0, 0]})
    lon, lat = _lonlat(hx, hy)
    items.append({"command": 21, "frame": 3, "params": [0, 0, 0, None, lat, lon, 0]})
    fence = fence or [(-24, -24), (24, -24), (24, 24), (-24, 24)]
    doc = {
        "fileType": "Plan",
        "mission": {"plannedHomePosition": [lat, lon, ALT0], "items": items},
        "geoFence": {
            "version": 2,
            "polygons": [
                {"inclusion": True, "polygon": [[_lonlat(x, y)[1], _lonlat(x, y)[0]] for x, y in fence]}
            ],
        },
    }
    (out / "plans").mkdir(parents=True, exist_ok=True)
    (out / "plans" / "flight-01.plan").write_text(json.dumps(doc))


@pytest.fixture(scope="module")
def box_site(tmp_path_factory) -> tuple[Path, checks.Site, checks.Judge]:
    site_yaml = _site(tmp_path_factory.mktemp("box"), [(BOX, 6.0)])
    site = checks.load_site(site_yaml)
    return site_yaml, site, checks.Judge.of(site)


def test_a_leg_through_a_tree_crown_is_caught_and_one_beside_it_is_not(box_site, tmp_path):
    _, site, judge = box_site
    _plan(tmp_path / "a", (-15.0, -15.0), [(-15, -7, 5), (-10, -7, 5), (10, -7, 5), (10, -15, 5)])
    c = checks.flight_clearance(judge, checks.load_flights(tmp_path / "a", site)[0])
    assert len(c.legs_under) == 1 and "item 3" in c.legs_under[0], c.legs_under
    assert c.min_m == 0.0 and abs(c.xyz[0]) < 1.5, (c.min_m, c.xyz)
    _plan(tmp_path / "b", (-15.0, -15.0), [(-15, -12, 5), (10, -12, 5)])  # 3.5 m from the crown
    c = checks.flight_clearance(judge, checks.load_flights(tmp_path / "b", site)[0])
    assert c.legs_under == [] and 2.0 < c.min_m <= 3.6, (c.legs_under, c.min_m)
    # over the crown: 1 m above its top is under, 3 m above it is clear (vertical clearance counts)
    for alt, bad in ((9.0, True), (11.0, False)):
        _plan(
            tmp_path / f"o{alt}", (-15.0, -15.0), [(-15, -7, alt), (-6, -7, alt), (6, -7, alt), (6, -15, alt)]
        )
        c = checks.flight_clearance(judge, checks.load_flights(tmp_path / f"o{alt}", site)[0])
        assert bool(c.legs_under) is bad, (alt, c.legs_under, c.min_m)


def test_take_off_column_may_only_touch_the_ground_at_its_foot(box_site, tmp_path):
    _, site, judge = box_site
    _plan(tmp_path / "open", (-15.0, -15.0), [(-15, -15, 12)])
    c = checks.flight_clearance(judge, checks.load_flights(tmp_path / "open", site)[0])
    assert c.legs_under == [], c.legs_under
    _plan(tmp_path / "wall", (-6.0, 0.0), [(-6, 0, 12), (-15, 0, 12)])  # 1 m from the west wall
    c = checks.flight_clearance(judge, checks.load_flights(tmp_path / "wall", site)[0])
    assert any("take-off climb" in u for u in c.legs_under), c.legs_under
    assert any("landing descent" in u for u in c.legs_under), c.legs_under


def test_a_leg_deep_inside_an_undeclared_dsm_block_counts_as_zero(box_site, tmp_path):
    _, site, judge = box_site
    path = [(-15, -15, 5), (14, -15, 5), (14, -0.5, 5), (14, 3.0, 5), (14, -15, 5)]
    _plan(tmp_path / "in", (-15.0, -15.0), path)  # item 4: wholly inside, >= 2.5 m from every face
    c = checks.flight_clearance(judge, checks.load_flights(tmp_path / "in", site)[0])
    assert c.min_m == 0.0 and any("item 4" in u for u in c.legs_under), c.legs_under


def test_geofence_and_altitude_come_from_the_plan_and_the_site(box_site, tmp_path):
    _, site, judge = box_site
    _plan(
        tmp_path / "f",
        (-15.0, -15.0),
        [(-15, -15, 5), (-15, 20, 5)],
        fence=[(-20, -20), (20, -20), (20, 10), (-20, 10)],
    )
    f = checks.load_flights(tmp_path / "f", site)[0]
    assert checks.flight_clearance(judge, f).outside_fence > 0
    assert site.max_altitude_m == checks.DEFAULT_MAX_ALTITUDE_M


def test_a_photo_behind_a_tree_crown_does_not_see_the_wall_it_hides(box_site):
    _, _, judge = box_site
    walls = checks.wall_samples(judge)
    south = np.isclose(walls.xyz[:, 1], -4.0)
    behind = south & (np.abs(walls.xyz[:, 0]) < 0.6) & (walls.xyz[:, 2] > 3.5) & (walls.xyz[:, 2] < 5.5)
    beside = south & (np.abs(walls.xyz[:, 0]) > 3.5) & (walls.xyz[:, 2] < 4.0)
    assert behind.any() and beside.any()
    cam = checks.Photo(np.array([0.0, -14.0, 3.0]), 0.0, 0.0, 0)
    seen = checks.views(judge, walls, [cam])
    assert (seen[behind] == 0).all(), "the crown does not occlude"
    assert (seen[beside] == 1).all(), "the wall beside the crown is not seen"
    away = checks.views(judge, walls, [checks.Photo(cam.xyz, 180.0, 0.0, 0)])
    assert away.sum() == 0, "a camera facing away sees the wall"
    far = checks.views(judge, walls, [checks.Photo(np.array([-20.0, -4.0 - 25.0, 3.0]), 30.0, 0.0, 0)])
    assert far.sum() == 0, "beyond 3 x distance_m still counts"


def test_the_bound_leaves_out_a_wall_one_metre_from_a_neighbour(box_site):
    _, site, judge = box_site
    walls = checks.wall_samples(judge)
    possible = checks.possible_views(judge, walls)
    north_low = np.isclose(walls.xyz[:, 1], 4.0) & (walls.xyz[:, 2] < 3.0) & (np.abs(walls.xyz[:, 0]) < 3.0)
    west = np.isclose(walls.xyz[:, 0], -5.0) & (walls.xyz[:, 2] < 5.0)
    assert north_low.any() and west.any()
    assert (possible[north_low] < site.k).all(), possible[north_low]
    assert (possible[west] >= site.k).all(), possible[west]


def test_a_roof_left_out_is_caught_at_its_level(tmp_path):
    upper = [(-5.0, -4.0), (0.0, -4.0), (0.0, 4.0), (-5.0, 4.0)]
    site_yaml = _site(tmp_path / "setback", [(BOX, 6.0), (upper, 10.0)])
    site = checks.load_site(site_yaml)
    judge = checks.Judge.of(site)
    roofs = checks.roof_samples(judge)
    lower = roofs.level == 0
    assert np.isclose(roofs.area[lower].sum(), 40.0, rtol=0.05)  # the exposed terrace only
    # from the west, looking down at the upper roof: the upper block hides the lower terrace
    over_upper = [checks.Photo(np.array([-12.0, 0.0, 16.0]), 90.0, -45.0, i) for i in range(3)]
    seen = checks.views(judge, roofs, over_upper)
    assert (seen[~lower] >= 3).mean() > 0.98
    assert (seen[lower] >= 1).sum() == 0, "the lower roof counted as seen through the upper block"
    walls = checks.wall_samples(judge)
    # the shared west wall counts once, not once per level
    west = np.isclose(walls.xyz[:, 0], -5.0)
    assert np.isclose(walls.area[west].sum(), 8.0 * 10.0, rtol=0.05)


def test_camera_fields_of_view_come_from_the_site_file():
    h, v = checks.camera_fov({"camera": {"preset": "dji-mavic-3"}})
    assert math.isclose(h, math.degrees(2 * math.atan(17.3 / 24.58)), rel_tol=1e-6)
    assert math.isclose(v, math.degrees(2 * math.atan(13.0 / 24.58)), rel_tol=1e-6)
    assert checks.camera_fov({"camera": {"hfov_deg": 60, "vfov_deg": 45}}) == (60.0, 45.0)
    h, _ = checks.camera_fov({"camera": {"sensor_width_mm": 10, "sensor_height_mm": 5, "focal_length_mm": 5}})
    assert math.isclose(h, 90.0)


def test_wall_bottoms_follow_the_dem(tmp_path):
    import rasterio
    from rasterio import Affine

    folder = tmp_path / "dem"
    site_yaml = _site(folder, [(BOX, 14.0)], extra="dem: dem.tif\n", slope=0.5)
    fwd = Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    ex, ey = fwd.transform(LON0, LAT0)
    xs = np.arange(-40, 40, 1.0)
    gx, _ = np.meshgrid(xs + 0.5, xs[::-1] + 0.5)
    dem = (ALT0 + 0.5 * gx).astype("float32")  # rises 0.5 m per metre east
    with rasterio.open(
        folder / "dem.tif",
        "w",
        driver="GTiff",
        width=80,
        height=80,
        count=1,
        dtype="float32",
        crs="EPSG:32632",
        transform=Affine(1.0, 0.0, ex - 40, 0.0, -1.0, ey + 40),
    ) as dst:
        dst.write(dem, 1)
    site = checks.load_site(site_yaml)
    walls = checks.wall_samples(checks.Judge.of(site))
    west = walls.xyz[np.isclose(walls.xyz[:, 0], -5.0)]
    east = walls.xyz[np.isclose(walls.xyz[:, 0], 5.0)]
    assert west[:, 2].min() < -1.5 and east[:, 2].min() > 2.5, (west[:, 2].min(), east[:, 2].min())
