"""Acceptance on real, crowded sites (issue 9), judged independently (crowded_checks.py).

Each DSM site in examples/sites, and two made on the fly by ``dsm_sites.py`` (shapes the
planner was not tuned on), is planned once with the real CLI (``archcapture plan``) and
the flown ``plans/flight-NN.plan`` files are judged against the site's own data: its
reconnaissance mesh, DEM, declared levels and obstacles, camera and drone limits. The
thresholds are the issue's Done-when (they are not the planner's):

* 0 legs under ``min_clearance_m`` in 3-D against the mesh and the declared solids; every leg
  inside the geofence and under ``drone.max_altitude_m``;
* >= 90 % of the wall seen by >= K photos, and >= 95 % of what any plan could see;
* >= 98 % of the roof area at every level seen by >= K photos.

The planning time is printed (the 15 s target is a benchmark's: benchmarks/bench_crowded_sites.py).
The same figures for any plan: ``.venv/bin/python tests/acceptance/judge.py SITE_YAML OUT_DIR``.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import crowded_checks as checks
import dsm_sites
from judge import ROOF_K_MIN, SHARE_OF_BOUND_MIN, WALL_K_MIN

# one pytest-xdist worker for the module (make test): a site is planned and judged once a process
pytestmark = pytest.mark.xdist_group("test_crowded_sites")

REPO = Path(__file__).resolve().parents[2]
SITES = [
    "helsinki-lasipalatsi-dsm",  # the crowded L-shaped block, trees 1.3-2.6 m from its walls
    "helsinki-kamppi-dsm",
    "delft-3dbag-dsm",
    "denhaag-3dbag-row",  # attached on two sides
    "helsinki-kamppi-slope",  # ground rises 9.3 m across the footprint, dem.tif
    # made on the fly (dsm_sites.py), never planned while the planner was tuned:
    "gen-courtyard",  # a 12 x 8 m courtyard, narrower than twice the distance; crowns 1-4 m out
    "gen-t-block",  # a T-shaped block, crowns 1-2.5 m and neighbours 2-4 m from its walls
]


def _cli() -> list[str]:
    exe = Path(sys.executable).with_name("archcapture")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "archcapture"]


_CACHE: dict[str, dict] = {}


@pytest.fixture(scope="module")
def judged(tmp_path_factory):
    """Plan a site once per module and judge it once."""

    def get(name: str) -> dict:
        if name not in _CACHE:
            out = tmp_path_factory.mktemp(name) / "out"
            if name in dsm_sites.SPECS:
                site_yaml = dsm_sites.write_site(name, tmp_path_factory.mktemp(name) / "site")
            else:
                site_yaml = REPO / "examples" / "sites" / name / "site.yaml"
            t0 = time.perf_counter()
            run = subprocess.run(
                [*_cli(), "plan", str(site_yaml), "-o", str(out), "--no-progress"],
                cwd=REPO,
                capture_output=True,
                text=True,
                timeout=300,
            )
            seconds = time.perf_counter() - t0
            entry: dict = {"run": run, "seconds": seconds, "verdict": None}
            if run.returncode == 0:
                entry["verdict"] = checks.judge_plan(site_yaml, out)
                print(f"\n[{name}] planned in {seconds:.1f} s\n" + checks.format_verdict(entry["verdict"]))
            _CACHE[name] = entry
        entry = _CACHE[name]
        assert entry["run"].returncode == 0, (
            f"archcapture plan {name} exited {entry['run'].returncode}: {entry['run'].stderr.strip()[-1500:]}"
        )
        return entry

    return get


@pytest.mark.parametrize("name", SITES)
def test_plan_flies_and_keeps_clear_of_the_mesh(judged, name):
    v = judged(name)["verdict"]
    assert v.flights > 0 and v.photos > 0, "no flight or no photo"
    under = [u for c in v.clearance for u in c.legs_under]
    assert v.legs_under == 0, f"{v.legs_under} legs under min_clearance:\n  " + "\n  ".join(under[:15])


@pytest.mark.parametrize("name", SITES)
def test_geofence_and_altitude_limit(judged, name):
    v = judged(name)["verdict"]
    assert v.outside_fence == 0, f"{v.outside_fence} leg samples outside the .plan geofence"
    assert v.max_rel_alt_m <= v.max_altitude_m, f"{v.max_rel_alt_m:.1f} m > limit {v.max_altitude_m:.0f} m"


@pytest.mark.parametrize("name", SITES)
def test_wall_seen_by_k_and_share_of_the_bound(judged, name):
    v = judged(name)["verdict"]
    assert v.wall_k >= WALL_K_MIN and v.share_of_bound >= SHARE_OF_BOUND_MIN, (
        f"wall seen by >= K {v.wall_k:.1%} (need {WALL_K_MIN:.0%}), {v.share_of_bound:.1%} of the "
        f"{v.bound:.1%} any plan could see (need {SHARE_OF_BOUND_MIN:.0%}); baseline {v.baseline_photos} "
        f"photos see {v.baseline_wall_k:.1%}; unseen e.g. {v.unseen_examples}"
    )


@pytest.mark.parametrize("name", SITES)
def test_roof_of_every_level_seen_by_k(judged, name):
    v = judged(name)["verdict"]
    low = {n: f"{s:.1%}" for n, s in v.roof.items() if s < ROOF_K_MIN}
    assert v.roof and not low, f"roofs under {ROOF_K_MIN:.0%} seen by >= K: {low}"
