"""Sub-command ``demo``: plan a shipped site, fly it in the simulator, write geotags and a report.

The demo is the product end to end on one machine, with nothing to configure:

1. plan a shipped example site (``examples/sites/``, real open data) with the planner;
2. make sure the survey needs several flights (if one battery and one upload would do, lower the
   item limit per upload), and write the survey, the ``.plan`` files and the planner's report
   (``OUT/plan/``);
3. start the built-in simulator as its own process (``python -m simulator``; production code never
   imports it) on free ports at a high speed-up, with that battery;
4. fly the whole survey with the executor (``archcapture fly ... --auto-continue``: automatic
   battery swaps), which leaves the run directory ``OUT/run/`` (journal, ``geo.txt``, geotag CSV);
5. while it flies, sample the vehicle's true state from the simulator's control port, then write
   ``OUT/report.md`` and its pictures: planned vs flown path per level, photo positions coloured by
   planned-vs-actual error, coverage per level, battery use per flight.

Every process it starts is stopped in a ``finally`` (terminate, wait, kill), so an interrupted demo
leaves nothing running.

This module is the command (its options, ``run_demo`` tying the steps together, the exit
codes); each job has a module of its own: ``demo_plan`` (the site and the demo battery, steps
1-2), ``demo_flight`` (the simulator process, its true-state track and the executor, steps 3-4)
and ``demo_report`` (``report.md`` and its pictures, step 5).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

from archcapture.demo_flight import (
    DEFAULT_CONDITIONS,
    Conditions,
    TrackRecorder,
    TrackSample,
    fly_survey,
    running_simulator,
)
from archcapture.demo_plan import DEFAULT_SITE, plan_demo_survey, resolve_site, split_count
from archcapture.demo_report import DemoResult, split_flights, write_demo_report
from missions.errors import ArchcaptureError, FlightError, InputError
from missions.model import Survey

__all__ = ["register", "run_demo"]

DEFAULT_SPEED = 20.0  # simulated seconds per wall second
FLY_TIMEOUT_FACTOR = 4.0  # the fly process may take this many times its estimated wall time
FLY_TIMEOUT_EXTRA_S = 180.0  # plus this (connection, uploads, swaps)


# --------------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------------
def _default_out() -> Path:
    return Path("runs") / f"demo-{datetime.now(UTC):%Y%m%d-%H%M%S}"


def _estimated_wall_s(survey: Survey, speed: float) -> float:
    from missions.split import split_survey

    return sum(f.estimated_time_s for f in split_survey(survey, survey.drone)) / speed


def run_demo(
    site: str | None = None,
    out_dir: Path | None = None,
    *,
    speed: float = DEFAULT_SPEED,
    keep_going: bool = False,
    seed: int = 0,
    conditions: Conditions = DEFAULT_CONDITIONS,
) -> DemoResult:
    """Plan, fly and report one example site; every started process is stopped before returning."""
    if not (math.isfinite(speed) and 1.0 <= speed <= 200.0):
        raise InputError("must be between 1 and 200", field="--speed")
    started = time.monotonic()
    site_file = resolve_site(site)
    out = out_dir or _default_out()
    if out.exists() and any(out.iterdir()):
        raise InputError("output folder exists and is not empty; choose another --out", source=str(out))
    plan_dir, run_dir = out / "plan", out / "run"
    out.mkdir(parents=True, exist_ok=True)
    print(f"demo: planning {site_file} ...", flush=True)
    survey, scene = plan_demo_survey(site_file, plan_dir)
    flights = split_count(survey, survey.drone) or 0
    print(
        f"demo: {len(survey.photo_ids)} photo poses in {len(survey.missions)} missions, "
        f"{flights} flights with a {survey.drone.flight_time_s:.0f} s battery",
        flush=True,
    )
    home = (survey.takeoff.latitude_deg, survey.takeoff.longitude_deg, survey.takeoff.altitude_amsl_m)
    timeout_s = FLY_TIMEOUT_FACTOR * _estimated_wall_s(survey, speed) + FLY_TIMEOUT_EXTRA_S
    code = 1
    failure: str | None = None
    samples: list[TrackSample] = []
    try:
        with running_simulator(
            out,
            speed=speed,
            battery_s=survey.drone.flight_time_s,
            home=home,
            seed=seed,
            conditions=conditions,
        ) as sim:
            print(
                f"demo: simulator up (api port {sim.api_port}, {speed:g}x), flying in "
                f"{conditions.describe()} ...",
                flush=True,
            )
            with TrackRecorder(sim.control_port, out / "track.jsonl") as recorder:
                try:
                    code = fly_survey(
                        plan_dir / "survey.json", sim.connection_url, run_dir, timeout_s=timeout_s
                    )
                finally:
                    samples = list(recorder.samples)
    except ArchcaptureError as exc:
        if not keep_going:
            raise
        failure = exc.one_line()
        print(f"demo: {failure}; writing the report of what was flown (--keep-going)", file=sys.stderr)
    report, figures, photos = write_demo_report(
        out,
        survey,
        scene,
        run_dir,
        samples,
        speed=speed,
        wall_s=time.monotonic() - started,
        site_file=site_file,
        conditions=conditions,
    )
    taken = {p.photo_id for p in photos}
    missing = tuple(pid for pid in survey.photo_ids if pid not in taken)
    return DemoResult(
        out_dir=out,
        plan_dir=plan_dir,
        run_dir=run_dir,
        report=report,
        figures=figures,
        planned_photos=len(survey.photo_ids),
        geotags=len(photos),
        flights=len(split_flights(samples)),
        missing=missing,
        executor_exit=code,
        wall_s=time.monotonic() - started,
        failure=failure,
    )


def _print_result(result: DemoResult) -> None:
    print(
        f"demo: {result.geotags}/{result.planned_photos} photos geotagged in {result.flights} flights, "
        f"{result.wall_s:.0f} s"
    )
    print(f"  report      {result.report}")
    print(f"  pictures    {result.report.parent / 'figures'}")
    print(f"  survey      {result.plan_dir / 'survey.json'}")
    print(f"  .plan files {result.plan_dir / 'plans'}")
    print(f"  journal     {result.run_dir / 'journal.sqlite'}")
    print(f"  geo.txt     {result.run_dir / 'geo.txt'}")
    print(f"  geotags     {result.run_dir / 'geotags.csv'}")


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Let SIGTERM unwind like Ctrl-C, so the ``finally`` blocks stop the children.

    Python's default SIGTERM ends the process at once and would orphan the simulator and the
    executor; ``timeout``, ``kill`` and service managers send SIGTERM.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _conditions(args: argparse.Namespace) -> Conditions:
    wind = args.wind
    if wind is None:
        return Conditions(gps_noise_m=args.gps_noise_m, wind_ne_m_s=DEFAULT_CONDITIONS.wind_ne_m_s)
    try:
        north, east = (float(v) for v in wind.split(","))
    except ValueError:
        raise InputError(f"must be NORTH,EAST in m/s, got {wind!r}", field="--wind") from None
    if not (math.isfinite(north) and math.isfinite(east)) or math.hypot(north, east) > 15.0:
        raise InputError("must be finite and at most 15 m/s", field="--wind")
    return Conditions(gps_noise_m=args.gps_noise_m, wind_ne_m_s=(north, east))


def _demo(args: argparse.Namespace) -> int:
    with _sigterm_as_interrupt():
        if not (math.isfinite(args.gps_noise_m) and 0.0 <= args.gps_noise_m <= 10.0):
            raise InputError("must be between 0 and 10 m", field="--gps-noise-m")
        result = run_demo(
            args.site,
            args.out,
            speed=args.speed,
            keep_going=args.keep_going,
            seed=args.seed,
            conditions=_conditions(args),
        )
    _print_result(result)
    if result.failure is not None:
        raise FlightError(result.failure)
    if result.executor_exit != 0:
        raise FlightError(f"the executor stopped with exit code {result.executor_exit}; see {result.run_dir}")
    if result.missing:
        raise FlightError(f"{len(result.missing)} planned photos have no geotag (first: {result.missing[0]})")
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``demo``."""
    parser = subparsers.add_parser(
        "demo",
        help="plan an example site, fly it in the simulator with battery swaps, write geotags and a report",
        description=(
            "Plan a shipped example site (real open data), start the built-in simulator at a high "
            "speed-up, fly the whole survey with the executor over several batteries with automatic "
            "swaps, and write a run folder with the survey, the .plan files, the journal, geo.txt "
            "and a report with pictures. Everything it starts is stopped when it ends."
        ),
    )
    parser.add_argument(
        "--site",
        metavar="NAME|PATH",
        default=None,
        help=f"a shipped site name or a site file/folder (default {DEFAULT_SITE})",
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        type=Path,
        default=None,
        help="run folder to create (default runs/demo-<UTC time>)",
    )
    parser.add_argument(
        "--speed",
        metavar="N",
        type=float,
        default=DEFAULT_SPEED,
        help=f"simulator speed-up, simulated seconds per second (default {DEFAULT_SPEED:g})",
    )
    parser.add_argument(
        "--keep-going",
        action="store_true",
        help="write the report of what was flown even when the simulator or a flight fails",
    )
    parser.add_argument("--seed", type=int, default=0, help="simulator seed (default 0)")
    parser.add_argument(
        "--gps-noise-m",
        type=float,
        default=DEFAULT_CONDITIONS.gps_noise_m,
        help="GNSS error of the simulated vehicle in metres, drifting "
        f"(default {DEFAULT_CONDITIONS.gps_noise_m:g}; 0 = ideal)",
    )
    parser.add_argument(
        "--wind",
        metavar="N,E",
        default=None,
        help="mean wind in m/s blowing towards north,east, with gusts (default "
        f"{DEFAULT_CONDITIONS.wind_ne_m_s[0]:g},{DEFAULT_CONDITIONS.wind_ne_m_s[1]:g}; 0,0 = still air)",
    )
    parser.set_defaults(func=_demo)
