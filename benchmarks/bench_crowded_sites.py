"""Crowded real sites (issue 9): plan time with the real CLI and the independent judge's figures.

Run: ``.venv/bin/python benchmarks/bench_crowded_sites.py [--no-judge] [SITE ...]``. For every DSM
example site (or the ones named), runs ``archcapture plan`` once, prints its wall time, then the
figures of ``tests/acceptance/judge.py`` (clearance, coverage, bound, roofs, baseline). Target
(issue 9 Done-when): a plan in <= 15 s on 2 cores; exits 1 when a site takes longer or fails to plan.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "acceptance"))

import crowded_checks as checks  # noqa: E402
from judge import failures  # noqa: E402

SITES = (
    "helsinki-lasipalatsi-dsm",
    "helsinki-kamppi-dsm",
    "delft-3dbag-dsm",
    "denhaag-3dbag-row",
    "helsinki-kamppi-slope",
)
PLAN_TIME_LIMIT_S = 15.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sites", nargs="*", default=list(SITES))
    parser.add_argument("--no-judge", action="store_true", help="time the plans only")
    args = parser.parse_args()
    exe = Path(sys.executable).with_name("archcapture")
    cli = [str(exe)] if exe.exists() else [sys.executable, "-m", "archcapture"]
    slow_or_failed = []
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.sites:
            site_yaml = ROOT / "examples" / "sites" / name / "site.yaml"
            out = Path(tmp) / name
            t0 = time.perf_counter()
            run = subprocess.run(
                [*cli, "plan", str(site_yaml), "-o", str(out), "--no-progress"],
                capture_output=True,
                text=True,
                cwd=ROOT,
            )
            seconds = time.perf_counter() - t0
            status = "ok" if run.returncode == 0 else f"exit {run.returncode}: {run.stderr.strip()[-300:]}"
            print(f"{name}: plan {seconds:.1f} s ({status})", flush=True)
            if run.returncode != 0 or seconds > PLAN_TIME_LIMIT_S:
                slow_or_failed.append(name)
            verdict = "-"
            if run.returncode == 0 and not args.no_judge:
                v = checks.judge_plan(site_yaml, out)
                print(checks.format_verdict(v), flush=True)
                bad = failures(v)
                verdict = "PASS" if not bad else "FAIL"
            rows.append((name, seconds, status == "ok", verdict))
    print("\nsite                        plan s  planned  judge")
    for name, seconds, ok, verdict in rows:
        print(f"{name:<27} {seconds:6.1f}  {'yes' if ok else 'no':>7}  {verdict}")
    print(f"target: every plan <= {PLAN_TIME_LIMIT_S:g} s; over or failed: {slow_or_failed or 'none'}")
    return 1 if slow_or_failed else 0


if __name__ == "__main__":
    sys.exit(main())
