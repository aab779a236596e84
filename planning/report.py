"""``OUT/report.md`` and its pictures: what was planned, how well it covers, how safe it is.

The pictures are drawn in a forked worker process while this process runs the 3-D check (one
shared ray-casting scene for the plan and the baseline) and whatever the caller hands in as
``meanwhile`` (the CLI writes the survey and the 3-D view there), then this process draws what
is left beside the worker. Where ``fork`` is not available they are drawn here, one by one.
"""

from __future__ import annotations

import multiprocessing
import shutil
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from missions.model import Mission, MissionKind, Survey
from planning.boundary import footprint_all
from planning.evaluate import (
    Evaluation,
    baseline_photos,
    check_scene,
    evaluate_photos,
    evaluate_roof,
    evaluate_survey,
)
from planning.pipeline import PlanDetails, plan_details
from planning.scene import Scene
from planning.shortfall import shortfall
from planning.viewgraph import ViewGraph, summary_lines, survey_viewgraph, write_viewgraph

__all__ = ["PICTURE_WORKERS", "report_markdown", "write_report"]

# One forked drawing process, which this process joins once its own work (outputs, 3-D check, 3-D
# view) is done: a second worker cost 0.5 s more CPU (its own matplotlib import and font cache) for no
# speed on 2 cores, and the machine is shared.
PICTURE_WORKERS = 1
POLL_S = 0.05

Job = tuple[Path, Callable[[], Path]]


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100.0 * x:.1f}"


def _m(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2f}"


def _mission_table(survey: Survey) -> list[str]:
    k = survey.plan.k
    rows = [
        f"| mission | kind | altitude (m) | photos | transits | >=1 (%) | >={k} (%) | >={k} of seeable (%) | U | bound | "
        "clear wall (m) | clear obst. (m) | path (m) | est. time (s) | solver | solve (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in survey.missions:
        s = m.stats
        wall = m.kind is MissionKind.WALL
        rows.append(
            f"| {m.id} | {m.kind.value} | {m.altitude_m:.1f} | {s.photo_count} | {s.transit_count} | "
            f"{_pct(s.coverage[0]) if wall and s.coverage else '-'} | {_pct(s.coverage[-1]) if wall and s.coverage else '-'} | "
            f"{_pct(s.coverage_of_visible[-1]) if wall and s.coverage_of_visible else '-'} | "
            f"{s.deficit_u:.0f} | {'-' if s.lower_bound_u is None else f'{s.lower_bound_u:.0f}'} | "
            f"{_m(s.min_clearance_wall_m)} | {_m(s.min_clearance_obstacle_m)} | {s.path_length_m:.0f} | "
            f"{s.estimated_time_s:.0f} | {s.solver} | {s.solve_time_s:.3f} |"
        )
    return rows


def report_markdown(
    survey: Survey,
    ours: Evaluation | None,
    base: Evaluation | None,
    pictures: list[str],
    site_model: list[str] | None = None,
    unseen: list[str] | None = None,
    viewgraph: list[str] | None = None,
) -> str:
    """The report text; ``site_model`` says what the obstacle model holds, ``unseen`` what the plan
    leaves short of K views and why (``planning.shortfall``)."""
    k = survey.plan.k
    walls = [m for m in survey.missions if m.kind is MissionKind.WALL]
    lines = [
        f"# Survey plan: {survey.name}",
        "",
        f"Site `{survey.site_file}`; take-off at ({survey.takeoff.x_m:.1f}, {survey.takeoff.y_m:.1f}) m "
        f"= {survey.takeoff.latitude_deg:.7f}, {survey.takeoff.longitude_deg:.7f}; altitude limit {survey.max_altitude_m:.0f} m.",
        f"{len(walls)} wall missions and {len(survey.missions) - len(walls)} roof mission(s); "
        f"{len(survey.photo_ids)} photos in all; K = {k}, distance {survey.plan.distance_m:.1f} m, "
        f"min clearance {survey.plan.min_clearance_m:.1f} m, solver `{survey.plan.solver}`, "
        f"visibility `{survey.plan.visibility_model}`.",
        "",
    ]
    if ours is not None:
        lines += [
            "## Independent 3-D check of the walls",
            "",
            "Frustum from heading and gimbal pitch, incidence <= 70 deg, range <= 3 d, ray-cast line of sight "
            "through the building and obstacle meshes (`planning.evaluate`). "
            f"Observable wall (free space in front at the flight clearance): {_pct(ours.observable_fraction)}% of all wall area; "
            "the fractions below are of the observable wall.",
            "",
            "| photos | wall area (m2) | " + " | ".join(f">={j} views (%)" for j in range(1, k + 1)) + " |",
            "|---|---|" + "---|" * k,
            f"| {ours.photo_count} (this plan) | {ours.wall_area_m2:.0f} | "
            + " | ".join(_pct(f) for f in ours.area_fraction)
            + " |",
        ]
        if base is not None:
            lines.append(
                f"| {base.photo_count} (evenly spaced baseline) | {base.wall_area_m2:.0f} | "
                + " | ".join(_pct(f) for f in base.area_fraction)
                + " |"
            )
            lines += [
                "",
                f"This plan uses {100.0 * ours.photo_count / max(base.photo_count, 1):.0f}% of the baseline's photos.",
            ]
        lines.append("")
    if viewgraph:
        lines += viewgraph
    if site_model:
        lines += ["## Site model", "", *[f"- {n}" for n in site_model], ""]
    if unseen:
        lines += ["## What was not seen, and why", "", *unseen, ""]
    lines += ["## Missions", "", *_mission_table(survey), ""]
    stage_rows = [
        "| mission | "
        + " | ".join(["obstacle map", "safe path", "visibility", "optimisation", "legs"])
        + " |",
        "|---|---|---|---|---|---|",
    ]
    for m in walls:
        t = m.stats.stage_times_s
        stage_rows.append(
            f"| {m.id} | "
            + " | ".join(
                f"{t.get(n, 0.0):.3f}"
                for n in ("obstacle_map", "safe_path", "visibility", "optimisation", "legs")
            )
            + " |"
        )
    lines += ["## Stage times (s)", "", *stage_rows, ""]
    notes = list(survey.notes) + [f"{m.id}: {n}" for m in survey.missions for n in m.stats.notes]
    if notes:
        lines += ["## Notes", "", *[f"- {n}" for n in notes], ""]
    if pictures:
        lines += ["## Pictures", "", *[f"![{p}]({p})" for p in pictures], ""]
    return "\n".join(lines)


def _picture_jobs(survey: Survey, scene: Scene, out: Path, details: PlanDetails) -> list[Job]:
    """One job per picture: the overview, then one per mission (the roof's with every roof polygon).

    matplotlib is imported by the jobs, so it loads only in a process that draws.
    """
    outline = footprint_all(scene)
    roofs = [(level.footprint, level.height_m) for level in scene.levels]
    take = (survey.takeoff.x_m, survey.takeoff.y_m)

    def overview(path: Path = out / "overview.png") -> Path:
        from planning.plotting import plot_overview

        return plot_overview(path, survey, outline)

    jobs: list[Job] = [(out / "overview.png", overview)]
    for m in survey.missions:

        def draw(path: Path = out / f"plan-{m.id}.png", m: Mission = m) -> Path:
            from planning.plotting import RoofPolygon, plot_mission

            polygons = [RoofPolygon(poly, height) for poly, height in roofs]
            return plot_mission(path, m, details.walls.get(m.id), take, outline=outline, roofs=polygons)

        jobs.append((out / f"plan-{m.id}.png", draw))
    return jobs


def _draw_share(jobs: Sequence[Job]) -> None:
    for _, draw in jobs:
        draw()


def _draw_claimed(jobs: Sequence[Job], counter: Any) -> None:
    """Draw the next unclaimed job until none is left (the worker and, once free, this process)."""
    while True:
        with counter.get_lock():
            index = counter.value
            counter.value += 1
        if index >= len(jobs):
            return
        jobs[index][1]()


@contextmanager
def _drawing(jobs: Sequence[Job], on_picture: Callable[[int, int], None] | None) -> Iterator[None]:
    """Draw ``jobs`` in a forked worker while the body runs; then help it, and wait for it.

    Jobs are claimed one at a time from a shared counter, so this process, once the body is done,
    draws whatever the worker has not started: on a loaded machine the worker alone set the end.
    When the body raises (say the survey failed its safety check), the worker is stopped and the
    caller throws the staging folder away: no picture of a refused plan is left behind.
    """
    forking = bool(jobs) and PICTURE_WORKERS >= 1 and "fork" in multiprocessing.get_all_start_methods()
    if not forking:
        yield
        for i, (_, draw) in enumerate(jobs):
            draw()
            if on_picture is not None:
                on_picture(i + 1, len(jobs))
        return
    context = multiprocessing.get_context("fork")
    counter = context.Value("i", 0)
    procs = [
        context.Process(target=_draw_claimed, args=(jobs, counter), name="report.pictures")
        for _ in range(PICTURE_WORKERS)
    ]
    with warnings.catch_warnings():
        # Python 3.12+ warns of fork() beside threads (tqdm's monitor, Embree's pool); the worker
        # only draws with matplotlib and touches none of their locks.
        warnings.simplefilter("ignore", DeprecationWarning)
        for proc in procs:
            proc.start()
    try:
        yield
    except BaseException:
        for proc in procs:
            proc.terminate()
            proc.join()
        raise
    _draw_claimed(jobs, counter)
    while any(proc.is_alive() for proc in procs):
        if on_picture is not None:
            on_picture(sum(path.exists() for path, _ in jobs), len(jobs))
        time.sleep(POLL_S)
    for proc in procs:
        proc.join()
    missing = [job for job in jobs if not job[0].exists()]  # a worker died: draw here, errors surface
    _draw_share(missing)
    if on_picture is not None:
        on_picture(len(jobs), len(jobs))


def write_report(
    survey: Survey,
    scene: Scene,
    out_dir: str | Path,
    details: PlanDetails | None = None,
    *,
    evaluate: bool = True,
    baseline: bool = True,
    pictures: bool = True,
    meanwhile: Callable[[Evaluation | None, Evaluation | None], None] | None = None,
    on_stage: Callable[[str, float], None] | None = None,
    on_picture: Callable[[int, int], None] | None = None,
) -> Path:
    """Write ``report.md``, ``overview.png`` and one ``plan-<mission>.png`` per mission into ``out_dir``.

    ``evaluate`` runs the independent 3-D check (``baseline``: of the evenly spaced baseline too);
    ``meanwhile`` is called with the plan's wall and roof checks while the pictures are still being
    drawn (the roof check is not in the report: it colours the 3-D view's roof);
    ``on_stage(name, seconds)`` hears of each finished stage, ``on_picture(done, total)`` of pictures.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if details is None or details.survey is not survey:
        details = plan_details(scene)
    staging = Path(tempfile.mkdtemp(prefix=".pictures-", dir=out))
    try:
        jobs = _picture_jobs(survey, scene, staging, details) if pictures else []
        ours = base = roof = None
        graph: ViewGraph | None = None
        t_pictures = t0 = time.perf_counter()
        with _drawing(jobs, on_picture):
            if evaluate:
                check = details.check if details.check is not None else check_scene(scene)
                ours = evaluate_survey(survey, scene, check=check)
                roof = evaluate_roof(survey, scene, mesh=check.mesh) if meanwhile is not None else None
                base = evaluate_photos(scene, baseline_photos(details.planned or scene), check=check) if baseline else None
                graph = details.graph if details.graph is not None else survey_viewgraph(survey, scene, check=check)
                if on_stage is not None:
                    on_stage("3-D check", time.perf_counter() - t0)
            if meanwhile is not None:
                meanwhile(ours, roof)
        if on_stage is not None and jobs:
            on_stage("pictures (drawn alongside)", time.perf_counter() - t_pictures)
        for picture, _ in jobs:
            picture.replace(out / picture.name)
        if graph is not None:  # written once the plan's outputs are: a refused plan leaves none
            write_viewgraph(graph, out / "viewgraph.json")
        names = [picture.name for picture, _ in jobs]
        if pictures and graph is not None:
            from planning.plotting import plot_viewgraph

            names.append(plot_viewgraph(out / "viewgraph.png", graph, footprint_all(scene)).name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    plan = survey.plan
    unseen = shortfall(details.walls, plan.k, plan.range_m, plan.max_incidence_deg, ours).lines(plan.k)
    if ours is not None:
        unseen.append(
            f"Share of the wall any plan could see (free space in front at the flight clearance, "
            f"`planning.evaluate`): {_pct(ours.observable_fraction)} %."
        )
    path = out / "report.md"
    text = report_markdown(
        survey,
        ours,
        base,
        names,
        scene.site_model.summary(),
        unseen,
        summary_lines(graph, plan.for_reconstruction) if graph is not None else None,
    )
    path.write_text(text, encoding="utf-8")
    return path
