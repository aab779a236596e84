"""The site generator of the unseen acceptance run draws what its docstring promises, from the seed alone.

Checked with the judge's own reader (crowded_checks.load_site, independent of the project) and
with the planner's (missions.site.read_site): a generated site must be valid input, and its trees
and neighbours must stand where the acceptance run claims they stand.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

sys.path.insert(0, str(Path(__file__).resolve().parent))
import crowded_checks as checks
import random_sites

from missions.site import read_site

# fixed seeds for the generator's own test; they are never planned (the unseen run draws its own)
GENERATOR_SEEDS = [101, 202, 303, 404, 505, 606, 707, 808]


def test_same_seed_same_site_and_seeds_differ() -> None:
    a, b, c = random_sites.draw(101), random_sites.draw(101), random_sites.draw(202)
    assert a.footprint.equals(b.footprint) and a.trees == b.trees and a.height_m == b.height_m
    assert not a.footprint.equals(c.footprint)


def test_seeds_cover_every_shape_and_both_ground_kinds() -> None:
    drawn = [random_sites.draw(s) for s in range(200)]
    assert {d.shape for d in drawn} == set(random_sites.SHAPES)
    assert {d.dsm for d in drawn} == {True, False}
    assert max(max(abs(g) for g in d.grade) for d in drawn) > 0.05  # some sites slope


@pytest.mark.parametrize("seed", GENERATOR_SEEDS)
def test_written_site_is_valid_and_keeps_its_gaps(seed: int, tmp_path: Path) -> None:
    drawn = random_sites.draw(seed)
    site_yaml = random_sites.write_site(seed, tmp_path)
    geo = read_site(site_yaml)  # the planner accepts it
    site = checks.load_site(site_yaml)  # and so does the judge
    footprint = site.footprint
    assert footprint.area == pytest.approx(drawn.footprint.area, rel=1e-3)
    hull = shapely.Polygon(footprint.exterior)
    for tree in drawn.trees:
        gap = hull.distance(shapely.Point(tree.x, tree.y)) - tree.radius_m
        assert random_sites.TREE_GAP_M[0] - 0.05 <= gap <= random_sites.TREE_GAP_M[1] + 0.05
    for nb, _ in drawn.neighbours:
        assert (
            random_sites.NEIGHBOUR_GAP_M[0] - 0.05
            <= nb.distance(drawn.footprint)
            <= random_sites.NEIGHBOUR_GAP_M[1] + 0.05
        )
    if drawn.dsm:
        assert site.mesh is not None and geo.site_mesh is not None and not site.obstacles
        # the DSM holds the target's roof at its declared height over the footprint's centre area
        inner = footprint.buffer(-1.0)
        x, y = np.asarray(inner.representative_point().coords[0])
        top = checks.mesh_surface_z(site, np.array([x]), np.array([y]), lowest=False)[0]
        assert top == pytest.approx(site.levels[0].zmax, abs=0.3)
    else:
        assert site.mesh is None
        assert len(site.obstacles) == len(drawn.trees) + len(drawn.neighbours)
