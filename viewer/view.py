"""What ``archcapture view`` and ``archcapture plan`` do with the 3-D view: write it, find it, open it."""

from __future__ import annotations

import os
import sys
import webbrowser
from pathlib import Path

import trimesh

from missions.errors import InputError
from missions.io import load_survey
from missions.model import Survey
from missions.site import read_site
from viewer.glb import build_scene, write_glb
from viewer.inputs import ViewInput
from viewer.page import write_page
from viewer.run import add_run, read_geotags, read_track

__all__ = [
    "GLB_NAME",
    "PAGE_NAME",
    "find_plan_scene",
    "open_page",
    "view_folder",
    "write_planned_view",
    "write_run_view",
]

GLB_NAME = "scene.glb"
PAGE_NAME = "viewer.html"
RUN_MARKERS = ("geotags.csv", "journal.sqlite")
TRACK_NAME = "track.jsonl"


def write_planned_view(view: ViewInput, out_dir: str | Path) -> tuple[Path, Path]:
    """``OUT/scene.glb`` and ``OUT/viewer.html`` of a planned survey."""
    out = Path(out_dir)
    glb = write_glb(build_scene(view), out / GLB_NAME)
    return glb, write_page(glb, out / PAGE_NAME, f"archcapture: {view.survey.name}")


def find_plan_scene(run_dir: Path, plan_dir: Path | None) -> Path | None:
    """The planned ``scene.glb`` a run was flown from: ``--plan``, else a ``plan/`` beside the run folder."""
    candidates = [plan_dir / GLB_NAME] if plan_dir is not None else []
    candidates += [run_dir.parent / "plan" / GLB_NAME]
    for path in candidates:
        if path.is_file():
            return path
    if plan_dir is not None:
        raise InputError(f"no {GLB_NAME} here (plan it with archcapture plan -o)", source=str(plan_dir))
    return None


def write_run_view(run_dir: str | Path, plan_dir: str | Path | None = None) -> Path:
    """``RUN_DIR/scene.glb`` and ``RUN_DIR/viewer.html``: the plan with the flown track and photos taken."""
    run = Path(run_dir)
    survey = load_survey(run / "survey.json")
    planned = find_plan_scene(run, None if plan_dir is None else Path(plan_dir))
    if planned is not None:
        try:
            scene: trimesh.Scene = trimesh.load(planned, force="scene")  # type: ignore[assignment]
        except Exception as exc:  # trimesh raises many kinds on a damaged file
            raise InputError(f"cannot read the planned scene: {exc}", source=str(planned)) from exc
    else:  # no planned view beside the run: the building from the survey's site file, if it is there
        scene = build_scene(site_view(survey, run))
    taken = read_geotags(run / "geotags.csv", survey) if (run / "geotags.csv").is_file() else []
    track_file = next((p for p in (run / TRACK_NAME, run.parent / TRACK_NAME) if p.is_file()), None)
    track = read_track(track_file, survey) if track_file is not None else []
    add_run(scene, survey, taken, track)
    glb = write_glb(scene, run / GLB_NAME)
    return write_page(glb, run / PAGE_NAME, f"archcapture: {survey.name}, flown")


def site_view(survey: Survey, folder: Path) -> ViewInput:
    """The survey with the building and obstacles of its site file (no coverage: that needs the planner).

    The site file is where ``folder``'s survey.json names it (``Survey.site_path``); when it is
    gone the view shows the survey alone (paths, frusta, take-off, geofence).
    """
    path = survey.site_path(folder / "survey.json")
    if path is not None and path.is_file():
        try:
            geo = read_site(path)
        except InputError:
            return ViewInput(survey)
        return ViewInput(
            survey,
            building=geo.building,
            obstacles=geo.obstacles,
            building_mesh=geo.building_mesh,
            site_mesh=geo.site_mesh,
        )
    return ViewInput(survey)


def view_folder(folder: str | Path, plan_dir: str | Path | None = None) -> Path:
    """The page for a planned output folder (as written by ``plan``) or a run folder (written now)."""
    path = Path(folder)
    if not (path / "survey.json").is_file():
        raise InputError("not a planned output or run folder (no survey.json)", source=str(path))
    if any((path / marker).is_file() for marker in RUN_MARKERS):
        return write_run_view(path, plan_dir)
    page, glb = path / PAGE_NAME, path / GLB_NAME
    if not page.is_file():
        if not glb.is_file():
            raise InputError(f"no {GLB_NAME}: plan it again with archcapture plan", source=str(path))
        write_page(glb, page, f"archcapture: {load_survey(path / 'survey.json').name}")
    return page


def open_page(page: Path) -> bool:
    """Open the page in the default browser when there is a display; False when it was not opened."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return False
    return webbrowser.open(page.resolve().as_uri())
