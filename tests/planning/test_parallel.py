"""Layers planned in forked workers: the same survey as in turn, errors kept whole, order kept."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from missions.errors import SiteError
from planning.parallel import fork_map
from planning.pipeline import plan_details
from planning.scene import load_scene


EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "sites"


def _pid_and_square(x: int) -> tuple[int, int]:
    return os.getpid(), x * x


def _refuse(x: int) -> int:
    if x == 3:
        raise SiteError("no such level", source="site.yaml", field=f"levels[{x}]")
    return x


def test_fork_map_keeps_the_order_and_really_uses_other_processes() -> None:
    got = fork_map(_pid_and_square, list(range(8)), workers=2)
    assert [sq for _, sq in got] == [x * x for x in range(8)]
    assert {pid for pid, _ in got} - {os.getpid()}, "every item ran in this process: nothing was forked"


def test_one_worker_runs_everything_here() -> None:
    got = fork_map(_pid_and_square, list(range(4)), workers=1)
    assert {pid for pid, _ in got} == {os.getpid()}


def test_an_error_in_a_worker_reaches_the_caller_with_its_file_and_field() -> None:
    with pytest.raises(SiteError) as caught:
        fork_map(_refuse, list(range(6)), workers=2)
    assert caught.value.source == "site.yaml"
    assert caught.value.field == "levels[3]"
    assert str(caught.value) == "site.yaml: levels[3]: no such level"


def _poses(details: object) -> list[tuple[str, str, float, float, float, float]]:
    survey = details.survey  # type: ignore[attr-defined]
    return [
        (m.id, it.id, round(it.x_m, 6), round(it.y_m, 6), round(it.z_m, 6), round(it.heading_deg, 6))
        for m in survey.missions
        for it in m.items
    ]


def test_layers_planned_side_by_side_give_the_survey_planned_in_turn() -> None:
    """The set-back building has several bands and layers and (planned for reconstruction) a bridge
    layer, so the results must come back to the right layer for the surveys to agree."""
    scene = load_scene(str(EXAMPLES / "synthetic-setback" / "site.yaml"))
    serial = plan_details(scene, workers=1)
    forked = plan_details(scene, workers=2)
    assert len({m.altitude_m for m in serial.survey.missions}) >= 3
    assert _poses(forked) == _poses(serial)
    assert forked.survey.notes == serial.survey.notes
    assert sorted(forked.walls) == sorted(serial.walls)
