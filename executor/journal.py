"""The run journal: an SQLite database (WAL mode) in the run directory, committed as things happen.

Why SQLite: a ``kill -9`` at any moment must lose nothing that was committed, and a restarted
executor (``--resume``) must know exactly which photo poses already have a geotag. Every write
is its own transaction (``isolation_level=None`` plus explicit ``BEGIN IMMEDIATE`` where several
rows go together), so the file is always consistent. A geotag row is keyed by the survey photo
id: a second capture of the same pose (PX4 re-triggers the current photo on resume) is refused
by the primary key and logged as an event, so no photo is ever recorded twice.

>>> import tempfile, pathlib
>>> run = pathlib.Path(tempfile.mkdtemp())
>>> with Journal.create(run, survey_json='{"name": "x"}', survey_name="x") as j:
...     j.record_event("test", {"n": 1})
...     sorted(j.done_ids())
[]
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import Any

from missions.errors import SurveyFileError
from missions.geotag import Geotag

__all__ = ["JOURNAL_NAME", "Journal"]

JOURNAL_NAME = "journal.sqlite"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS flights (
    number INTEGER PRIMARY KEY,
    started_utc REAL NOT NULL,
    ended_utc REAL,
    outcome TEXT,
    photo_ids TEXT NOT NULL,
    raw_items TEXT NOT NULL,
    flight_json TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS geotags (
    photo_id TEXT PRIMARY KEY,
    image_number INTEGER NOT NULL UNIQUE,
    flight INTEGER NOT NULL,
    record TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS misses (
    photo_id TEXT NOT NULL,
    flight INTEGER NOT NULL,
    utc REAL NOT NULL,
    reason TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS events (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    utc REAL NOT NULL,
    kind TEXT NOT NULL,
    detail TEXT NOT NULL
);
"""


class Journal:
    """One run's durable state; open with :meth:`create` or :meth:`open`."""

    def __init__(self, path: Path, connection: sqlite3.Connection) -> None:
        self.path = path
        self._db = connection

    # -- opening ---------------------------------------------------------------------------
    @classmethod
    def create(cls, run_dir: Path, *, survey_json: str, survey_name: str) -> Journal:
        """A new journal in ``run_dir`` (refused if one exists: use :meth:`open` to resume)."""
        run_dir.mkdir(parents=True, exist_ok=True)
        path = run_dir / JOURNAL_NAME
        if path.exists():
            raise SurveyFileError("a journal already exists here; resume with --resume", source=str(run_dir))
        journal = cls(path, cls._connect(path))
        journal._set_meta("survey_json", survey_json)
        journal._set_meta("survey_name", survey_name)
        journal._set_meta("created_utc", repr(time.time()))
        return journal

    @classmethod
    def open(cls, run_dir: Path) -> Journal:
        """The journal of an existing run (for ``--resume``)."""
        path = run_dir / JOURNAL_NAME
        if not path.is_file():
            raise SurveyFileError("no journal here (not a run directory)", source=str(run_dir))
        try:
            journal = cls(path, cls._connect(path))
            journal.meta("survey_json")
        except (sqlite3.DatabaseError, KeyError) as exc:
            raise SurveyFileError(f"unreadable journal: {exc}", source=str(path)) from exc
        return journal

    @staticmethod
    def _connect(path: Path) -> sqlite3.Connection:
        db = sqlite3.connect(path, isolation_level=None, timeout=10.0, check_same_thread=False)
        db.execute("PRAGMA journal_mode=WAL")
        db.execute("PRAGMA synchronous=FULL")
        db.executescript(_SCHEMA)
        return db

    def close(self) -> None:
        """Close the database (everything is already committed)."""
        self._db.close()

    def __enter__(self) -> Journal:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        self._db.execute("BEGIN IMMEDIATE")
        try:
            yield self._db
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    # -- meta --------------------------------------------------------------------------------
    def _set_meta(self, key: str, value: str) -> None:
        self._db.execute("INSERT OR REPLACE INTO meta(key, value) VALUES (?, ?)", (key, value))

    def meta(self, key: str) -> str:
        """A stored run property (KeyError when absent)."""
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        if row is None:
            raise KeyError(key)
        return str(row[0])

    def set_meta(self, key: str, value: str) -> None:
        """Store a run property (for example the state the runner is in)."""
        self._set_meta(key, value)

    # -- flights -----------------------------------------------------------------------------
    def start_flight(self, photo_ids: list[str], raw_items: list[dict[str, Any]], flight_json: str) -> int:
        """Record a flight about to be uploaded (its raw items map captures to photos on resume)."""
        with self._transaction() as db:
            row = db.execute("SELECT COALESCE(MAX(number), 0) FROM flights").fetchone()
            number = int(row[0]) + 1
            db.execute(
                "INSERT INTO flights(number, started_utc, photo_ids, raw_items, flight_json)"
                " VALUES (?, ?, ?, ?, ?)",
                (number, time.time(), json.dumps(photo_ids), json.dumps([raw_items]), flight_json),
            )
        return number

    def end_flight(self, number: int, outcome: str) -> None:
        """Mark a flight finished (landed and disarmed) with how it ended."""
        self._db.execute(
            "UPDATE flights SET ended_utc = ?, outcome = ? WHERE number = ?", (time.time(), outcome, number)
        )

    def open_flight(self) -> tuple[int, list[list[dict[str, Any]]], str] | None:
        """The last flight not ended: number, every item list uploaded for it (oldest first), flight JSON.

        After a kill the executor downloads the vehicle's mission and looks for it among these,
        so it knows which photo each item serves whichever upload was last.
        """
        row = self._db.execute(
            "SELECT number, raw_items, flight_json FROM flights WHERE ended_utc IS NULL"
            " ORDER BY number DESC LIMIT 1"
        ).fetchone()
        return None if row is None else (int(row[0]), json.loads(row[1]), str(row[2]))

    def add_upload(self, number: int, raw_items: list[dict[str, Any]]) -> None:
        """Record another item list about to go up for a flight (a remainder or the safe way home)."""
        with self._transaction() as db:
            row = db.execute("SELECT raw_items FROM flights WHERE number = ?", (number,)).fetchone()
            uploads = json.loads(row[0]) if row else []
            uploads.append(raw_items)
            db.execute("UPDATE flights SET raw_items = ? WHERE number = ?", (json.dumps(uploads), number))

    def flight_count(self) -> int:
        """How many flights were started in this run."""
        return int(self._db.execute("SELECT COUNT(*) FROM flights").fetchone()[0])

    def flight_outcomes(self) -> list[tuple[int, str | None]]:
        """(number, outcome) of every flight, in order."""
        return [
            (int(n), o) for n, o in self._db.execute("SELECT number, outcome FROM flights ORDER BY number")
        ]

    # -- geotags -----------------------------------------------------------------------------
    def record_geotag(self, tag: Geotag) -> bool:
        """Store ``tag`` unless its photo already has one; True when it was new."""
        with self._transaction() as db:
            if db.execute("SELECT 1 FROM geotags WHERE photo_id = ?", (tag.photo_id,)).fetchone():
                return False
            db.execute(
                "INSERT INTO geotags(photo_id, image_number, flight, record) VALUES (?, ?, ?, ?)",
                (tag.photo_id, tag.image_number, tag.flight, tag.model_dump_json()),
            )
        return True

    def next_image_number(self) -> int:
        """The 1-based number the next geotagged image gets (its file name derives from it)."""
        row = self._db.execute("SELECT COALESCE(MAX(image_number), 0) FROM geotags").fetchone()
        return int(row[0]) + 1

    def geotags(self) -> list[Geotag]:
        """Every geotag, in capture order."""
        rows = self._db.execute("SELECT record FROM geotags ORDER BY image_number").fetchall()
        return [Geotag.model_validate_json(r[0]) for r in rows]

    def record_miss(self, photo_id: str, flight: int, reason: str) -> None:
        """A photo pose the camera did not confirm (or whose view was wrong)."""
        self._db.execute(
            "INSERT INTO misses(photo_id, flight, utc, reason) VALUES (?, ?, ?, ?)",
            (photo_id, flight, time.time(), reason),
        )

    def misses(self) -> dict[str, int]:
        """How often each photo pose was missed."""
        rows = self._db.execute("SELECT photo_id, COUNT(*) FROM misses GROUP BY photo_id").fetchall()
        return {str(p): int(n) for p, n in rows}

    def geotagged_ids(self) -> set[str]:
        """Photo ids that have their geotag."""
        return {str(r[0]) for r in self._db.execute("SELECT photo_id FROM geotags")}

    def done_ids(self, *, give_up_after: int | None = None) -> set[str]:
        """Photo ids not to fly again: geotagged, or missed ``give_up_after`` times or more."""
        done = self.geotagged_ids()
        if give_up_after is not None:
            done |= {p for p, n in self.misses().items() if n >= give_up_after}
        return done

    # -- events ------------------------------------------------------------------------------
    def record_event(self, kind: str, detail: dict[str, Any] | None = None) -> None:
        """Append an event (failsafe, link loss, swap, duplicate capture...)."""
        self._db.execute(
            "INSERT INTO events(utc, kind, detail) VALUES (?, ?, ?)",
            (time.time(), kind, json.dumps(detail or {}, default=str)),
        )

    def events(self, kind: str | None = None) -> list[tuple[float, str, dict[str, Any]]]:
        """Events in order, optionally of one kind."""
        query = "SELECT utc, kind, detail FROM events"
        args: tuple[str, ...] = ()
        if kind is not None:
            query += " WHERE kind = ?"
            args = (kind,)
        rows = self._db.execute(query + " ORDER BY id", args).fetchall()
        return [(float(u), str(k), json.loads(d)) for u, k, d in rows]
