"""Sub-command ``plan``: site file in, survey, flight plans, report and pictures out.

Stages, each with a progress bar on a terminal (plain lines on stdout otherwise): plan the
layers, write the survey and flight plans (after the safety check), then the report: its
pictures are drawn in worker processes while this process runs the 3-D check and the caller's
``on_planned`` hook (the ``archcapture`` CLI writes the 3-D view there; planning does not know
the viewer).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from pydantic import ValidationError

from missions.errors import InputError
from missions.model import PlanSettings, Survey
from planning.solvers import SOLVERS

if TYPE_CHECKING:
    from missions.site import TileGeometry
    from planning.evaluate import Evaluation
    from planning.scene import Scene

__all__ = [
    "REPORT_MODES",
    "PlanOutcome",
    "Planned",
    "Progress",
    "plan_scene",
    "plan_settings",
    "register",
    "run_plan",
]

REPORT_MODES = ("full", "fast", "none")  # full: pictures + 3-D check + baseline; fast: the check only


@dataclass(frozen=True)
class Planned:
    """What a finished plan hands to the ``on_planned`` hook: the survey, its scene, the 3-D checks."""

    out: Path
    survey: Survey
    scene: Scene
    check: Evaluation | None  # the walls
    roof_check: Evaluation | None = None


class Progress:
    """Stage progress: tqdm bars on a terminal, one plain line per finished stage otherwise."""

    def __init__(self, *, enabled: bool, terminal: bool, stream: TextIO | None = None) -> None:
        self.enabled, self.terminal = enabled, terminal
        self.stream = stream if stream is not None else (sys.stderr if terminal else sys.stdout)
        self._bar: Any = None
        self._t0 = time.perf_counter()

    def done(self, stage: str, seconds: float, detail: str = "") -> None:
        """A stage finished."""
        if self.enabled:
            extra = f": {detail}" if detail else ""
            print(f"plan: {stage} done in {seconds:.1f} s{extra}", file=self.stream, flush=True)

    def pictures(self, done: int, total: int) -> None:
        """``done`` of ``total`` pictures drawn (a bar on a terminal; silent otherwise)."""
        if not (self.enabled and self.terminal):
            return
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc="pictures", unit="fig", file=self.stream, leave=False)
        self._bar.update(done - self._bar.n)
        if done >= total:
            self._bar.close()


def plan_settings(base: PlanSettings, args: argparse.Namespace) -> PlanSettings:
    """The site's plan settings with the command line's overrides (``--solver``, ``--k``, ...)."""
    updates = {
        "solver": args.solver,
        "k": args.k,
        "seed": args.seed,
        "visibility_model": args.visibility,
        "photos_per_mission": args.photos_per_mission,
        "for_reconstruction": False if args.coverage else None,
    }
    updates = {k: v for k, v in updates.items() if v is not None}
    try:
        return PlanSettings.model_validate({**base.model_dump(), **updates})
    except ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(p) for p in err["loc"])
        raise InputError(err["msg"], source="command line", field=f"--{field.replace('_', '-')}") from exc


@dataclass(frozen=True)
class PlanOutcome:
    """What ``plan_scene`` wrote: the survey, how many flights, the report (if any), the wall check."""

    survey: Survey
    flights: int
    report: Path | None
    check: Evaluation | None
    flight_time_s: float = 0.0  # the flights' estimated times, summed


def plan_scene(
    scene: Scene,
    out: Path,
    *,
    report_mode: str = "full",
    evaluate: bool = True,
    progress: Progress | None = None,
    on_planned: Callable[[Planned], None] | None = None,
    t0: float | None = None,
    workers: int | None = None,
) -> PlanOutcome:
    """Plan ``scene`` and write every output into ``out``: what ``archcapture plan`` does after reading.

    The district planner calls this for each building, so a building planned in a district and
    the same building planned alone run the same code. ``workers``: processes for the layers
    (``planning.pipeline.plan_details``; a district task passes 1, its one CPU).
    """
    from missions.export.outputs import write_outputs
    from planning.pipeline import plan_details

    progress = progress if progress is not None else Progress(enabled=False, terminal=False)
    t0 = time.perf_counter() if t0 is None else t0
    details = plan_details(scene, progress=progress.enabled and progress.terminal, workers=workers)
    survey = details.survey
    progress.done("planning", time.perf_counter() - t0, f"{len(survey.missions)} missions")
    out.mkdir(parents=True, exist_ok=True)
    flights = 0
    flight_time_s = 0.0
    checks: list[Evaluation | None] = [None]

    def outputs(check: Evaluation | None, roof: Evaluation | None = None) -> None:
        nonlocal flights, flight_time_s
        t = time.perf_counter()
        files = write_outputs(survey, out)  # refuses (nothing written) unless every flight is safe
        flights = len(files.flights)
        flight_time_s = sum(f.estimated_time_s for f in files.flights)
        checks[0] = check
        progress.done("survey and flight plans", time.perf_counter() - t, f"{flights} flights")
        if on_planned is not None:
            t = time.perf_counter()
            on_planned(Planned(out, survey, scene, check, roof))
            progress.done("3-D view", time.perf_counter() - t)

    report: Path | None = None
    if report_mode == "none":
        outputs(None)
    else:
        from planning.report import write_report

        report = write_report(
            survey,
            scene,
            out,
            details,
            evaluate=evaluate,
            baseline=report_mode == "full",
            pictures=report_mode == "full",
            meanwhile=outputs,
            on_stage=lambda stage, seconds: progress.done(stage, seconds),
            on_picture=progress.pictures,
        )
    return PlanOutcome(survey, flights, report, checks[0], flight_time_s)


def run_plan(
    args: argparse.Namespace,
    on_planned: Callable[[Planned], None] | None = None,
    on_district: Callable[[argparse.Namespace, TileGeometry], int] | None = None,
) -> int:
    """Load the site, plan, write every output; print where they went.

    A site of many buildings (``building_id``) with more than one target is a district: it is
    handed to ``on_district`` (the ``archcapture`` CLI runs ``district`` there, on Ray; planning
    does not import it). One target, or ``--target ID``, is planned here like any site.
    """
    import dataclasses

    from missions.site import read_tile
    from planning.scene import load_scene

    report_mode = "none" if args.no_report else args.report
    terminal = sys.stderr.isatty()
    progress = Progress(enabled=not args.no_progress, terminal=terminal)
    t0 = time.perf_counter()
    tile = read_tile(args.site)
    target = getattr(args, "target", None)
    if tile is None:
        if target is not None:
            raise InputError(
                f"{args.site} is one building (no feature has a building id): drop --target", field="--target"
            )
        scene = load_scene(args.site)
    elif target is None and len(tile.target_ids) > 1:
        if on_district is None:
            raise InputError(
                f"{args.site} selects {len(tile.target_ids)} buildings: a district needs the "
                "archcapture command",
                field="targets",
            )
        return on_district(args, tile)
    else:
        from planning.tile import build_tile, tile_scene

        building_id = target if target is not None else tile.target_ids[0]
        tile.building(building_id)  # a SiteError naming the file when there is no such building
        scene = tile_scene(build_tile(tile), building_id)
    scene = dataclasses.replace(scene, plan=plan_settings(scene.plan, args))
    out = Path(args.out)
    done = plan_scene(
        scene,
        out,
        report_mode=report_mode,
        evaluate=not args.no_evaluate,
        progress=progress,
        on_planned=on_planned,
        t0=t0,
    )
    photos = len(done.survey.photo_ids)
    where = f" (report: {done.report})" if done.report is not None else ""
    print(
        f"planned {len(done.survey.missions)} missions, {photos} photos, {done.flights} flights -> {out}{where}"
    )
    return 0


def register(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
    *,
    on_planned: Callable[[Planned], None] | None = None,
    on_district: Callable[[argparse.Namespace, TileGeometry], int] | None = None,
) -> None:
    """Add ``plan``; ``on_planned`` runs after the survey is written (the 3-D view), ``on_district``
    plans a site of many target buildings (the district planner, on Ray)."""
    parser = subparsers.add_parser(
        "plan",
        help="plan a survey of a site: safe paths, camera poses, flight plans and a report",
        description="Plan wall layers and a roof lawnmower for the building in SITE and write survey.json, "
        "plans/flight-NN.plan (+ .waypoints), missions/, survey.kml, survey.geojson, report.md and pictures, "
        "scene.glb and viewer.html (the 3-D view) to OUT.",
    )
    parser.add_argument("site", help="site file (YAML or JSON)")
    parser.add_argument("-o", "--out", required=True, help="output folder (created; plans/ is replaced)")
    parser.add_argument(
        "--solver", choices=SOLVERS, help="pose optimiser (default: the site's, else min-photos)"
    )
    parser.add_argument("--k", type=int, help="views required of every wall patch")
    parser.add_argument("--seed", type=int, help="random seed (GA)")
    parser.add_argument("--visibility", choices=("strict", "paper"), help="visibility model")
    parser.add_argument("--photos-per-mission", type=int, help="fixed N per mission for greedy/exact/ga")
    parser.add_argument(
        "--coverage",
        action="store_true",
        help="the coverage plan (plan.for_reconstruction: false): the fewest photos that give every "
        "wall patch K views, for inspection; predicted to fall into several SfM models",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars or stage lines")
    parser.add_argument(
        "--no-evaluate", action="store_true", help="skip the independent 3-D check in the report"
    )
    parser.add_argument(
        "--report",
        choices=REPORT_MODES,
        default="full",
        help="full (default): pictures, 3-D check and baseline; fast: report.md with the plan's 3-D check "
        "only, no pictures; none: no report",
    )
    parser.add_argument("--no-report", action="store_true", help="the same as --report none")
    district = parser.add_argument_group(
        "district", "a site of many buildings (features grouped by building_id): each target its own survey"
    )
    district.add_argument("--target", help="plan only this building of a many-building site, into OUT itself")
    district.add_argument(
        "--ray-address",
        help="Ray cluster to plan on (e.g. ray://host:10001; default RAY_ADDRESS, else a local Ray)",
    )
    district.add_argument(
        "--serial", action="store_true", help="plan the buildings one after another in this process (no Ray)"
    )
    district.add_argument(
        "--in-flight", type=int, help="most building tasks running or queued at once (default 2 x the CPUs)"
    )
    district.add_argument(
        "--no-resume", action="store_true", help="re-plan every building (default: skip those already done)"
    )

    def run(args: argparse.Namespace) -> int:
        return run_plan(args, on_planned, on_district)

    parser.set_defaults(func=run)
