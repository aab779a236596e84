"""Read a run's geotags from its journal (``RUN_DIR/journal.sqlite``), read-only, without the executor.

The journal is the executor's file (schema in ``executor/journal.py``: table ``geotags`` with
``photo_id``, ``image_number``, ``flight`` and ``record``, the geotag as JSON). This reader
opens it read-only (``mode=ro``), so a hand-over can never change a run, and validates each
record with the contract's model of it: the dataset package depends on the
file and on the record's contract model (``missions.geotag.Geotag``), not on the executor's code.

A record's ``file_name`` is the camera's own name when the camera reported one
(``CAMERA_IMAGE_CAPTURED.file_url``, as a MAVLink camera does); otherwise the executor made one
up as ``IMG_<image_number:04d>.JPG``, and :attr:`Geotag.camera_named` is False.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

from pydantic import ValidationError

from missions.errors import SurveyFileError
from missions.geotag import Geotag
from missions.io import survey_from_data
from missions.model import Survey

__all__ = ["JOURNAL_NAME", "read_geotags", "read_run_survey"]

JOURNAL_NAME = "journal.sqlite"


def _connect(run_dir: Path) -> sqlite3.Connection:
    path = run_dir / JOURNAL_NAME
    if not run_dir.is_dir():
        raise SurveyFileError("not a directory", source=str(run_dir))
    if not path.is_file():
        raise SurveyFileError(f"no {JOURNAL_NAME} here (not a run directory)", source=str(run_dir))
    try:
        return sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=10.0)
    except sqlite3.Error as exc:
        raise SurveyFileError(f"unreadable journal: {exc}", source=str(path)) from exc


def read_geotags(run_dir: Path) -> list[Geotag]:
    """Every geotag of the run, in capture order; SurveyFileError when there is none or the file is bad."""
    path = run_dir / JOURNAL_NAME
    db = _connect(run_dir)
    try:
        rows = db.execute("SELECT record FROM geotags ORDER BY image_number").fetchall()
    except sqlite3.Error as exc:
        raise SurveyFileError(f"unreadable journal: {exc}", source=str(path)) from exc
    finally:
        db.close()
    tags = []
    for (record,) in rows:
        try:
            tags.append(Geotag.model_validate_json(record))
        except ValidationError as exc:
            raise SurveyFileError(
                f"a geotag record is malformed: {exc.errors()[0]['msg']}", source=str(path)
            ) from exc
    if not tags:
        raise SurveyFileError("the run has no geotags (no photo was confirmed)", source=str(path))
    return tags


def read_run_survey(run_dir: Path) -> Survey:
    """The survey the run flew, as the executor stored it in the journal."""
    path = run_dir / JOURNAL_NAME
    db = _connect(run_dir)
    try:
        row = db.execute("SELECT value FROM meta WHERE key = 'survey_json'").fetchone()
    except sqlite3.Error as exc:
        raise SurveyFileError(f"unreadable journal: {exc}", source=str(path)) from exc
    finally:
        db.close()
    if row is None:
        raise SurveyFileError("the journal holds no survey", source=str(path))
    try:
        data = json.loads(row[0])
    except json.JSONDecodeError as exc:
        raise SurveyFileError(f"the stored survey is not JSON: {exc}", source=str(path)) from exc
    return survey_from_data(data, source=str(path))
