"""The Python API for scripted survey runs: what ``archcapture fly`` does, callable from a script.

>>> import inspect
>>> list(inspect.signature(run_survey).parameters)[:4]
['survey_path', 'connect', 'run_dir', 'mqtt']

Example (against the built-in simulator, ``archcapture sim``)::

    import asyncio
    from executor import run_survey

    summary = asyncio.run(run_survey("out/survey.json", connect="udpin://0.0.0.0:14540",
                                     run_dir="runs/r1", auto_continue=True))
    print(summary.photos_geotagged, "of", summary.photos_planned)

Resume after an interruption with ``resume_survey("runs/r1", connect=...)``. Without
``auto_continue``, a battery swap waits for ``on_swap(next_flight, battery) -> True``, an MQTT
``continue``, a control-socket ``continue`` or (``prompt=True`` in a terminal) Enter.
"""

from __future__ import annotations

import asyncio
import contextlib
import sys
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Literal

from executor.console import ConsoleListener, setup_logging
from executor.control import Hub, serve_control_socket, start_console_prompt
from executor.flight import FlightOptions
from executor.journal import Journal
from executor.link import Link, Snapshot
from executor.mqtt import MqttBridge
from executor.settings import MqttBroker, parse_mqtt_url
from executor.survey_run import RunSummary, SurveyRunner, SwapCallback, load_survey
from missions.model import Survey

__all__ = ["Session", "fly", "resume_survey", "run_survey"]


def _broker(mqtt: str | MqttBroker | None) -> MqttBroker | None:
    if mqtt is None or isinstance(mqtt, MqttBroker):
        return mqtt
    host, port, user, password, tls = parse_mqtt_url(mqtt)
    return MqttBroker(hostname=host, port=port, username=user, password=password, tls=tls)


class Session:
    """The services around a run: the link, MQTT, the control socket and the console, one hub.

    ``async with Session(connect=...) as session: await session.link...``; everything it started
    stops when the block ends.
    """

    def __init__(
        self,
        *,
        connect: str,
        mqtt: str | MqttBroker | None = None,
        vehicle_id: str = "drone1",
        command_token: str | None = None,
        control_socket: Path | None = None,
        console: bool = True,
        connect_timeout_s: float = 60.0,
        hub: Hub | None = None,
    ) -> None:
        self.hub = hub or Hub(token=command_token)
        self.connect = connect
        self.broker = _broker(mqtt)
        self.vehicle_id = vehicle_id
        self.control_socket = control_socket
        self.console = console
        self.connect_timeout_s = connect_timeout_s
        self._stack = contextlib.AsyncExitStack()
        self.link: Link | None = None
        self.mqtt: MqttBridge | None = None

    def snapshot(self) -> Snapshot | None:
        """The vehicle's telemetry snapshot, once connected."""
        return self.link.snapshot if self.link is not None else None

    async def __aenter__(self) -> Session:
        await self._stack.__aenter__()
        try:
            if self.console:
                self.hub.listen(ConsoleListener(snapshot=self.snapshot))
            if self.broker is not None:
                self.mqtt = await self._stack.enter_async_context(
                    MqttBridge(
                        broker=self.broker, vehicle_id=self.vehicle_id, hub=self.hub, snapshot=self.snapshot
                    )
                )
            if self.control_socket is not None:
                stop = asyncio.Event()
                task = asyncio.create_task(
                    serve_control_socket(self.control_socket, self.hub, stop), name="executor.control_socket"
                )
                self._stack.push_async_callback(self._stop_task, stop, task)
            # Commands are judged against this phase: nothing but status is accepted until connected.
            self.hub.set_phase("connecting")
            self.hub.event("connecting", f"connecting to {self.connect}")
            self.link = await self._stack.enter_async_context(
                Link(url=self.connect, connect_timeout_s=self.connect_timeout_s)
            )
            self.hub.set_phase("idle")
            self.hub.event("connected", "autopilot found")
        except BaseException:
            await self._stack.aclose()
            raise
        return self

    @staticmethod
    async def _stop_task(stop: asyncio.Event, task: asyncio.Task[None]) -> None:
        stop.set()
        with contextlib.suppress(Exception, asyncio.CancelledError):
            await asyncio.wait_for(task, 2.0)

    async def __aexit__(self, *exc: object) -> None:
        await self._stack.aclose()


@contextlib.asynccontextmanager
async def _session(**kwargs: object) -> AsyncIterator[Session]:
    async with Session(**kwargs) as session:  # type: ignore[arg-type]
        yield session


async def run_survey(
    survey_path: str | Path,
    connect: str,
    run_dir: str | Path,
    mqtt: str | MqttBroker | None = None,
    *,
    vehicle_id: str = "drone1",
    auto_continue: bool = False,
    on_swap: SwapCallback | None = None,
    camera_miss: Literal["retake", "record"] = "retake",
    on_stop: Literal["continue", "hold", "return"] = "continue",
    on_failure: Literal["return", "hold"] = "return",
    precise_capture: bool = False,
    command_token: str | None = None,
    control_socket: str | Path | None = None,
    console: bool = True,
    log_level: str = "info",
    options: FlightOptions | None = None,
    swap_timeout_s: float | None = None,
    resume: bool = False,
    prompt: bool = False,
    connect_timeout_s: float = 60.0,
) -> RunSummary:
    """Fly a whole survey (every battery) and return the summary; raises ArchcaptureError subclasses."""
    run_dir = Path(run_dir)
    survey: Survey
    if resume:
        with Journal.open(run_dir) as journal:
            survey = Survey.model_validate_json(journal.meta("survey_json"))
    else:
        survey = load_survey(Path(survey_path))
    setup_logging(log_level, run_dir)
    opts = options or FlightOptions(
        camera_miss=camera_miss, auto_resume=auto_continue, on_failure=on_failure, precise_capture=precise_capture
    )
    hub = Hub(token=command_token)
    # The journal exists before anything is sent to the vehicle, so --resume always finds it.
    runner = SurveyRunner(
        survey=survey,
        run_dir=run_dir,
        hub=hub,
        survey_path=Path(survey_path),
        resume=resume,
        auto_continue=auto_continue,
        on_swap=on_swap,
        options=opts,
        swap_timeout_s=swap_timeout_s,
        on_stop=on_stop,
    )
    try:
        async with _session(
            connect=connect,
            mqtt=mqtt,
            vehicle_id=vehicle_id,
            hub=hub,
            control_socket=Path(control_socket) if control_socket else None,
            console=console,
            connect_timeout_s=connect_timeout_s,
        ) as s:
            if prompt and sys.stdin.isatty():
                start_console_prompt(s.hub)
            assert s.link is not None
            return await runner.run(s.link)
    finally:
        runner.close()


async def resume_survey(run_dir: str | Path, connect: str, **kwargs: object) -> RunSummary:
    """Continue an interrupted run from its journal (same options as :func:`run_survey`)."""
    return await run_survey(Path(run_dir) / "survey.json", connect, run_dir, resume=True, **kwargs)  # type: ignore[arg-type]


def fly(survey_path: str | Path, connect: str, run_dir: str | Path, **kwargs: object) -> RunSummary:
    """Synchronous :func:`run_survey` for scripts that have no event loop."""
    return asyncio.run(run_survey(survey_path, connect, run_dir, **kwargs))  # type: ignore[arg-type]
