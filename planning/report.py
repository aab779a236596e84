"""``OUT/report.md`` and its pictures: what was planned, how well it covers, how safe it is."""

from __future__ import annotations

from pathlib import Path

from missions.model import MissionKind, Survey
from planning.boundary import footprint_all
from planning.evaluate import Evaluation, baseline_photos, evaluate_photos, evaluate_survey
from planning.pipeline import PlanDetails, plan_details
from planning.plotting import plot_mission, plot_overview
from planning.scene import Scene
from planning.shortfall import shortfall

__all__ = ["report_markdown", "write_report"]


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


def write_report(
    survey: Survey,
    scene: Scene,
    out_dir: str | Path,
    details: PlanDetails | None = None,
    *,
    evaluate: bool = True,
) -> Path:
    """Write ``report.md``, ``overview.png`` and one ``plan-<mission>.png`` per mission into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if details is None or details.survey is not survey:
        details = plan_details(scene)
    pictures = [plot_overview(out / "overview.png", survey, footprint_all(scene)).name]
    take = (survey.takeoff.x_m, survey.takeoff.y_m)
    for m in survey.missions:
        pictures.append(plot_mission(out / f"plan-{m.id}.png", m, details.walls.get(m.id), take).name)
    ours = evaluate_survey(survey, scene) if evaluate else None
    base = evaluate_photos(scene, baseline_photos(scene)) if evaluate else None
    plan = survey.plan
    unseen = shortfall(details.walls, plan.k, plan.range_m, plan.max_incidence_deg).lines(plan.k)
    if ours is not None:
        unseen.append(
            f"Share of the wall any plan could see (free space in front at the flight clearance, "
            f"`planning.evaluate`): {_pct(ours.observable_fraction)} %."
        )
    path = out / "report.md"
    text = report_markdown(survey, ours, base, pictures, scene.site_model.summary(), unseen)
    path.write_text(text, encoding="utf-8")
    return path
