"""The site model: DSM heightfields, overhangs, DEM ground, and the planner on crowded, sloped scenes.

Every expected figure is worked out from the scene as built here (a heightfield whose heights are
known cell by cell), not read back from the code under test.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import rasterio
import shapely
import trimesh
from affine import Affine
from scenes import box, make_scene, tree

from missions.safety import check_flight
from missions.split import split_survey
from planning import plan_details
from planning.boundary import roof_surfaces
from planning.evaluate import Photo, check_scene, count_views, evaluate_survey
from planning.obstacles import obstacle_map
from planning.scene import load_scene
from planning.sitemodel import CELL_M, build_site_model

GROUND_TILT = 0.02  # the test DSM's ground rises 2 cm per metre eastwards


def _heightfield(fn, extent: float = 60.0, step: float = 1.0) -> trimesh.Trimesh:
    """A 2.5-D mesh, one vertex per grid node, open at its border (as nadir photogrammetry gives)."""
    axis = np.arange(-extent, extent + step / 2, step)
    xx, yy = np.meshgrid(axis, axis)
    zz = fn(xx, yy)
    n = len(axis)
    vertices = np.column_stack([xx.ravel(), yy.ravel(), zz.ravel()])
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)


def _dsm(xx: np.ndarray, yy: np.ndarray) -> np.ndarray:
    """Ground tilted eastwards, a 20 x 12 x 9 m building at the origin, a 10 m crown 3 m south of it."""
    z = GROUND_TILT * xx
    z = np.where((np.abs(xx) <= 10) & (np.abs(yy) <= 6), 9.0, z)
    crown = np.hypot(xx - 0.0, yy + 11.0) <= 2.0  # 3 m from the south wall
    return np.where(crown, 10.0, z)


def test_dsm_heightfield_becomes_solids_with_its_ground_and_a_tree() -> None:
    mesh = _heightfield(_dsm)
    footprint = box(-10, -6, 10, 6)
    model = build_site_model((), (), footprint, mesh, None)
    # the ground under the filter is the tilted plane, to within a cell's rise and the smoothing
    pts = np.array([[-30.0, 20.0], [25.0, -25.0], [0.0, 30.0]])
    assert np.allclose(model.ground_at(pts), GROUND_TILT * pts[:, 0], atol=0.1)
    # the tree stands in the mesh's obstacles at 6 m, outside the target's smeared zone
    at6 = model.hazards(5.0, 7.0, ("obstacle",))
    assert at6.contains(shapely.Point(0.0, -11.0))
    assert not at6.difference(model.target_zone).contains(shapely.Point(0.0, -20.0))
    # heights are rounded up, never down: the crown's 10 m stands to 10 m at least
    tops = [
        s.top_m
        for s in model.solids
        if s.footprint.contains(shapely.Point(0.0, -11.0)) and s.kind == "obstacle"
    ]
    assert max(tops) >= 10.0
    # flat ground 2 m below a layer does not block it; the tilted ground at 3 m does not either
    assert not model.hazards(2.0, 4.0, ("terrain",)).contains(shapely.Point(-30.0, 0.0))


def test_overhang_leaves_the_gap_below_it_free() -> None:
    ground = trimesh.creation.box(extents=(80, 80, 1.0))
    ground.apply_translation([0, 0, -0.5])
    bridge = trimesh.creation.box(extents=(6, 30, 1.0))
    bridge.apply_translation([20, 0, 6.5])  # from 6 to 7 m
    mesh = trimesh.util.concatenate([ground, bridge])
    model = build_site_model((), (), box(-5, -5, 5, 5), mesh, None)
    under = shapely.Point(20.0, 0.0)
    assert not model.hazards(2.0, 4.0).contains(under)  # nothing stands between 2 and 4 m there
    assert model.hazards(6.2, 6.8).contains(under)  # the deck does
    decks = [s for s in model.solids if s.bottom_m is not None and s.footprint.contains(under)]
    assert decks and min(s.bottom_m for s in decks) <= 6.0 and max(s.top_m for s in decks) >= 7.0


def _write_dem(path: Path, origin_lat: float, origin_lon: float, rise: float = 0.3) -> None:
    """A GeoTIFF in UTM 32N rising ``rise`` metres per metre northwards around the origin."""
    from pyproj import Transformer

    to_utm = Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    e, n = to_utm.transform(origin_lon, origin_lat)
    size, res = 200, 1.0
    rows = np.arange(size)[:, None] * np.ones((1, size))
    north = (size / 2 - rows - 0.5) * res  # row 0 is the northern edge
    heights = (500.0 + rise * north).astype("float32")
    transform = Affine(res, 0, e - size / 2 * res, 0, -res, n + size / 2 * res)
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        height=size,
        width=size,
        count=1,
        dtype="float32",
        crs="EPSG:32632",
        transform=transform,
    ) as dst:
        dst.write(heights, 1)


def _slope_site(tmp_path: Path, rise: float) -> Path:
    """A 20 x 10 m, 9 m building on the DEM of ``_write_dem``; returns its site file."""
    lat, lon = 47.397743, 8.545594
    _write_dem(tmp_path / "dem.tif", lat, lon, rise)
    d = 0.00009  # about 10 m
    ring = [
        [lon - d, lat - 0.5 * d],
        [lon + d, lat - 0.5 * d],
        [lon + d, lat + 0.5 * d],
        [lon - d, lat + 0.5 * d],
    ]
    feature = {
        "type": "Feature",
        "properties": {"height": 9},
        "geometry": {"type": "Polygon", "coordinates": [ring + [ring[0]]]},
    }
    (tmp_path / "building.geojson").write_text(
        __import__("json").dumps({"type": "FeatureCollection", "features": [feature]}), encoding="utf-8"
    )
    (tmp_path / "site.yaml").write_text(
        f"name: slope\norigin: {{lat: {lat}, lon: {lon}, alt: 500.0}}\nbuilding: building.geojson\ndem: dem.tif\n"
        "plan: {k: 3, distance_m: 8, min_clearance_m: 2, gps_error_m: 1, roof: true}\n",
        encoding="utf-8",
    )
    return tmp_path / "site.yaml"


def test_dem_ground_slopes_the_plan_and_every_leg_clears_it(tmp_path: Path) -> None:
    scene = load_scene(_slope_site(tmp_path, 0.3))
    model = scene.site_model
    # the ground is the DEM's: 0.3 m per metre northwards, zero at the origin
    assert model.ground_at(np.array([[0.0, 20.0]]))[0] == pytest.approx(6.0, abs=0.35)
    assert model.ground_at(np.array([[0.0, -20.0]]))[0] == pytest.approx(-6.0, abs=0.35)
    # the building stands on its lowest ground (its south wall, about 5 m south of the origin)
    assert scene.base_m == pytest.approx(-0.3 * 5.5, abs=0.4)
    survey = plan_details(scene).survey
    assert survey.takeoff.z_m == pytest.approx(
        model.ground_at(np.array([[survey.takeoff.x_m, survey.takeoff.y_m]]))[0], abs=0.3
    )
    assert any(p.kind == "terrain" for p in survey.solids)
    for flight in split_survey(survey):
        result = check_flight(flight, survey)
        assert result.ok, result.violations[:3]
        # every position item flies at least min clearance above the ground under it
        for item in flight.items:
            if item.kind.value != "land" and item.kind.value != "takeoff":
                ground = float(model.ground_at(np.array([[item.x_m, item.y_m]]))[0])
                assert item.z_m - ground >= survey.plan.min_clearance_m - 1e-6, item


def _views_of(point: np.ndarray, normal: np.ndarray, survey, hfov: float, vfov: float, rise: float) -> int:
    """Photos whose frustum holds ``point`` within 70 deg of ``normal``, 40 m, and whose sight line
    stays above the plane ground ``z = rise * y`` (the DEM as written, not the planner's model)."""
    n = 0
    for m in survey.missions:
        for ph in m.photos:
            cam = np.array([ph.x_m, ph.y_m, ph.z_m])
            v = point - cam
            dist = float(np.linalg.norm(v))
            if dist > 40.0 or -(v @ normal) < np.cos(np.radians(70.0)) * dist:
                continue
            yaw, pitch = np.radians(ph.heading_deg), np.radians(ph.gimbal_pitch_deg)
            fwd = np.array([np.sin(yaw) * np.cos(pitch), np.cos(yaw) * np.cos(pitch), np.sin(pitch)])
            right = np.array([np.cos(yaw), -np.sin(yaw), 0.0])
            up = np.cross(right, fwd)
            depth = v @ fwd
            if depth <= 0 or abs(v @ right) > np.tan(np.radians(hfov / 2)) * depth:
                continue
            if abs(v @ up) > np.tan(np.radians(vfov / 2)) * depth:
                continue
            line = cam + np.linspace(0.0, 0.95, 40)[:, None] * v
            if np.all(line[:, 2] > rise * line[:, 1]):
                n += 1
    return n


def test_uphill_wall_on_a_steep_slope_is_photographed_from_above_its_rising_ground(tmp_path: Path) -> None:
    # ground rising 0.45 m per metre northwards: the north wall is about 4.5 m high, and the ground
    # in front of it rises on, so no camera at the height of its foot keeps clearance there
    rise = 0.45
    scene = load_scene(_slope_site(tmp_path, rise))
    survey = plan_details(scene).survey
    for flight in split_survey(survey):
        assert check_flight(flight, survey).ok
    assert all(m.photos for m in survey.missions), [m.id for m in survey.missions if not m.photos]
    ring = np.asarray(scene.levels[0].footprint.exterior.coords)
    north_y = float(ring[:, 1].max())
    top = scene.levels[0].height_m
    foot = rise * north_y
    k = survey.plan.k
    cam = scene.camera
    counts = [
        _views_of(
            np.array([x, north_y + 0.05, z]),
            np.array([0.0, 1.0, 0.0]),
            survey,
            cam.hfov_deg,
            cam.vfov_deg,
            rise,
        )
        for x in np.linspace(-6.0, 6.0, 13)
        for z in np.linspace(foot + 0.5, top - 0.5, 4)
    ]
    # the planner's patches are 1 m columns judged at their centres: a point between two may lack
    # a view, so the uphill wall is asked for 90 % of its points at >= K and none unseen
    assert np.mean(np.array(counts) >= k) >= 0.9, counts
    assert min(counts) >= 1, counts


def test_leg_just_over_a_solid_is_refused_vertically() -> None:
    scene = make_scene([(box(0, 0, 20, 12), 0, 9)], [(box(30, 0, 34, 12), 0, 6.0)], roof=True)
    survey = plan_details(scene).survey
    flight = split_survey(survey)[0]
    # move one photo pose to 1 m over the 6 m neighbour: 1 m of vertical clearance, 2 m needed
    items = list(flight.items)
    i = next(k for k, it in enumerate(items) if it.kind.value == "photo")
    over = items[i].model_copy(update={"x_m": 32.0, "y_m": 6.0, "z_m": 7.0})
    bad = flight.model_copy(update={"items": [*items[:i], over, *items[i + 1 :]]})
    violations = [v for v in check_flight(bad, survey).violations if v.kind == "clearance"]
    assert violations, "a leg 1 m over a solid must be refused"


def test_blocked_loop_is_flown_through_free_space_and_sees_the_walls() -> None:
    # an L with a neighbour 3 m west, one 2 m east, one in the notch and crowns 1-1.5 m from the walls
    ell = shapely.union_all([box(0, 0, 24, 8), box(0, 0, 8, 20)])
    obstacles = [
        (box(-9, -2, -3, 22), 0.0, 9.0),
        (box(26, -2, 34, 10), 0.0, 12.0),
        (box(10, 12, 18, 20), 0.0, 7.0),
        (tree(12, -3, 2.0), 0.0, 10.0),
        (tree(4, 24, 2.5), 0.0, 11.0),
    ]
    scene = make_scene([(ell, 0.0, 6.5)], obstacles, name="crowd", roof=True, gps_error_m=1.0)
    details = plan_details(scene)
    survey = details.survey
    assert any("through free space" in n for n in survey.notes), survey.notes
    for flight in split_survey(survey):
        assert check_flight(flight, survey).ok
    assert evaluate_survey(survey, scene).fraction(3) >= 0.9


def test_every_roof_surface_is_a_lawnmower_target() -> None:
    # a U-shaped 6 m wing block with a 14 m block on its back: three roof pieces, two heights
    wings = shapely.union_all([box(0, 0, 30, 8), box(0, 0, 8, 24), box(22, 0, 30, 24)])
    upper = box(8, 0, 22, 8)
    scene = make_scene([(wings, 0, 6), (upper, 0, 14)], roof=True)
    surfaces = roof_surfaces(scene)
    assert [round(t, 1) for t, _ in surfaces] == [14.0, 6.0]
    assert surfaces[0][1].area == pytest.approx(14 * 8, rel=1e-3)
    assert surfaces[1][1].area == pytest.approx(wings.area - 14 * 8, rel=1e-3)
    survey = plan_details(scene).survey
    roofs = [m for m in survey.missions if m.kind.value == "roof"]
    photos = np.array([[i.x_m, i.y_m] for m in roofs for i in m.photos])
    # every 2 m of every roof piece has a nadir photo over it within a footprint's half-width
    for _, area in surfaces:
        grid = shapely.get_coordinates(shapely.segmentize(area.boundary, 2.0))
        near = np.min(np.hypot(*(grid[:, None, :] - photos[None, :, :]).transpose(2, 0, 1)), axis=1)
        assert near.max() <= 8.0


def test_obstacle_map_keeps_the_targets_own_dsm_cells_in_the_building_role() -> None:
    mesh = _heightfield(_dsm)
    scene = dataclasses.replace(make_scene([(box(-10, -6, 10, 6), 0, 9)]), site_mesh=mesh, site_model=None)
    omap = obstacle_map(scene, 4.0, 3.0)
    # the DSM's smeared wall (within a cell of the footprint) is building, the crown an obstacle
    assert omap.building.contains(shapely.Point(10.0 + 0.6 * CELL_M, 0.0))
    assert not omap.obstacles.contains(shapely.Point(10.0 + 0.6 * CELL_M, 0.0))
    assert omap.obstacles.contains(shapely.Point(0.0, -11.0))


def test_report_check_sees_the_targets_walls_through_its_own_dsm_but_not_through_a_crown() -> None:
    # the raw DSM holds the target, its walls smeared over a cell: as an occluder it hid every
    # wall of a DSM site from every photo (the report's 3-D check read 11 % on Lasipalatsi)
    mesh = _heightfield(_dsm)
    scene = dataclasses.replace(make_scene([(box(-10, -6, 10, 6), 0, 9)]), site_mesh=mesh, site_model=None)
    check = check_scene(scene)
    east = Photo(16.0, 0.0, 4.5, 270.0, 0.0)  # 6 m out, facing the east wall
    south = Photo(0.0, -17.0, 4.5, 0.0, 0.0)  # the 10 m crown stands between it and the south wall
    views = count_views(scene, [east], check.mesh, check.centres, check.normals)
    facing_east = (
        (check.normals[:, 0] > 0.9)
        & (np.abs(check.centres[:, 1]) < 2)
        & (np.abs(check.centres[:, 2] - 4.5) < 1.5)
    )
    assert facing_east.sum() >= 4
    assert (views[facing_east] == 1).all()
    views = count_views(scene, [south], check.mesh, check.centres, check.normals)
    behind_crown = (
        (check.normals[:, 1] < -0.9) & (np.abs(check.centres[:, 0]) < 0.6) & (check.centres[:, 2] < 8)
    )
    assert behind_crown.any()
    assert (views[behind_crown] == 0).all()
