"""Opt-in acceptance on sites never tuned on: ``pytest -m unseen tests/acceptance``.

At every run, ``UNSEEN_COUNT`` (20) fresh seeds are drawn from ``os.urandom``; each stands for a
site ``random_sites.py`` generates (footprint box / L / U / T / courtyard / tower, heights,
trees 1-6 m from the walls, neighbours 3-8 m away, flat declared obstacles or a sloping DSM).
No development run can have seen them, so only these may be called "never tuned on"
(docs/acceptance.md lists the sites the planner was developed against). The seeds are printed
after collection and in every test id; replay a run with ``ARCHCAPTURE_UNSEEN_SEEDS=s1,s2,...``
(``ARCHCAPTURE_UNSEEN_COUNT`` changes how many are drawn).

Each site is planned with the real CLI and its flown ``plans/flight-NN.plan`` files are judged
by the outside judge (``crowded_checks.judge_plan`` with ``judge.failures``' thresholds): no leg
under ``min_clearance_m`` in full 3-D against the same mesh and solids the planner was given,
inside the geofence and the altitude limit, >= 90 % of the wall seen by >= K photos and >= 95 %
of what any plan could see, >= 98 % of every roof seen by >= K.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import crowded_checks as checks
import random_sites
from judge import failures

REPO = Path(__file__).resolve().parents[2]
UNSEEN_COUNT = 20
SEEDS_ENV, COUNT_ENV = "ARCHCAPTURE_UNSEEN_SEEDS", "ARCHCAPTURE_UNSEEN_COUNT"


def unseen_seeds() -> list[int]:
    """The seeds of this run: those the environment replays, else fresh ones from os.urandom."""
    given = os.environ.get(SEEDS_ENV, "").strip()
    if given:
        return [int(s) for s in given.replace(" ", "").split(",") if s]
    count = int(os.environ.get(COUNT_ENV, UNSEEN_COUNT))
    return [int.from_bytes(os.urandom(4), "little") for _ in range(count)]


SEEDS = unseen_seeds()


def _cli() -> list[str]:
    exe = Path(sys.executable).with_name("archcapture")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "archcapture"]


@pytest.mark.unseen
@pytest.mark.parametrize("seed", SEEDS, ids=[f"seed={s}" for s in SEEDS])
def test_unseen_site_is_flyable_and_covered(seed: int, tmp_path: Path) -> None:
    what = random_sites.describe(seed)
    replay = f"{SEEDS_ENV}={seed} pytest -m unseen tests/acceptance/test_random_sites.py"
    site = random_sites.write_site(seed, tmp_path / "site")
    out = tmp_path / "out"
    t0 = time.perf_counter()
    run = subprocess.run(
        [*_cli(), "plan", str(site), "-o", str(out), "--no-progress"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    seconds = time.perf_counter() - t0
    assert run.returncode == 0, (
        f"{what}: archcapture plan exited {run.returncode}: {run.stderr.strip()[-800:]}\n  replay: {replay}"
    )
    verdict = checks.judge_plan(site, out)
    print(f"\n[{what}] planned in {seconds:.1f} s\n{checks.format_verdict(verdict)}")
    bad = failures(verdict)
    assert not bad, f"{what}: " + "; ".join(bad) + f"\n  replay: {replay}"
