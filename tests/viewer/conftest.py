"""Viewer test fixtures (defined in viewer_fixtures.py so test modules can import helpers)."""

from viewer_fixtures import browser, planned

__all__ = ["browser", "planned"]
