"""Reading and writing ``survey.json``: the one file the planner hands to the executor.

Every problem is a ``SurveyFileError`` naming the file (and the field for a validation error):
a missing or unreadable file, invalid JSON (with its line), a ``schema_version`` this version of
archcapture does not read, or a field that breaks the model.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from missions.errors import SurveyFileError
from missions.model import SCHEMA_VERSION, Survey
from missions.site import format_validation_error

__all__ = ["load_survey", "looks_like_survey", "save_survey", "survey_from_data"]


def survey_from_data(data: Any, source: str) -> Survey:
    """Validate parsed JSON as a Survey, with the schema version checked first for a clear message."""
    if not isinstance(data, dict):
        raise SurveyFileError("a survey file must be a JSON object", source=source)
    version = data.get("schema_version")
    if version is None:
        raise SurveyFileError(
            "missing schema_version: not an archcapture survey file", source=source, field="schema_version"
        )
    if version != SCHEMA_VERSION:
        newer = isinstance(version, int) and version > SCHEMA_VERSION
        hint = "written by a newer archcapture; upgrade" if newer else "re-plan the site with this version"
        raise SurveyFileError(
            f"schema version {version!r} is not supported (this archcapture reads {SCHEMA_VERSION}): {hint}",
            source=source,
            field="schema_version",
        )
    try:
        return Survey.model_validate(data)
    except ValidationError as exc:
        field, message = format_validation_error(exc)
        raise SurveyFileError(message, source=source, field=field or None) from exc


def load_survey(path: str | Path) -> Survey:
    """Read and validate ``survey.json``; its ``site_file`` comes back absolute (``Survey.site_path``).

    Absolute in memory, relative on disk: a survey read here and saved elsewhere (``export -o``)
    still names the same site file, and every command works from any directory.
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise SurveyFileError("file not found", source=source) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise SurveyFileError(f"cannot read: {exc}", source=source) from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SurveyFileError(
            f"invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}", source=source
        ) from exc
    survey = survey_from_data(data, source)
    site = survey.site_path(path)
    return survey if site is None else survey.model_copy(update={"site_file": str(site)})


def looks_like_survey(data: Any) -> bool:
    """Whether parsed JSON/YAML is meant as a survey (rather than a site file)."""
    return isinstance(data, dict) and "schema_version" in data and "missions" in data


def save_survey(survey: Survey, path: str | Path, *, relative_to: str | Path | None = None) -> Path:
    """Write ``survey`` as indented JSON, atomically (a reader never sees half a file).

    ``site_file`` is written relative to the target's folder, or to ``relative_to`` for a file
    written in a staging folder and moved there later (``Survey.site_path`` without a survey
    file: absolute, or relative to the working directory as ``plan`` was given it).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    site = survey.site_path()
    if site is not None:
        base = Path(relative_to) if relative_to is not None else target.parent
        relative = os.path.relpath(site, Path(os.path.normpath(base.absolute())))
        survey = survey.model_copy(update={"site_file": Path(relative).as_posix()})
    text = survey.model_dump_json(indent=2) + "\n"
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        Path(tmp).replace(target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target
