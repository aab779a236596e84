"""The docstring examples of the foundation modules run and hold."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["missions.site.cameras", "missions.model", "missions.split", "missions.safety", "missions.mavlink_items", "missions.geodesy"]


@pytest.mark.parametrize("name", MODULES)
def test_doctests(name: str) -> None:
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
