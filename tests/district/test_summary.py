"""The district summary's pieces that need no planning: the survey order and the input key."""

from __future__ import annotations

import dataclasses
import doctest
import json
from pathlib import Path

import district.summary
from district.runner import building_dir, input_key
from district.work import WorkOrder
from missions.site import read_tile
from planning.tile import build_tile


def test_doctests() -> None:
    result = doctest.testmod(district.summary)
    assert result.attempted > 0 and result.failed == 0


def test_nearest_neighbour_order_visits_each_once_from_the_depot() -> None:
    points = {"far": (100.0, 0.0), "near": (10.0, 0.0), "mid": (50.0, 0.0), "back": (-20.0, 0.0)}
    order, length = district.summary.nearest_neighbour_order(points, (0.0, 0.0))
    assert order == ["near", "back", "mid", "far"]
    assert length == 10 + 30 + 70 + 50 + 100


def test_building_dir_keeps_ids_safe_as_folder_names() -> None:
    assert building_dir("way-123") == "way-123"
    assert building_dir("way/123") == "way_123"
    assert building_dir("../x") == ".._x"


def _street(folder: Path, height_c: float) -> Path:
    lon, lat, d = 8.5456, 47.3977, 1e-4

    def box(x: float) -> list:
        ring = [
            [lon + x, lat],
            [lon + x + d, lat],
            [lon + x + d, lat + d],
            [lon + x, lat + d],
            [lon + x, lat],
        ]
        return [ring]

    feats = [
        {
            "type": "Feature",
            "properties": {"building_id": b, "height": h},
            "geometry": {"type": "Polygon", "coordinates": box(x)},
        }
        for b, x, h in (("A", 0.0, 9.0), ("B", 3 * d, 9.0), ("C", 50 * d, height_c))
    ]
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "b.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    (folder / "site.yaml").write_text("origin: {lat: 47.3977, lon: 8.5456}\nbuilding: b.geojson\n")
    return folder / "site.yaml"


def test_input_key_changes_with_the_neighbourhood_only(tmp_path: Path) -> None:
    """C is 370 m from A and B: changing its height re-plans C, not them; a setting re-plans all."""
    keys = []
    for name, height in (("one", 9.0), ("two", 12.0)):
        geo = read_tile(_street(tmp_path / name, height))
        assert geo is not None
        tile = build_tile(geo)
        order = WorkOrder(plan=geo.site.plan)
        keys.append({b: input_key(tile, b, order) for b in geo.target_ids})
    assert keys[0]["A"] == keys[1]["A"] and keys[0]["B"] == keys[1]["B"]
    assert keys[0]["C"] != keys[1]["C"]
    changed = WorkOrder(plan=dataclasses.replace(order).plan.model_copy(update={"k": 4}))
    assert input_key(tile, "A", changed) != keys[1]["A"]
