"""The operator's console: a progress bar in a terminal, event lines, structured log files.

Why two outputs: a person at the laptop wants one progress bar (photo k of n with its ETA, flight,
battery) and the events that need them (battery swap); the run directory keeps every log record as
a JSON line (``executor.log``) for later inspection. When the output is not a terminal (a log file,
a CI job), progress comes as plain lines, one per photo. libmavsdk's own lines and the autopilot's
STATUSTEXT come through :mod:`executor.mavsdk_log`: the autopilot's messages at INFO, libmavsdk's
debug chatter only with ``-v``.
"""

from __future__ import annotations

import json
import logging
import math
import sys
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import TextIO

from pydantic import BaseModel
from tqdm import tqdm

from executor.link import Snapshot
from executor.messages import Event, Progress

__all__ = ["ConsoleListener", "JsonLineFormatter", "setup_logging"]


class JsonLineFormatter(logging.Formatter):
    """One JSON object per record: time, level, logger, message."""

    def format(self, record: logging.LogRecord) -> str:
        entry = {
            "utc": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        if record.exc_info:
            entry["exception"] = self.formatException(record.exc_info)
        return json.dumps(entry)


class _ConsoleFilter(logging.Filter):
    """On the console: warnings and up, the autopilot's messages from INFO, everything with -v."""

    def __init__(self, verbose: bool) -> None:
        super().__init__()
        self.verbose = verbose

    def filter(self, record: logging.LogRecord) -> bool:
        if self.verbose or record.levelno >= logging.WARNING:
            return True
        return record.name == "executor.autopilot" and record.levelno >= logging.INFO


class _ConsoleFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        clock = datetime.fromtimestamp(record.created).strftime("%H:%M:%S")
        if record.name == "executor.autopilot" and record.levelno < logging.WARNING:
            return f"[{clock}] autopilot: {record.getMessage()}"
        return f"[{clock}] {record.levelname.lower()} {record.name}: {record.getMessage()}"


class _TqdmHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """Writes through tqdm so a log line never tears a progress bar apart."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            tqdm.write(self.format(record), file=self.stream)
        except Exception:  # a console that went away must not stop the flight
            self.handleError(record)


def setup_logging(level: str = "info", run_dir: Path | None = None) -> None:
    """Warnings, the autopilot's messages (and with ``debug`` everything) on stderr; everything
    at ``level`` as JSON lines in ``run_dir/executor.log``."""
    root = logging.getLogger("executor")
    root.setLevel(level.upper())
    for handler in list(root.handlers):
        if getattr(handler, "_archcapture", False):
            root.removeHandler(handler)
            handler.close()
    stderr = _TqdmHandler(sys.stderr)
    stderr.addFilter(_ConsoleFilter(verbose=level.lower() == "debug"))
    stderr.setFormatter(_ConsoleFormatter())
    stderr._archcapture = True  # type: ignore[attr-defined]
    root.addHandler(stderr)
    if run_dir is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
        handler = logging.FileHandler(run_dir / "executor.log", encoding="utf-8")
        handler.setFormatter(JsonLineFormatter())
        handler._archcapture = True  # type: ignore[attr-defined]
        root.addHandler(handler)


def _duration(seconds: float | None) -> str:
    if seconds is None or not math.isfinite(seconds):
        return "--"
    minutes, secs = divmod(int(seconds), 60)
    return f"{minutes}m{secs:02d}s"


class ConsoleListener:
    """A hub listener printing events and progress: a tqdm bar in a terminal, plain lines otherwise."""

    def __init__(
        self, stream: TextIO | None = None, snapshot: Callable[[], Snapshot | None] | None = None
    ) -> None:
        self.stream = stream or sys.stdout
        self.snapshot = snapshot
        self.live = self.stream.isatty()
        self._bar: tqdm[None] | None = None
        self._last_done = -1

    def __call__(self, kind: str, payload: BaseModel) -> None:
        if isinstance(payload, Event):
            clock = datetime.now().strftime("%H:%M:%S")
            tqdm.write(f"[{clock}] {payload.kind}: {payload.message}", file=self.stream)
            if payload.kind in ("survey_done", "error", "survey_aborted"):
                self.close()
        elif isinstance(payload, Progress):
            self._progress(payload)

    def _progress(self, p: Progress) -> None:
        snap = self.snapshot() if self.snapshot else None
        battery = f"{snap.battery_remaining:.0%}" if snap and math.isfinite(snap.battery_remaining) else "--"
        flights = f"/{p.flights_total}" if p.flights_total else ""
        detail = (
            f"flight {p.flight}{flights} {p.phase}, this flight {p.flight_photos_done}/"
            f"{p.flight_photos_total}, battery {battery}, flight ETA {_duration(p.eta_s)}"
        )
        if self.live:
            if self._bar is None or self._bar.total != p.photos_total:
                self.close()
                self._bar = tqdm(
                    total=p.photos_total, unit="photo", file=self.stream, dynamic_ncols=True, leave=True
                )
            self._bar.update(p.photos_done - self._bar.n)
            self._bar.set_postfix_str(detail, refresh=True)
        elif p.photos_done != self._last_done:
            clock = datetime.now().strftime("%H:%M:%S")
            print(f"[{clock}] progress: photo {p.photos_done}/{p.photos_total}, {detail}", file=self.stream)
        self._last_done = p.photos_done

    def close(self) -> None:
        """End the progress bar (the survey is over)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
