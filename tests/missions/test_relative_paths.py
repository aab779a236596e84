"""survey.json names its site file relative to itself: every command works from any directory.

Planned from one working directory with relative arguments, then read (check, export, view)
from another, and after moving the site and the output folder together.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from missions.io import load_survey
from viewer.view import site_view

REPO = Path(__file__).resolve().parents[2]
BOX = REPO / "examples" / "sites" / "synthetic-box"


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [sys.executable, "-m", "archcapture", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
        env=env,
    )


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("rel")
    shutil.copytree(BOX, root / "sites" / "box")
    done = cli("plan", "sites/box/site.yaml", "-o", "out", "--no-report", "--no-progress", cwd=root)
    assert done.returncode == 0, done.stderr
    (root / "elsewhere" / "deeper").mkdir(parents=True)
    return root


def test_site_file_is_stored_relative_to_survey_json(work: Path) -> None:
    stored = json.loads((work / "out" / "survey.json").read_text())["site_file"]
    assert stored == "../sites/box/site.yaml"
    assert load_survey(work / "out" / "survey.json").site_path() == work / "sites" / "box" / "site.yaml"


def test_check_export_and_view_from_another_directory(work: Path) -> None:
    here = work / "elsewhere" / "deeper"
    done = cli("check", "../../out/survey.json", cwd=here)
    assert done.returncode == 0, done.stderr
    done = cli("export", "../../out/survey.json", "-o", "exported", cwd=here)
    assert done.returncode == 0, done.stderr
    # the re-exported survey names the same site file, relative to its own new folder
    stored = json.loads((here / "exported" / "survey.json").read_text())["site_file"]
    assert stored == "../../../sites/box/site.yaml"
    assert (here / "exported" / stored).resolve() == (work / "sites" / "box" / "site.yaml").resolve()
    done = cli("view", "../../out", "--no-open", cwd=here)
    assert done.returncode == 0, done.stderr


def test_site_and_output_moved_together_still_resolve(work: Path, tmp_path: Path) -> None:
    moved = tmp_path / "moved"
    shutil.copytree(work / "sites", moved / "sites")
    shutil.copytree(work / "out", moved / "out")
    shutil.rmtree(work / "sites")  # the old place is gone: only the relative link can find it
    try:
        survey = load_survey(moved / "out" / "survey.json")
        assert survey.site_path() == moved / "sites" / "box" / "site.yaml"
        view = site_view(survey, moved / "out")
        assert view.building, "the viewer did not find the building of the moved site file"
        done = cli("check", str(survey.site_path()), cwd=tmp_path)
        assert done.returncode == 0, done.stderr
    finally:
        shutil.copytree(moved / "sites", work / "sites")
