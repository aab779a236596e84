"""A whole district: every target building of a many-building site planned as its own survey, on Ray.

The tile's site model is built once (``planning.tile``) and shared through Ray's object store;
each building's task cuts its neighbourhood from it and runs the same code as ``archcapture
plan`` of that building alone (``planning.cli.plan_scene``). ``district.runner`` schedules the
tasks (a bounded window, results written as they come, failures isolated, resume),
``district.summary`` writes ``district.json``, ``district.md``, the combined KML and GeoJSON and
the overview picture. This package imports ``planning`` and ``missions``, never ``executor`` or
``simulator``; Ray is imported only when a district is planned.
"""

from __future__ import annotations

__all__: list[str] = []
