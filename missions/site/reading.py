"""Reading YAML/JSON files and turning pydantic's errors into one ``file: field: message`` line."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from missions.errors import SiteError

__all__ = ["format_validation_error", "read_structured"]


def _loc_text(loc: tuple[int | str, ...]) -> str:
    text = ""
    for part in loc:
        if isinstance(part, int):
            text += f"[{part}]"
        elif part in ("root",) and not text:
            continue
        elif part in ("Point", "LineString", "Polygon", "MultiPolygon", "Feature", "FeatureCollection"):
            continue  # discriminator tags pydantic puts into the path
        else:
            text += ("." if text else "") + str(part)
    return text


def format_validation_error(exc: ValidationError) -> tuple[str, str]:
    """(field path, message) of the first error, with a count of the others: one line for the CLI."""
    errors = exc.errors(include_url=False)
    first = errors[0]
    field = _loc_text(tuple(first["loc"]))
    message = str(first["msg"]).removeprefix("Value error, ")
    if first["type"] == "extra_forbidden":
        message = "unknown field"
    elif first["type"] == "union_tag_invalid":
        message = (
            f"type {first.get('input', {}).get('type')!r} is not supported here"
            if isinstance(first.get("input"), dict)
            else message
        )
    if len(errors) > 1:
        message += f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})"
    return field, message


def read_structured(path: Path, *, error: type[SiteError] = SiteError) -> Any:
    """Parse a YAML or JSON file, mapping I/O and syntax errors (with line numbers) to ``error``."""
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise error("file not found", source=source) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"cannot read: {exc}", source=source) from exc
    if not text.strip():
        raise error("file is empty", source=source)
    if path.suffix.lower() in (".json", ".geojson"):
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise error(
                f"invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}", source=source
            ) from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1} column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise error(f"invalid YAML{where}: {problem}", source=source) from exc
