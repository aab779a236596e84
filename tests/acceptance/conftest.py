"""The ``unseen`` acceptance run is opt-in: its tests are deselected unless ``-m`` names the marker."""

from __future__ import annotations

import pytest


def _wanted(config: pytest.Config) -> bool:
    return "unseen" in (config.getoption("markexpr") or "")


def pytest_report_collectionfinish(config: pytest.Config, items: list[pytest.Item]) -> str | None:
    """Print the seeds drawn for this run (after collection: this conftest is not an initial one)."""
    if not _wanted(config):
        return None
    import test_random_sites

    seeds = ",".join(map(str, test_random_sites.SEEDS))
    return f"unseen seeds: {seeds} (replay: {test_random_sites.SEEDS_ENV}={seeds})"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if _wanted(config):
        return
    drop = [item for item in items if item.get_closest_marker("unseen")]
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = [item for item in items if not item.get_closest_marker("unseen")]
