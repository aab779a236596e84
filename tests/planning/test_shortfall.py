"""The report's account of the unseen wall (``planning.shortfall``): counted once, adding up."""

from __future__ import annotations

import dataclasses

import pytest
from scenes import neighbour_scene

from planning import plan_details
from planning.evaluate import evaluate_survey
from planning.patches import Patches
from planning.pipeline import PlanDetails
from planning.scene import Scene
from planning.shortfall import REASONS, shortfall


@pytest.fixture(scope="module")
def planned() -> tuple[Scene, PlanDetails]:
    scene = neighbour_scene()
    return scene, plan_details(scene)


def test_wall_two_layers_answer_for_is_counted_once_with_the_views_of_both(planned) -> None:
    scene, details = planned
    plan = scene.plan
    alone = shortfall(details.walls, plan.k, plan.range_m, plan.max_incidence_deg)
    name, wp = next(iter(details.walls.items()))
    # a second layer answering for the same rows with the same photos (as a climb layer does)
    same = Patches(wp.patches.centres.copy(), wp.patches.normals.copy(), wp.patches.widths.copy())
    twin = dataclasses.replace(wp, patches=same)
    both = shortfall({**details.walls, f"{name}-twin": twin}, plan.k, plan.range_m, plan.max_incidence_deg)
    assert both.total_m2 == pytest.approx(alone.total_m2)
    assert sum(both.area_m2.values()) <= sum(alone.area_m2.values()) + 1e-9
    # this scene's layers answer for rows that do not overlap: the total is their plain sum
    layers = {
        id(w.patches): float(w.patches.widths.sum()) * (w.layer.resp_hi_m - w.layer.resp_lo_m)
        for w in details.walls.values()
    }
    assert alone.total_m2 == pytest.approx(sum(layers.values()), rel=0.02)


def test_with_the_3d_check_the_account_adds_up_to_the_checks_short_wall(planned) -> None:
    scene, details = planned
    plan = scene.plan
    check = evaluate_survey(details.survey, scene)
    account = shortfall(details.walls, plan.k, plan.range_m, plan.max_incidence_deg, check)
    short = check.views < plan.k
    assert account.total_m2 == pytest.approx(check.wall_area_m2)
    assert sum(account.area_m2.values()) == pytest.approx(float(check.areas[short].sum()))
    assert set(account.area_m2) == set(REASONS)
    lines = account.lines(plan.k)
    assert lines[0].startswith("Observable wall")
    assert f"{100.0 * (1.0 - check.fraction(plan.k)):.1f} %" in lines[0]
