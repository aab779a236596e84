"""Fixtures of the ``px4`` tests: the PX4 build (or a skip saying why not), a planned box survey."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from px4_runs import REPO, PlannedSurvey
from px4_sitl import API_PORT, INSTANCE, find_build, port_in_use


@pytest.fixture(scope="session")
def px4_build() -> Path:
    build, reason = find_build()
    if build is None:
        pytest.skip(reason)
    if port_in_use(API_PORT):
        pytest.skip(f"UDP 127.0.0.1:{API_PORT} (PX4 instance {INSTANCE}'s API link) is held by another process")
    return build


@pytest.fixture(scope="session")
def box_survey(tmp_path_factory: pytest.TempPathFactory) -> PlannedSurvey:
    """examples/sites/synthetic-box planned by the CLI, as a user does, as the coverage plan (40
    photos, 2 flights; ``--coverage``): the flights these tests were measured with (docs/px4.md).
    The default plan for reconstruction (75 photos) takes PX4's real time nearly twice over."""
    out = tmp_path_factory.mktemp("box-plan")
    site = REPO / "examples" / "sites" / "synthetic-box" / "site.yaml"
    done = subprocess.run(
        [sys.executable, "-m", "archcapture", "plan", str(site), "-o", str(out), "--coverage"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    data = json.loads((out / "survey.json").read_text(encoding="utf-8"))
    photos = {
        item["id"]: item for mission in data["missions"] for item in mission["items"] if item["kind"] == "photo"
    }
    return PlannedSurvey(out / "survey.json", data, photos)
