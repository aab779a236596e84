"""The page's first view and its marks, in a real headless Chromium: framing, unseen and unseeable wall.

The site is made for it: a 28 x 18 m block, 9 m tall, with an 8 x 8 m courtyard open to the sky,
and a 5 m garden wall 1.5 m in front of its south face (the face the first view looks at). No
camera keeps 2 m clearance plus 1 m GNSS error between the two below the garden wall's top: the
independent 3-D check finds that wall unobservable, and the page must paint it purple. A GA
plan held to 4 photos per mission leaves much of the observable wall without a single photo:
the page must paint those patches red. Pixels are classed by hue from the screenshot itself;
each class must vanish when the coverage layer is switched off.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_browser import VIEWPORT, _open, _pixels
from viewer_fixtures import REPO

from missions.io import load_survey
from missions.split import split_survey

# one pytest-xdist worker for the module (make test): the plan its tests read is one module fixture
pytestmark = pytest.mark.xdist_group("test_marks")

LAT0, LON0 = 47.397743, 8.545594
OUTER = [(-14, -9), (14, -9), (14, 9), (-14, 9), (-14, -9)]
COURT = [(-10, -5), (-10, 3), (-2, 3), (-2, -5), (-10, -5)]  # clockwise: a hole
HEIGHT_M = 9.0
# a 5 m garden wall 1.5 m in front of the south face, from 10 m west to 10 m east of the middle
GARDEN = [(-10, -10.5), (10, -10.5), (10, -11.0), (-10, -11.0), (-10, -10.5)]
GARDEN_TOP_M = 5.0


def _lonlat(east: float, north: float) -> list[float]:
    return [LON0 + east / (111320 * math.cos(math.radians(LAT0))), LAT0 + north / 110540]


@pytest.fixture(scope="module")
def marked(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``archcapture plan`` of the courtyard block behind its garden wall, short of photos on purpose."""
    folder = tmp_path_factory.mktemp("marks")
    ring = lambda pts: [_lonlat(e, n) for e, n in pts]  # noqa: E731
    building = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {"name": "courtyard block", "height": HEIGHT_M},
                "geometry": {"type": "Polygon", "coordinates": [ring(OUTER), ring(COURT)]},
            }
        ],
    }
    (folder / "building.geojson").write_text(json.dumps(building), encoding="utf-8")
    garden = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {"name": "garden wall", "height": GARDEN_TOP_M},
                "geometry": {"type": "Polygon", "coordinates": [ring(GARDEN)]},
            }
        ],
    }
    (folder / "obstacles.geojson").write_text(json.dumps(garden), encoding="utf-8")
    lon, lat = _lonlat(0, -25)
    (folder / "site.yaml").write_text(
        f"name: courtyard-block\norigin: {{lat: {LAT0}, lon: {LON0}, alt: 488.0}}\n"
        f"building: building.geojson\nobstacles: obstacles.geojson\ntakeoff: {{lat: {lat}, lon: {lon}}}\n"
        "camera: {preset: dji-phantom-4-pro}\n"
        "drone: {max_mission_items: 99, flight_time_s: 1200, battery_reserve: 0.2}\n"
        "plan: {k: 3, distance_m: 8, min_clearance_m: 2, gps_error_m: 1}\n",
        encoding="utf-8",
    )
    out = folder / "out"
    done = subprocess.run(
        [sys.executable, "-m", "archcapture", "plan", str(folder / "site.yaml"), "-o", str(out),
         "--no-progress", "--report", "fast", "--solver", "ga", "--seed", "1", "--photos-per-mission", "4"],
        capture_output=True, text=True, timeout=400, cwd=REPO,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return out


def _reds(px: np.ndarray) -> np.ndarray:
    r, g, b = px[..., 0], px[..., 1], px[..., 2]
    return (r > 120) & (r > 2.2 * g) & (r > 2.2 * b)


def _purples(px: np.ndarray) -> np.ndarray:
    r, g, b = px[..., 0], px[..., 1], px[..., 2]
    return (b > 90) & (b > 1.6 * g) & (r > 1.4 * g) & (r < 1.25 * b) & (r > 0.5 * b)


def test_the_first_view_frames_the_building_and_the_flight_paths(browser: object, marked: Path) -> None:
    page, problems = _open(browser, marked / "viewer.html")
    assert page.evaluate("window.archcapture.error") is None and problems == []
    (marked / "first-view.png").write_bytes(page.screenshot())
    w, h = VIEWPORT["width"], VIEWPORT["height"]
    # every corner of the building and every flight path point drawn inside the picture
    corners = [(e, n, z) for e, n in OUTER for z in (0.0, HEIGHT_M)]
    for e, n, z in corners:
        x, y = page.evaluate(f"window.archcapture.screenOfLocal({e}, {n}, {z})")
        assert 0 < x < w and 0 < y < h, f"building corner {e, n, z} drawn at {x:.0f}, {y:.0f}"
    survey = load_survey(marked / "survey.json")
    # every point of every flight (take-off, transits, photos, landing) and every level's safe path
    points = [(it.x_m, it.y_m, it.z_m, it.kind.value) for f in split_survey(survey) for it in f.items]
    points += [(x, y, m.altitude_m, f"path {m.id}") for m in survey.missions for x, y in m.safe_path]
    drawn = page.evaluate(
        "(pts) => pts.map(([e, n, z]) => window.archcapture.screenOfLocal(e, n, z))", [p[:3] for p in points]
    )
    off = [(p, xy) for p, xy in zip(points, drawn, strict=True) if not (0 <= xy[0] <= w and 0 <= xy[1] <= h)]
    assert not off, f"{len(off)} of {len(points)} flight points off the picture, e.g. {off[0]}"
    # the building's own pixels (what hiding it changes): whole, and a sensible share of the picture
    shown = _pixels(page)
    page.click("#show-building")
    page.click("#show-coverage")
    bare = _pixels(page)
    mine = np.any(np.abs(shown - bare) > 10, axis=2)
    rows, cols = np.flatnonzero(mine.any(axis=1)), np.flatnonzero(mine.any(axis=0))
    assert rows.min() > 0 and cols.min() > 0 and rows.max() < h - 1 and cols.max() < w - 1, "cut at an edge"
    share = mine.mean()
    span = max((cols.max() - cols.min()) / w, (rows.max() - rows.min()) / h)
    assert 0.04 < share < 0.7 and span > 0.25, f"the building fills {share:.1%}, spans {span:.0%}"


def test_walls_no_photo_sees_are_red_and_walls_no_safe_place_sees_are_purple(
    browser: object, marked: Path
) -> None:
    scene = marked / "scene.glb"
    import trimesh

    meta = trimesh.load(scene, force="scene").metadata["archcapture"]
    assert meta["nodes"]["coverage-unobservable"]["patches"] > 10
    page, problems = _open(browser, marked / "viewer.html")
    for layer in ("flights", "frusta", "levels", "obstacles"):  # the marks unhidden by paths, cameras, wall
        page.click(f"#show-{layer}")
    shown = _pixels(page)
    (marked / "marks.png").write_bytes(page.screenshot())
    page.click("#show-coverage")
    bare = _pixels(page)
    red, purple = _reds(shown) & ~_reds(bare), _purples(shown) & ~_purples(bare)
    assert red.sum() > 300, f"{red.sum()} red pixels: the wall no photo sees is not marked"
    assert purple.sum() > 500, f"{purple.sum()} purple pixels: the wall no safe place sees is not marked"
    # the purple lies on the south face behind the garden wall, below its top
    ys, xs = np.nonzero(purple)
    band = [(e, -9.0, z) for e in (-10.0, 10.0) for z in (0.0, GARDEN_TOP_M)]
    drawn = np.array([page.evaluate(f"window.archcapture.screenOfLocal({e}, {n}, {z})") for e, n, z in band])
    (x0, y0), (x1, y1) = drawn.min(axis=0) - 12, drawn.max(axis=0) + 12
    inside = (xs >= x0) & (xs <= x1) & (ys >= y0) & (ys <= y1)
    assert inside.mean() > 0.8, f"only {inside.mean():.0%} of the purple lies behind the garden wall"
    legend = page.inner_text("#legend")
    assert "no safe place sees it" in legend
    assert problems == []


def test_the_legend_names_the_unobservable_colour(marked: Path) -> None:
    import trimesh

    meta = trimesh.load(marked / "scene.glb", force="scene").metadata["archcapture"]
    colour = meta["unobservable_colour"]
    rgb = tuple(int(colour[i : i + 2], 16) for i in (1, 3, 5))
    assert _purples(np.array([[rgb]])).all() and not _reds(np.array([[rgb]])).any()
