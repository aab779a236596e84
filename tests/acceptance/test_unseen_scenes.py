"""Acceptance: plan five scenes the planner has never seen and check the flown .plan files with
independent geometry (tests/acceptance/acceptance_checks.py: shapely, pyproj, trimesh/Embree only; nothing
from planning/evaluate.py or missions/safety.py).

Per site, planned once with the real CLI into a temporary folder:

* every straight leg of every flight (climb at take-off and the descent to land included) keeps
  >= min_clearance_m (2 m) horizontally from every building level and obstacle whose height range
  overlaps the leg's altitudes;
* >= 97 % of the wall area is seen by >= K (3) photos (frustum, range <= 3 d, incidence <= 70 deg,
  line of sight by ray casting through the building and obstacles);
* the photo count is reported against an evenly spaced ring baseline (rings at the planned
  altitudes, a pose every image width x (1 - 0.75) along the 8 m offset) and must not exceed it;
  photos standing in a recess narrower than 2 d (which the ring bridges and never photographs)
  are reported and not counted against it.

Regenerate the sites with ``.venv/bin/python tests/acceptance/make_sites.py``.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import acceptance_checks as checks

# one pytest-xdist worker for the module (make test): a site is planned once a process
pytestmark = pytest.mark.xdist_group("test_unseen_scenes")

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
SITES = [
    "box-tree",
    "l-shape-trees",
    "u-shape-pole",
    "setback-offcentre",
    "tower-neighbour",
    "courtyard-trees",
]
COVERAGE_SITES = SITES  # courtyard-trees: the courtyard is entered over the roof (Issue 3)
MIN_K_COVERAGE = 0.97


def _cli() -> list[str]:
    exe = Path(sys.executable).with_name("archcapture")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "archcapture"]


_CACHE: dict[str, dict] = {}


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    def get(name: str, coverage: bool = False) -> dict:
        key = f"{name}/coverage" if coverage else name
        if key not in _CACHE:
            out = tmp_path_factory.mktemp(name)
            site_yaml = HERE / "sites" / name / "site.yaml"
            r = subprocess.run(
                [*_cli(), "plan", str(site_yaml), "-o", str(out), "--no-progress", *(["--coverage"] if coverage else [])],
                cwd=REPO,
                capture_output=True,
                text=True,
                timeout=120,
            )
            assert r.returncode == 0, f"plan {name} exited {r.returncode}: {r.stderr[-2000:]}"
            site = checks.load_site(site_yaml)
            flights = checks.load_flights(out, site)
            survey = json.loads((out / "survey.json").read_text())
            _CACHE[key] = {
                "out": out,
                "site": site,
                "flights": flights,
                "survey": survey,
                "stdout": r.stdout,
            }
        return _CACHE[key]

    return get


def _report(name: str, **kv) -> None:
    print(f"[{name}] " + ", ".join(f"{k}={v}" for k, v in kv.items()))


@pytest.mark.parametrize("name", SITES)
def test_flights_exist_and_carry_every_photo(planned, name):
    p = planned(name)
    assert p["flights"], "no plans/flight-NN.plan written"
    n = sum(len(f.photos) for f in p["flights"])
    m = re.search(r"(\d+) photos, (\d+) flights", p["stdout"])
    assert m, p["stdout"]
    assert n == int(m.group(1)), f"{n} photos in the .plan files, CLI says {m.group(1)}"
    assert len(p["flights"]) == int(m.group(2))
    for f in p["flights"]:
        assert f.points[1][1].endswith("(TAKEOFF)"), f"{f.name}: first position item is not a take-off"
        assert f.points[-1][1].endswith("(LAND, touchdown)"), f"{f.name}: does not end with LAND"


@pytest.mark.parametrize("name", SITES)
def test_every_leg_keeps_clearance(planned, name):
    p = planned(name)
    site = p["site"]
    best, bad = checks.leg_clearances(site, p["flights"])
    over = checks.clearance_3d(site, p["flights"])
    _report(
        name,
        min_leg_clearance_m=round(best.distance, 3),
        at=f"{best.flight} {best.leg} vs {best.prism}",
        min_3d_clearance_m=round(over.distance, 3),
    )
    assert not bad, f"legs closer than {site.min_clearance_m:.1f} m:\n" + "\n".join(
        f"  {b.flight}: {b.leg}: {b.distance:.2f} m from {b.prism} at local "
        f"({b.where[0]:.1f}, {b.where[1]:.1f}, {b.where[2]:.1f})"
        for b in bad
    )
    assert best.distance >= site.min_clearance_m


@pytest.mark.parametrize("name", COVERAGE_SITES)
def test_k_coverage(planned, name):
    """The default plan (for reconstruction) sees the wall K times, judged by the independent check."""
    p = planned(name)
    site, cam = p["site"], p["survey"]["camera"]
    photos = [ph for f in p["flights"] for ph in f.photos]
    cov = checks.coverage(site, photos, cam["hfov_deg"], cam["vfov_deg"], site.K)
    _report(
        name,
        photos=len(photos),
        wall_photos=len(checks.wall_photos(photos)),
        flights=len(p["flights"]),
        k_coverage=f"{cov.frac_k:.2%}",
        seen_once=f"{cov.frac_1:.2%}",
    )
    assert cov.frac_k >= MIN_K_COVERAGE, (
        f"only {cov.frac_k:.2%} of the wall seen by >= {site.K}; e.g. {cov.worst}"
    )


@pytest.mark.parametrize("name", COVERAGE_SITES)
def test_the_coverage_plan_takes_no_more_wall_photos_than_rings(planned, name):
    """The coverage plan (``--coverage``: the fewest photos that give every patch K views) against
    evenly spaced rings at 75 % overlap at its own altitudes: it must not need more. (The default
    plan, made for one SfM model, adds photos for matching; its price is judged against the uniform
    survey by real SfM in benchmarks/bench_reconstruction.py, and printed here beside the rings.)"""
    p, default = planned(name, coverage=True), planned(name)
    site, cam = p["site"], p["survey"]["camera"]
    assert p["survey"]["plan"]["for_reconstruction"] is False
    photos = [ph for f in p["flights"] for ph in f.photos]
    cov = checks.coverage(site, photos, cam["hfov_deg"], cam["vfov_deg"], site.K)
    wall = checks.wall_photos(photos)
    base = checks.baseline_photos(site, sorted({round(float(ph.xyz[2]), 2) for ph in wall}), cam["hfov_deg"])
    recess = checks.in_recesses(site, wall)
    default_wall = checks.wall_photos([ph for f in default["flights"] for ph in f.photos])
    default_base = checks.baseline_photos(site, sorted({round(float(ph.xyz[2]), 2) for ph in default_wall}), cam["hfov_deg"])
    _report(
        name,
        coverage_plan_wall_photos=len(wall),
        in_recesses=len(recess),
        k_coverage=f"{cov.frac_k:.2%}",
        baseline_photos=base,
        default_plan_wall_photos=len(default_wall),
        default_in_recesses=len(checks.in_recesses(site, default_wall)),
        default_baseline_photos=default_base,
    )
    assert cov.frac_k >= MIN_K_COVERAGE, f"only {cov.frac_k:.2%} of the wall seen by >= {site.K}"
    # the rings never enter a notch narrower than 2 d: its walls are priced by nothing in the baseline
    priced = len(wall) - len(recess)
    assert priced <= base, (
        f"{priced} wall photos outside recesses ({len(recess)} in them), more than the {base} of the "
        "evenly spaced baseline"
    )


# ----------------------------------------------------------------------------- the checker itself
def test_checker_detects_occlusion_heading_and_clearance():
    """The independent checks must be able to fail: a tree hides wall, a reversed camera sees
    nothing, a leg through the building has zero clearance."""
    site = checks.load_site(HERE / "sites" / "box-tree" / "site.yaml")
    # a camera 10 m south of the tree (tree at (3, -14), box south wall at y = -6) looking north
    cam = checks.Photo(np.array([3.0, -24.0, 4.0]), 0.0, 0.0)
    pts, _, _ = checks.wall_samples(site)
    cov = checks.coverage(site, [cam], 74.0, 53.0, 1)
    south = np.isclose(pts[:, 1], -6.0)
    behind_tree = south & (np.abs(pts[:, 0] - 3.0) < 0.6) & (pts[:, 2] < 7.0)
    beside = south & (np.abs(pts[:, 0] - 3.0) > 4.0) & (np.abs(pts[:, 0] - 3.0) < 8.0) & (pts[:, 2] < 7.0)
    assert behind_tree.any() and beside.any()
    assert (cov.views[behind_tree] == 0).all(), "tree does not occlude"
    assert (cov.views[beside] == 1).all(), "wall beside the tree not seen"
    assert checks.coverage(site, [checks.Photo(cam.xyz, 180.0, 0.0)], 74.0, 53.0, 1).frac_1 == 0.0
    # a camera at the same spot 30 m away exceeds the 24 m range
    far = checks.Photo(np.array([-20.0, -6.0 - 26.0, 4.0]), 0.0, 0.0)
    assert checks.coverage(site, [far], 74.0, 53.0, 1).frac_1 == 0.0
    flight = checks.Flight(
        "synthetic",
        [
            (np.array([-20.0, 0.0, 0.0]), "a"),
            (np.array([-20.0, 0.0, 5.0]), "b"),
            (np.array([20.0, 0.0, 5.0]), "c"),
        ],
        [],
    )
    best, bad = checks.leg_clearances(site, [flight])
    assert best.distance <= 0 and len(bad) == 1 and bad[0].leg == "b -> c"
    # a leg above the tree top (8 m) is not measured against the tree
    over = checks.Flight("over", [(np.array([3.0, -20.0, 8.5]), "a"), (np.array([3.0, -10.0, 8.5]), "b")], [])
    assert math.isclose(checks.leg_clearances(site, [over])[0].distance, 4.0, abs_tol=0.01)
