"""Hand-checkable geometry on a 20 x 20 x 10 m box (Phantom 4 Pro, d = 8 m)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
import shapely.affinity
from scenes import CAMERA, box, courtyard_scene, make_scene, setback_scene, square_scene

from missions.model import MissionKind
from planning import plan_details, plan_survey
from planning.altitudes import BRIDGE_NOTE, band_layers, height_bands, plan_layers
from planning.boundary import building_at, slice_mesh
from planning.evaluate import evaluate_survey
from planning.offset import offset_loops
from planning.patches import wall_patches
from planning.scene import Scene
from planning.visibility import Candidates, visibility_matrix


def test_square_altitudes_cover_the_wall_from_near_the_ground_to_the_top() -> None:
    scene = square_scene()
    tan_v = math.tan(math.radians(CAMERA.vfov_deg) / 2)
    layers = plan_layers(scene)
    first, last = layers[0].altitude_m, layers[-1].altitude_m
    # first and last layer sit 0.8 d tan(vfov/2) inside the wall's extent
    assert first == pytest.approx(0.8 * 8 * tan_v)
    assert last == pytest.approx(10 - 0.8 * 8 * tan_v)
    steps = np.diff([lay.altitude_m for lay in layers])
    assert np.all(steps <= 2 * 8 * tan_v * (1 - 0.5) + 1e-9)  # the plan for reconstruction: 50 % at d
    coverage = np.diff([lay.altitude_m for lay in plan_layers(square_scene(for_reconstruction=False))])
    assert np.all(coverage <= 2 * 8 * tan_v * (1 - 0.7) + 1e-9)  # the coverage plan: the site's 70 %
    assert layers[0].resp_lo_m == pytest.approx(0.5) and layers[-1].resp_hi_m == pytest.approx(9.5)
    # every row between the layers belongs to exactly one layer
    for a, b in zip(layers[:-1], layers[1:], strict=True):
        assert a.resp_hi_m == pytest.approx(b.resp_lo_m)


def test_altitude_limit_clamps_and_pitches_up() -> None:
    scene = square_scene(drone={"max_altitude_m": 5.0})
    layers = plan_layers(scene)
    assert max(lay.altitude_m for lay in layers) <= 5.0
    assert layers[-1].gimbal_pitch_deg > 0
    assert any("clamped" in lay.note for lay in layers)


def test_setback_bands_follow_each_level() -> None:
    scene = setback_scene()
    assert height_bands(scene) == [(0.0, 8.0), (8.0, 26.0)]
    tower = band_layers(scene, 8.0, 26.0)
    # above the podium roof by at least clearance + GPS error
    assert tower[0].altitude_m >= 8.0 + 2.0 + 2.0
    assert building_at(scene, tower[0].slice_z_m).area == pytest.approx(14 * 14)
    assert building_at(scene, 4.0).area == pytest.approx(30 * 30)


def _tower_with_wings(wing_b_m: float, foot_b_m: float = 0.0) -> Scene:
    """A 20 m tower with two wings side by side east of it, 12 m and ``wing_b_m`` high."""
    return make_scene(
        [
            (box(0, 0, 10, 10), 0.0, 20.0),
            (box(10, 0, 20, 5), 0.0, 12.0),
            (box(10, 5, 20, 10), foot_b_m, wing_b_m),
        ],
        roof=True,
    )


def test_wing_heights_a_centimetre_apart_are_one_roof_height() -> None:
    """Footprint data gives blocks of one roof heights a centimetre apart (3DBAG: 14.91 and
    14.92 m); the 1 cm band between them must not get rings of its own."""
    level = _tower_with_wings(12.0)
    apart = _tower_with_wings(12.01, foot_b_m=0.2)
    assert height_bands(level) == [(0.0, 12.0), (12.0, 20.0)]
    assert height_bands(apart) == [(0.0, 12.01), (12.01, 20.0)]
    # a wing at 12.5 m is another roof height: half a 1 m patch row above the other
    assert height_bands(_tower_with_wings(12.5)) == [(0.0, 12.0), (12.0, 12.5), (12.5, 20.0)]
    flat, near = plan_survey(level), plan_survey(apart)
    rings = [[m.altitude_m for m in s.missions if m.kind is MissionKind.WALL] for s in (flat, near)]
    assert len(rings[1]) == len(rings[0])
    photos = [sum(m.stats.photo_count for m in s.missions) for s in (flat, near)]
    assert photos[1] <= photos[0] + 3


def test_a_bridge_ring_ties_the_roof_edge_and_leaves_the_taller_walls_to_the_level_layers() -> None:
    """The wings' bridge ring is for their roof edge at 12 m: the tower's walls go on above it and
    are the level layers' rows (Delft: four bridge rings round every band's whole loop, 198
    photos, 475 -> 379 with them left out). The survey still sees every wall K times."""
    scene = _tower_with_wings(12.0)
    details = plan_details(scene)
    tower = box(0, 0, 10, 10)
    bridge = [w for w in details.walls.values() if w.layer.note == BRIDGE_NOTE and w.layer.band_hi_m == 12.0]
    assert bridge
    for wp in bridge:
        inside = shapely.points(wp.patches.centres - 0.25 * wp.patches.normals)
        assert len(inside) and not shapely.contains(tower, inside).any()
    assert evaluate_survey(details.survey, scene).fraction(scene.plan.k) >= 0.99


def test_offset_length_of_a_square_is_perimeter_plus_circle() -> None:
    loops, notes = offset_loops(box(0, 0, 20, 20), 8.0)
    assert len(loops) == 1 and not notes
    length = shapely.LinearRing(loops[0].points).length
    assert length == pytest.approx(80 + 2 * math.pi * 8, rel=2e-3)
    dist = shapely.distance(shapely.points(loops[0].points), box(0, 0, 20, 20))
    assert np.allclose(dist, 8.0, atol=1e-6)  # round joins: exactly d also at the corners


def test_acute_corner_offset_keeps_distance() -> None:
    wedge = shapely.Polygon([(0, 0), (30, 0), (30, 4)])  # a 7.6 degree spike
    loops, _ = offset_loops(wedge, 8.0)
    dist = shapely.distance(shapely.points(loops[0].points), wedge)
    assert np.allclose(dist, 8.0, atol=1e-6)


def test_courtyard_flown_from_inside_when_it_fits_and_reported_otherwise() -> None:
    big = box(0, 0, 50, 50).difference(box(10, 10, 40, 40))
    loops, notes = offset_loops(big, 8.0)
    assert [lp.courtyard for lp in loops] == [False, True] and not notes
    small = box(0, 0, 30, 30).difference(box(10, 10, 20, 20))
    loops, notes = offset_loops(small, 8.0)
    assert [lp.courtyard for lp in loops] == [False]
    assert "courtyard" in notes[0] and "skipped" in notes[0]


def test_courtyard_too_narrow_for_the_distance_gets_a_loop_nearer_its_walls_down_to_the_clearance() -> None:
    small = box(0, 0, 30, 30).difference(box(10, 10, 20, 20))
    loops, notes = offset_loops(small, 8.0, 3.0)
    assert [lp.courtyard for lp in loops] == [False, True]
    inner = shapely.LinearRing(loops[1].points)
    gap = shapely.distance(shapely.points(loops[1].points), box(10, 10, 20, 20).exterior)
    assert 3.0 - 1e-6 <= gap.min() and gap.max() < 5.0 + 1e-6  # as far out as 10 m of court allows
    assert box(10, 10, 20, 20).contains(inner)
    assert "flown from the free space inside it" in notes[0]
    slot = box(0, 0, 30, 30).difference(box(10, 10, 15, 20))  # 5 m wide: no room at 3 m from both sides
    loops, notes = offset_loops(slot, 8.0, 3.0)
    assert [lp.courtyard for lp in loops] == [False] and "skipped" in notes[0]


def test_a_courtyard_survives_the_footprint_clean_up_at_every_rotation() -> None:
    # GEOS's union of a closing and its original, a hair apart, filled this courtyard in at 4 of
    # 180 rotations (57, 58.5, 75 and 75.5 degrees): its 96 m2 of wall were never planned
    ring = box(-14, -12, 14, 12).difference(box(-6, -4, 6, 4))
    for tenths in range(0, 900, 5):
        turned = shapely.affinity.rotate(ring, tenths / 10.0, origin=(0, 0))
        scene = make_scene([(turned, 0.0, 12.0)])
        walls = building_at(scene, 3.0)
        assert walls.area == pytest.approx(ring.area, rel=1e-6), tenths / 10.0
        assert len(walls.interiors) == 1


def test_patch_count_of_the_square() -> None:
    loops, _ = offset_loops(box(0, 0, 20, 20), 8.0)
    patches = wall_patches(loops[0].targets, 1.0)
    assert len(patches) == 80
    assert patches.widths.sum() == pytest.approx(80.0)


def test_which_patches_a_frontal_pose_sees() -> None:
    """A pose 8 m south of the middle of the south wall, facing north, sees x in 10 +- 8 tan(hfov/2)."""
    loops, _ = offset_loops(box(0, 0, 20, 20), 8.0)
    patches = wall_patches(loops[0].targets, 1.0)
    cands = Candidates(np.array([[10.0, -8.0]]), np.zeros(1), np.zeros(1, np.int64), np.array([math.pi / 2]))
    seen = visibility_matrix(
        cands,
        patches,
        box(0, 0, 20, 20),
        hfov_deg=CAMERA.hfov_deg,
        model="strict",
        max_range_m=24.0,
        max_incidence_deg=70.0,
    )[0]
    half = 8 * math.tan(math.radians(CAMERA.hfov_deg) / 2)
    expect = (np.abs(patches.centres[:, 1]) < 1e-9) & (np.abs(patches.centres[:, 0] - 10) <= half)
    assert seen.sum() == 12
    assert np.array_equal(seen, expect)


def test_occlusion_by_an_obstacle_and_the_paper_model() -> None:
    loops, _ = offset_loops(box(0, 0, 20, 20), 8.0)
    patches = wall_patches(loops[0].targets, 1.0)
    cands = Candidates(np.array([[10.0, -8.0]]), np.zeros(1), np.zeros(1, np.int64), np.array([math.pi / 2]))
    pole = shapely.Point(10, -4).buffer(0.5)
    occl = shapely.union_all([box(0, 0, 20, 20), pole])
    seen = visibility_matrix(
        cands, patches, occl, hfov_deg=CAMERA.hfov_deg, model="strict", max_range_m=24, max_incidence_deg=70
    )[0]
    assert not seen[(np.abs(patches.centres[:, 1]) < 1e-9) & (np.abs(patches.centres[:, 0] - 10) < 0.6)].any()
    assert seen.sum() == 10
    # far and grazing: strict says no, the paper's model says yes
    far = Candidates(np.array([[-30.0, -2.0]]), np.zeros(1), np.zeros(1, np.int64), np.array([0.05]))
    strict = visibility_matrix(
        far,
        patches,
        box(0, 0, 20, 20),
        hfov_deg=CAMERA.hfov_deg,
        model="strict",
        max_range_m=24,
        max_incidence_deg=70,
    )
    paper = visibility_matrix(
        far,
        patches,
        box(0, 0, 20, 20),
        hfov_deg=CAMERA.hfov_deg,
        model="paper",
        max_range_m=24,
        max_incidence_deg=70,
    )
    assert strict.sum() == 0 and paper.sum() > 5


def test_open_mesh_slices_are_closed_or_kept_as_walls() -> None:
    import trimesh

    closed = trimesh.creation.box(extents=(10, 6, 8))
    cut = slice_mesh(closed, 0.0)
    assert cut.open_pieces == 0 and cut.polygons.area == pytest.approx(60.0, rel=1e-6)
    # remove the faces of one side wall: the section is open on that side
    keep = np.flatnonzero(~(closed.face_normals[:, 0] > 0.9))
    opened = closed.submesh([keep], append=True)
    cut = slice_mesh(opened, 0.0)
    assert cut.closed_pieces == 1 and cut.open_pieces == 0
    assert cut.polygons.area >= 60.0  # closed across the missing wall and filled
    # a lone wall cannot be closed: it stays a thin wall
    wall = trimesh.Trimesh(
        vertices=[[0, 0, -1], [10, 0, -1], [10, 0, 1], [0, 0, 1]], faces=[[0, 1, 2], [0, 2, 3]]
    )
    cut = slice_mesh(wall, 0.0)
    assert cut.open_pieces == 1
    assert cut.polygons.area == pytest.approx(10 * 0.5 + math.pi * 0.25**2, rel=0.02)
    ring = box(0, 0, 40, 40).difference(box(10, 10, 30, 30))
    court = trimesh.creation.extrude_polygon(ring, 6.0)
    cut = slice_mesh(court, 3.0)
    assert cut.polygons.area == pytest.approx(1600 - 400, rel=1e-6)  # the courtyard stays empty


def test_courtyard_scene_is_entered_over_the_roof() -> None:
    from planning import plan_survey

    survey = plan_survey(courtyard_scene())
    inner = [m for m in survey.missions if m.id.endswith("-b")]
    assert inner and all(m.access_altitude_m == pytest.approx(12.0) for m in inner)  # 8 m roof + 2 + 2
    assert any("courtyard 1: entered over the roof at 12.0 m" in n for n in survey.notes)


def test_courtyard_skipped_with_a_note_when_the_roof_is_above_the_limit() -> None:
    from planning import plan_survey

    survey = plan_survey(_low_limit_courtyard())  # 12 m needed over the roof, 10 m allowed
    assert all(not m.id.endswith("-b") for m in survey.missions)
    assert any("courtyard" in n and "skipped: no safe route" in n for n in survey.notes)


def _low_limit_courtyard() -> Scene:
    ring = box(0, 0, 50, 50).difference(box(10, 10, 40, 40))
    return make_scene([(ring, 0.0, 8.0)], name="courtyard", drone={"max_altitude_m": 10.0})


def test_interpolate_closed_on_a_one_pose_tour_is_that_pose() -> None:
    # a free-space tour may hold a single pose: its closed path has no length
    from planning.geometry import interpolate_closed

    out = interpolate_closed(np.array([[2.0, 3.0]]), np.linspace(0.0, 5.0, 4))
    assert out.shape == (4, 2)
    assert np.all(out == [2.0, 3.0])


@pytest.mark.parametrize(("limit_m", "flown"), [(11.0, False), (16.0, True)])
def test_a_roof_note_names_its_mission_once_flown_or_skipped(limit_m: float, flown: bool) -> None:
    """Under a low altitude limit the roof's notes ("altitude clamped", "skipped") reach the report
    either through the flown mission, which the report names, or, when the roof is skipped, through
    the survey's notes, where nothing else names it: either way each note says "roof" exactly once."""
    from planning import plan_survey
    from planning.report import report_markdown

    survey = plan_survey(make_scene([(box(0, 0, 20, 20), 0.0, 8.0)], drone={"max_altitude_m": limit_m}, roof=True))
    assert any(m.id == "roof" for m in survey.missions) == flown
    notes = [line for line in report_markdown(survey, None, None, []).splitlines() if line.startswith("- roof")]
    assert any("altitude clamped" in n for n in notes), notes
    assert all(n.startswith(("- roof: ", "- roof skipped: ")) and "roof: roof" not in n for n in notes), notes
