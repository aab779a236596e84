"""The matcher and the small formats on hand-made input (fast; the real run is in test_dataset.py)."""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import numpy as np
import pytest

from dataset.card import CardImage
from dataset.matching import match_images, solve_clock_offset
from missions.geotag import Geotag

T0 = 1_800_000_000.0


@pytest.mark.parametrize(
    "name", ["dataset.card", "dataset.matching", "dataset.odm", "dataset.tags", "dataset.colmap"]
)
def test_doctests(name: str) -> None:
    result = doctest.testmod(importlib.import_module(name))
    assert result.attempted > 0 and result.failed == 0


def _tag(n: int, t: float, flight: int = 1, name: str | None = None) -> Geotag:
    return Geotag(
        photo_id=f"p{n}",
        image_number=n,
        file_name=name or f"IMG_{n:04d}.JPG",  # the executor's placeholder: no camera name
        flight=flight,
        utc=np.datetime_as_string(np.datetime64(int(t * 1000), "ms"), unit="ms") + "Z",
        latitude_deg=47.0,
        longitude_deg=8.0,
        altitude_amsl_m=500.0,
        relative_altitude_m=10.0,
        camera_yaw_deg=0.0,
        camera_pitch_deg=0.0,
        camera_roll_deg=0.0,
    )


def test_evenly_spaced_photos_are_not_shifted_by_one() -> None:
    """Photos every 3 s: an offset one photo off pairs almost as many; the residuals tell them apart."""
    times = T0 + 3.0 * np.arange(12) + np.random.default_rng(1).uniform(-0.2, 0.2, 12)
    tags = [_tag(i + 1, t) for i, t in enumerate(times)]
    images = [CardImage(Path(f"D{i}.JPG"), f"D{i}.JPG", t - 25.0) for i, t in enumerate(times)]
    images.append(CardImage(Path("early.JPG"), "early.JPG", times[0] - 3.0 - 25.0))  # a test shot before
    result = match_images(tags, images)
    assert [(m.tag.photo_id, m.image.name) for m in result.matches] == [
        (f"p{i + 1}", f"D{i}.JPG") for i in range(12)
    ]
    assert [img.name for img in result.extra] == ["early.JPG"]
    assert result.flights[0].offset_s == pytest.approx(25.0, abs=1e-3)  # geotag times are to the millisecond


def test_named_geotags_never_fall_back_to_time() -> None:
    tags = [_tag(1, T0, name="C1.jpg"), _tag(2, T0 + 3, name="C2.jpg")]
    images = [CardImage(Path("C1.jpg"), "C1.jpg", None), CardImage(Path("other.jpg"), "other.jpg", T0 + 3)]
    result = match_images(tags, images)
    assert [m.method for m in result.matches] == ["file_url"]
    assert [t.photo_id for t in result.missing] == ["p2"]
    assert [img.name for img in result.extra] == ["other.jpg"]


def test_one_image_never_serves_two_geotags() -> None:
    tags = [_tag(1, T0), _tag(2, T0 + 0.6), _tag(3, T0 + 5), _tag(4, T0 + 9)]
    images = [CardImage(Path(f"{k}.jpg"), f"{k}.jpg", t) for k, t in enumerate([T0 + 0.3, T0 + 5, T0 + 9])]
    result = match_images(tags, images)
    names = [m.image.name for m in result.matches]
    assert len(names) == len(set(names)) == 3 and len(result.missing) == 1


def test_offset_with_strays_on_both_sides() -> None:
    tags = np.array([100.0, 103.0, 107.0, 110.0])
    images = np.array([50.0, 91.0, 94.0, 95.5, 98.0, 101.0, 140.0])
    offset, pairs = solve_clock_offset(tags, images, 1.0)
    assert offset == pytest.approx(9.0) and pairs == [(0, 1), (1, 2), (2, 4), (3, 5)]
