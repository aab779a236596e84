"""``archcapture plan --report full|fast|none``: what each writes (for users who iterate)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BOX = REPO / "examples" / "sites" / "synthetic-box" / "site.yaml"


def _plan(out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-m", "archcapture", "plan", str(BOX), "-o", str(out), *extra]
    return subprocess.run(command, capture_output=True, text=True, timeout=180, cwd=REPO)


@pytest.mark.parametrize("flag", [("--report", "none"), ("--no-report",)])
def test_no_report_writes_the_survey_plans_and_3d_view_only(tmp_path: Path, flag: tuple[str, ...]) -> None:
    run = _plan(tmp_path / "out", *flag)
    assert run.returncode == 0, run.stderr
    out = tmp_path / "out"
    assert (out / "survey.json").is_file() and list((out / "plans").glob("flight-*.plan"))
    assert (out / "scene.glb").is_file() and (out / "viewer.html").is_file()
    assert not (out / "report.md").exists() and not list(out.glob("*.png"))
    assert "report:" not in run.stdout
    assert not list(out.glob(".pictures-*"))


def test_fast_report_has_the_check_but_no_pictures_and_no_baseline(tmp_path: Path) -> None:
    run = _plan(tmp_path / "out", "--report", "fast")
    assert run.returncode == 0, run.stderr
    out = tmp_path / "out"
    report = (out / "report.md").read_text()
    assert "Independent 3-D check" in report and "(this plan)" in report
    assert "baseline" not in report and "## Pictures" not in report
    assert not list(out.glob("*.png"))


def test_stage_lines_when_not_a_terminal_and_silence_with_no_progress(tmp_path: Path) -> None:
    shown = _plan(tmp_path / "a")
    assert shown.returncode == 0, shown.stderr
    stages = [line for line in shown.stdout.splitlines() if line.startswith("plan: ")]
    assert [line.split(" done")[0] for line in stages] == [
        "plan: planning",
        "plan: 3-D check",
        "plan: survey and flight plans",
        "plan: 3-D view",
        "plan: pictures (drawn alongside)",
    ]
    assert "\r" not in shown.stdout + shown.stderr  # no progress bar redraws off a terminal
    quiet = _plan(tmp_path / "b", "--no-progress")
    assert quiet.returncode == 0 and not [ln for ln in quiet.stdout.splitlines() if ln.startswith("plan: ")]
