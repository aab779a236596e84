"""The benchmark's independent baseline surveys (benchmarks/baselines.py) are what they claim to be.

* built from the site file alone: importing and running them loads nothing of ``planning/``;
* flyable: the outside judge (crowded_checks, independent of the project) finds every kept photo
  at least ``min_clearance_m`` from the site's solids and reconnaissance mesh, on a site with
  declared obstacles and on a crowded DSM site;
* uniform in the practitioners' sense: neighbouring wall layers share the site's vertical
  overlap, neighbouring photos on a layer are <= 10 deg of turn or 25 % of an image width apart.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import baselines
import crowded_checks as checks

from missions.site import read_site

REPO = Path(__file__).resolve().parents[2]

BOX = REPO / "examples/sites/synthetic-box/site.yaml"
ROW = REPO / "examples/sites/denhaag-3dbag-row/site.yaml"


def test_baselines_import_nothing_of_the_planner() -> None:
    """Beyond what the reconstruction check's pose type brings in itself, no planning module loads."""
    code = (
        "import sys; sys.path.insert(0, 'benchmarks'); import reconstruction.render; "
        "before = {m for m in sys.modules if m.split('.')[0] == 'planning'}; "
        "import baselines; from missions.site import read_site; "
        f"baselines.uniform_survey(read_site({str(BOX)!r})); "
        f"baselines.nadir_survey(read_site({str(BOX)!r})); "
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'planning' and m not in before))"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


@pytest.mark.parametrize("site_yaml", [BOX, ROW], ids=["declared-tree", "crowded-dsm"])
def test_every_kept_photo_is_clear_of_the_site(site_yaml: Path) -> None:
    geo = read_site(site_yaml)
    judge = checks.Judge.of(checks.load_site(site_yaml))
    for survey in (baselines.uniform_survey(geo), baselines.nadir_survey(geo)):
        xyz = np.array([p.position for p in survey.poses])
        free = judge.is_free(xyz, geo.site.plan.min_clearance_m - 1e-6)
        assert free.all(), f"{(~free).sum()} photos under min clearance, e.g. {xyz[~free][:3]}"
    assert baselines.uniform_survey(geo).dropped > 0  # the tree / the attached neighbours cost photos


def test_layers_and_photos_are_evenly_spaced_with_the_overlaps() -> None:
    geo = read_site(BOX)
    camera, plan = geo.site.camera.to_camera(), geo.site.plan
    level = baselines._wall_orbits(geo, camera, 0)  # before the unflyable ones (by the tree) are dropped
    heights = sorted({round(float(p.position[2]), 3) for p in level})
    image_h = camera.footprint_m(plan.distance_m)[1]
    assert len(heights) >= 2
    assert np.diff(heights).max() <= image_h * (1 - plan.vertical_overlap) + 1e-6
    ring = np.array([p.position[:2] for p in level if abs(p.position[2] - heights[0]) < 1e-3])
    steps = np.linalg.norm(np.diff(np.vstack([ring, ring[:1]]), axis=0), axis=1)
    radius = len(ring) * steps.mean() / (2 * math.pi)
    width = camera.footprint_m(plan.distance_m)[0]
    assert steps.max() <= min(radius * math.radians(10.0), width * 0.25) + 0.05
