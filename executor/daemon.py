"""``archcapture serve``: the ground-station daemon.

It stays connected to the vehicle, reports it (MQTT status/telemetry, the console), watches a
missions folder for survey files, and flies one when an operator says ``start`` (MQTT ``cmd`` or
the local control socket: ``archcapture control start --survey NAME.json``), or each new file by
itself with ``--auto-start``. Each run gets its own directory under the runs folder; a run that
was interrupted (the daemon or the laptop died) is resumed by ``start`` with the same survey
while its journal is incomplete.
"""

from __future__ import annotations

import asyncio
import logging
from datetime import UTC, datetime
from pathlib import Path

from executor.api import Session
from executor.control import Hub
from executor.flight import FlightOptions
from executor.journal import JOURNAL_NAME
from executor.messages import Command, Status
from executor.settings import ExecutorSettings
from executor.survey_run import SurveyRunner, load_survey
from missions.errors import ArchcaptureError, InputError

__all__ = ["Daemon"]

log = logging.getLogger("executor.daemon")


class Daemon:
    """The long-running service; ``await Daemon(settings).run(stop)`` until ``stop`` is set."""

    def __init__(self, settings: ExecutorSettings, *, auto_start: bool = False, poll_s: float = 1.0) -> None:
        if not settings.missions_dir.is_dir():
            raise InputError("missions folder not found", source=str(settings.missions_dir), field="missions")
        settings.runs_dir.mkdir(parents=True, exist_ok=True)
        self.settings = settings
        self.auto_start = auto_start
        self.poll_s = poll_s
        self._queue: asyncio.Queue[Path] = asyncio.Queue()
        self._seen: set[Path] = set()

    def _on_start(self, command: Command) -> str | None:
        if not command.survey:
            return "start needs a survey file name"
        path = (self.settings.missions_dir / command.survey).resolve()
        if self.settings.missions_dir.resolve() not in path.parents or not path.is_file():
            return f"no survey {command.survey!r} in the missions folder"
        self._queue.put_nowait(path)
        return None

    def _run_dir(self, survey_path: Path) -> tuple[Path, bool]:
        """An unfinished run of this survey to resume, else a new directory."""
        for candidate in sorted(self.settings.runs_dir.glob(f"{survey_path.stem}-*"), reverse=True):
            if (candidate / JOURNAL_NAME).is_file() and not (candidate / "COMPLETE").exists():
                return candidate, True
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
        return self.settings.runs_dir / f"{survey_path.stem}-{stamp}", False

    async def _watch(self, session: Session) -> None:
        """Report new survey files; queue them when auto-starting."""
        while True:
            for path in sorted(self.settings.missions_dir.glob("*.json")):
                if path not in self._seen:
                    self._seen.add(path)
                    session.hub.event(
                        "mission_available", f"survey file {path.name} available", file=path.name
                    )
                    if self.auto_start:
                        self._queue.put_nowait(path.resolve())
            await asyncio.sleep(self.poll_s)

    async def run(self, stop: asyncio.Event) -> None:
        """Serve until ``stop`` is set."""
        s = self.settings
        hub = Hub(token=s.command_token)
        hub.on_start = self._on_start  # before any command can arrive
        async with Session(
            connect=s.connect,
            mqtt=s.mqtt_broker(),
            vehicle_id=s.vehicle_id,
            hub=hub,
            control_socket=s.control_socket or s.runs_dir / "control.sock",
            connect_timeout_s=s.connect_timeout_s,
        ) as session:
            self._idle(session)
            async with asyncio.TaskGroup() as tasks:
                watcher = tasks.create_task(self._watch(session), name="executor.daemon.watch")
                worker = tasks.create_task(self._work(session), name="executor.daemon.work")
                await stop.wait()
                watcher.cancel()
                worker.cancel()

    def _idle(self, session: Session) -> None:
        session.hub.set_phase("idle")
        session.hub.report(
            "status", Status(state="online", vehicle_id=self.settings.vehicle_id, phase="idle")
        )

    async def _work(self, session: Session) -> None:
        while True:
            path = await self._queue.get()
            run_dir, resume = self._run_dir(path)
            try:
                runner = SurveyRunner(
                    survey=load_survey(path),
                    run_dir=run_dir,
                    hub=session.hub,
                    survey_path=path,
                    resume=resume,
                    auto_continue=self.settings.auto_continue,
                    options=FlightOptions(
                        camera_miss=self.settings.camera_miss,
                        auto_resume=self.settings.auto_continue,
                        on_failure=self.settings.on_failure,
                        precise_capture=self.settings.precise_capture,
                    ),
                    on_stop=self.settings.on_stop,
                )
                assert session.link is not None
                try:
                    summary = await runner.run(session.link)
                finally:
                    runner.close()
                if summary.complete:
                    (run_dir / "COMPLETE").write_text("ok\n", encoding="utf-8")
            except ArchcaptureError as exc:
                log.error("survey %s failed: %s", path.name, exc.one_line())
            self._idle(session)
