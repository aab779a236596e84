"""``archcapture plan`` of a district: the thin glue from the command line to ``district.runner``.

``planning.cli.run_plan`` hands a site with more than one target here (through the hook the
``archcapture`` CLI passes it; planning does not import this package). Exit code 0 when every
building planned, 3 (``PlanningError``'s) when some failed: the summary names them.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

from missions.errors import InputError, PlanningError
from missions.site import TileGeometry
from planning.cli import Planned, plan_settings

__all__ = ["KILL_ENV", "run"]

KILL_ENV = "ARCHCAPTURE_DISTRICT_KILL"  # fault injection: comma-separated building ids whose worker dies
JSON_EVERY_S = 2.0  # the running district.json is rewritten at most this often (and at the end)


def run(
    args: argparse.Namespace, geo: TileGeometry, on_planned: Callable[[Planned], None] | None = None
) -> int:
    """Plan every target of ``geo`` into ``args.out`` (a survey per building plus the district summary)."""
    from district.runner import DistrictOptions, run_district
    from district.summary import write_district_json, write_summary
    from district.work import WorkOrder
    from planning.tile import build_tile

    if args.in_flight is not None and args.in_flight < 1:
        raise InputError(
            f"must be at least 1, got {args.in_flight}", source="command line", field="--in-flight"
        )
    if args.serial and args.ray_address:
        raise InputError("give --serial or --ray-address, not both", source="command line", field="--serial")
    report_mode = "none" if args.no_report else args.report
    t0 = time.perf_counter()
    if not args.serial and (args.ray_address or os.environ.get("RAY_ADDRESS")):
        from district.ray_connect import connect_ray

        connect_ray(args.ray_address)  # a cluster that does not answer fails now, before the tile is built
    tile = build_tile(geo)
    kill = frozenset(b for b in os.environ.get(KILL_ENV, "").split(",") if b)
    order = WorkOrder(
        plan=plan_settings(geo.site.plan, args),
        report_mode=report_mode,
        evaluate=not args.no_evaluate,
        on_planned=on_planned,
        kill=kill,
    )
    options = DistrictOptions(
        address=args.ray_address, serial=args.serial, in_flight=args.in_flight, resume=not args.no_resume
    )
    out = Path(args.out)
    total = len(geo.target_ids)
    show = not args.no_progress

    last_write = [0.0]
    latest: list[object] = []

    def on_result(run: object, building_id: str) -> None:
        from district.runner import DistrictRun

        assert isinstance(run, DistrictRun)
        latest[:] = [run]
        if time.perf_counter() - last_write[0] >= JSON_EVERY_S or len(run.records) == total:
            # every few seconds, not per result: rewriting N records N times is O(N^2) at 10 000
            write_district_json(run, tile, final=False)
            last_write[0] = time.perf_counter()
        if show:
            r = run.records[building_id]
            what = f"{r['photos']} photos, {r['flights']} flights" if r["status"] == "planned" else r["error"]
            print(
                f"district: {len(run.records)}/{total} {building_id} {r['status']} "
                f"({r['plan_s']:.1f} s): {what}",
                file=sys.stderr if sys.stderr.isatty() else sys.stdout,
                flush=True,
            )

    if show:
        print(
            f"district: {total} buildings, tile model built in {time.perf_counter() - t0:.1f} s", flush=True
        )
    try:
        run_result = run_district(tile, out, order, options, on_result=on_result)
    except KeyboardInterrupt:  # keep every finished building for the resume, then stop as asked
        from district.runner import DistrictRun

        if latest and isinstance(latest[0], DistrictRun):
            write_district_json(latest[0], tile, final=False)
        raise
    run_result.wall_s = time.perf_counter() - t0
    write_summary(run_result, tile)
    failed = [b for b, r in run_result.records.items() if r["status"] == "failed"]
    planned = len(run_result.records) - len(failed)
    print(
        f"district: {planned} of {total} buildings planned ({run_result.skipped} kept from the last run), "
        f"{len(failed)} failed, in {run_result.wall_s:.1f} s on {run_result.engine} -> {out / 'district.md'}"
    )
    if failed:
        raise PlanningError(
            f"{len(failed)} of {total} buildings failed "
            f"({', '.join(failed[:5])}{', ...' if len(failed) > 5 else ''}); "
            f"see {out / 'district.md'}; run the same command again to plan only those"
        )
    return 0
