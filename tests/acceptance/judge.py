"""Judge a planned survey on a site: ``.venv/bin/python tests/acceptance/judge.py SITE_YAML OUT_DIR``.

OUT_DIR is what ``archcapture plan SITE_YAML -o OUT_DIR`` wrote. Prints every figure of the
independent check (tests/acceptance/crowded_checks.py): clearance per flight, legs under
min_clearance_m, geofence and altitude, wall share seen by >= K, the bound and the share of it,
roof per level, the baseline's photos and coverage. Exit 0 when the issue-9 thresholds hold,
1 when any fails (the figures are printed either way), 2 for a missing or unreadable input.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import crowded_checks as checks

WALL_K_MIN, SHARE_OF_BOUND_MIN, ROOF_K_MIN = 0.90, 0.95, 0.98


def failures(v: checks.Verdict) -> list[str]:
    """The Done-when thresholds of issue 9 that this verdict misses."""
    out = []
    if v.flights == 0:
        out.append("no flight")
    if v.legs_under:
        out.append(f"{v.legs_under} legs under min_clearance")
    if v.outside_fence:
        out.append(f"{v.outside_fence} leg samples outside the geofence")
    if v.max_rel_alt_m > v.max_altitude_m + 1e-6:
        out.append(f"altitude {v.max_rel_alt_m:.1f} m over the limit {v.max_altitude_m:.0f} m")
    if v.wall_k < WALL_K_MIN:
        out.append(f"wall seen by >= K {v.wall_k:.1%} < {WALL_K_MIN:.0%}")
    if v.share_of_bound < SHARE_OF_BOUND_MIN:
        out.append(f"share of the bound {v.share_of_bound:.1%} < {SHARE_OF_BOUND_MIN:.0%}")
    out += [
        f"roof {name} {share:.1%} < {ROOF_K_MIN:.0%}" for name, share in v.roof.items() if share < ROOF_K_MIN
    ]
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.splitlines()[0], file=sys.stderr)
        return 2
    site_yaml, out = Path(argv[0]), Path(argv[1])
    if not site_yaml.is_file() or not out.is_dir():
        print(f"judge.py: error: {site_yaml if not site_yaml.is_file() else out}: not found", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        verdict = checks.judge_plan(site_yaml, out)
    except (KeyError, FileNotFoundError, ValueError) as exc:
        print(f"judge.py: error: {site_yaml}: cannot judge: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    print(checks.format_verdict(verdict))
    bad = failures(verdict)
    print(f"  judged in {time.perf_counter() - t0:.1f} s")
    print("  verdict: " + ("PASS" if not bad else "FAIL: " + "; ".join(bad)))
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
