"""The report's pictures: the roof figure shows the building outline and every roof polygon."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import shapely
from PIL import Image

from planning.plotting import RoofPolygon, _roofs


def test_roof_figure_draws_outline_and_every_roof_polygon() -> None:
    podium, tower = shapely.box(0, 0, 30, 20), shapely.box(5, 5, 15, 15)
    roofs = [RoofPolygon(podium.difference(tower), 8.0), RoofPolygon(tower, 26.0)]
    fig, ax = plt.subplots()
    _roofs(ax, shapely.union_all([podium, tower]), roofs)
    def corners(xy: object) -> frozenset[tuple[float, float]]:  # a ring, whatever its start and direction
        return frozenset(map(tuple, shapely.get_coordinates(shapely.LinearRing(xy)).round(3).tolist()))

    outlined = {corners(line.get_xydata()) for line in ax.lines}
    for roof in roofs:
        for ring in (roof.polygon.exterior, *roof.polygon.interiors):
            assert corners(ring) in outlined
    assert corners(podium.exterior) in outlined  # the outline
    shades = {tuple(p.get_facecolor()) for p in ax.patches}
    assert len(shades) >= 3, "the outline and each roof height get their own shade"
    plt.close(fig)


def test_roof_picture_of_a_planned_survey_shows_the_roof(tmp_path: Path) -> None:
    from planning.pipeline import plan_details
    from planning.report import write_report
    from planning.scene import load_scene

    site = Path(__file__).resolve().parents[2] / "examples" / "sites" / "synthetic-setback" / "site.yaml"
    scene = load_scene(site)
    details = plan_details(scene)
    write_report(details.survey, scene, tmp_path, details, evaluate=False)
    picture = tmp_path / "plan-roof.png"
    rgb = np.asarray(Image.open(picture).convert("RGB")).astype(int)
    # the roof figure is drawn: the building's grey roof fill covers a good part of the axes
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    grey = (abs(r - g) < 6) & (abs(g - b) < 6) & (r > 60) & (r < 235)
    assert grey.mean() > 0.05
    assert not list(tmp_path.glob(".pictures-*")), "the staging folder is removed"


def test_a_refused_plan_leaves_no_picture_behind(tmp_path: Path) -> None:
    """When the caller's step fails while the pictures are drawn (say the safety check refuses the
    survey), the drawing stops, nothing is written and no staging folder is left."""
    import pytest

    from planning.pipeline import plan_details
    from planning.report import write_report
    from planning.scene import load_scene

    site = Path(__file__).resolve().parents[2] / "examples" / "sites" / "synthetic-box" / "site.yaml"
    scene = load_scene(site)
    details = plan_details(scene)

    def refuse(*_: object) -> None:
        raise RuntimeError("refused")

    with pytest.raises(RuntimeError, match="refused"):
        write_report(details.survey, scene, tmp_path, details, meanwhile=refuse)
    assert list(tmp_path.iterdir()) == []
