"""viewer.html in a real headless Chromium (Debian's ``chromium``, installed by ``make test``).

The page is opened from a file with the network cut off: it must show the survey from what it
carries inside. Checks: no console error, a screenshot that is not blank and shows the building
(hiding the building changes the pixels where it stands), one frustum per photo in the page's
three.js scene, and a click on a photo that tells its number, position, heading, pitch and mission.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from missions.io import load_survey

BACKGROUND = (0xF4, 0xF5, 0xF7)
VIEWPORT = {"width": 1000, "height": 700}


def _open(browser: object, page_file: Path) -> tuple[object, list[str]]:
    context = browser.new_context(viewport=VIEWPORT, offline=True)  # type: ignore[attr-defined]
    page = context.new_page()
    problems: list[str] = []
    page.on(
        "console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None
    )
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("request", lambda r: None if r.url.startswith(("file:", "data:")) else problems.append(r.url))
    page.goto(page_file.resolve().as_uri())
    page.wait_for_function("window.archcapture && (window.archcapture.ready || window.archcapture.error)")
    return page, problems


def _pixels(page: object) -> np.ndarray:
    shot = page.screenshot()  # type: ignore[attr-defined]
    return np.asarray(Image.open(io.BytesIO(shot)).convert("RGB")).astype(int)


def test_page_loads_without_errors_and_shows_the_building(
    browser: object, planned: Path, tmp_path: Path
) -> None:
    page, problems = _open(browser, planned / "viewer.html")
    assert page.evaluate("window.archcapture.error") is None
    assert problems == []
    shown = _pixels(page)
    (tmp_path / "shot.png").write_bytes(page.screenshot())
    colours = len(np.unique(shown.reshape(-1, 3), axis=0))
    not_background = np.any(np.abs(shown - BACKGROUND) > 8, axis=2).mean()
    assert colours > 200 and not_background > 0.05, "the screenshot is blank"
    x, y = page.evaluate("window.archcapture.screenOf('building-01')")
    assert 0 < x < VIEWPORT["width"] and 0 < y < VIEWPORT["height"], "the building is out of the picture"
    page.click("#show-building")  # hide the building: the pixels around it must change
    hidden = _pixels(page)
    r = 40
    window = (slice(int(y) - r, int(y) + r), slice(int(x) - r, int(x) + r))
    changed = np.any(np.abs(shown[window] - hidden[window]) > 8, axis=2).mean()
    assert changed > 0.2, f"hiding the building changed only {changed:.0%} of the pixels where it stands"
    assert problems == []


def test_page_scene_holds_one_frustum_per_photo(browser: object, planned: Path) -> None:
    survey = load_survey(planned / "survey.json")
    page, problems = _open(browser, planned / "viewer.html")
    names = page.evaluate("window.archcapture.scene.getObjectByName('frusta').children.map((o) => o.name)")
    assert len(names) == len(survey.photo_ids)
    assert sorted(names) == sorted(f"photo-{pid}" for pid in survey.photo_ids)
    assert page.evaluate("window.archcapture.frusta") == len(survey.photo_ids)
    assert problems == []


def test_click_on_a_photo_tells_number_position_heading_pitch_mission(browser: object, planned: Path) -> None:
    survey = load_survey(planned / "survey.json")
    photos = {
        f"photo-{it.id}": (n, m.id, it)
        for n, (m, it) in enumerate(((m, it) for m in survey.missions for it in m.photos), start=1)
    }
    page, problems = _open(browser, planned / "viewer.html")
    for layer in ("building", "obstacles", "coverage"):  # a clear line of sight to the photos
        page.click(f"#show-{layer}")
    name = next(iter(photos))
    x, y = page.evaluate(f"window.archcapture.screenOf('{name}')")
    page.mouse.click(x, y)
    picked = page.evaluate("window.archcapture.picked")
    assert picked in photos, f"the click at {x:.0f}, {y:.0f} picked {picked}"
    number, mission, item = photos[picked]
    text = page.inner_text("#info")
    assert f"Photo {number} ({item.id})" in text and f"mission {mission}" in text
    numbers = {k: float(v) for k, v in re.findall(r"\b(heading|pitch|x|y|z) (-?[0-9.]+)", text)}
    assert numbers["heading"] == pytest.approx(item.heading_deg, abs=0.05)
    assert numbers["pitch"] == pytest.approx(item.gimbal_pitch_deg, abs=0.05)
    assert (numbers["x"], numbers["y"], numbers["z"]) == pytest.approx(
        (item.x_m, item.y_m, item.z_m), abs=0.005
    )
    assert problems == []


def test_make_test_installs_chromium() -> None:
    """``make test`` depends on the chromium target (a dry run shows its apt-get step)."""
    import subprocess

    repo = Path(__file__).resolve().parents[2]
    out = subprocess.run(["make", "-n", "-C", str(repo), "test"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert "apt-get install -y -qq chromium" in out.stdout
