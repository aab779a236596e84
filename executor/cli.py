"""Sub-commands ``fly`` (one scripted survey run), ``serve`` (the daemon) and ``control`` (talk to it).

Exit codes: 0 every planned photo geotagged; 2 bad input; 4 a safety check refused the flight;
5 the vehicle refused or failed; 6 the run ended incomplete: aborted by the operator (resume it),
or some poses given up after repeated camera misses (listed).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
from datetime import UTC, datetime
from pathlib import Path

from executor.control import send_control_command
from executor.messages import Command
from executor.settings import ExecutorSettings, load_settings
from missions.errors import FlightError, InputError

__all__ = ["register"]

EXIT_INCOMPLETE = 6


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--connect", help="MAVSDK connection URL (default udpin://0.0.0.0:14540)")
    parser.add_argument("--mqtt", help="broker URL mqtt://user:password@host:1883 (mqtts:// for TLS)")
    parser.add_argument("--vehicle-id", help="MQTT topic id of this vehicle (default drone1)")
    parser.add_argument(
        "--config", type=Path, help="YAML settings file (ARCHCAPTURE_* variables override it)"
    )
    parser.add_argument("--command-token", help="secret every MQTT/control command must carry")
    parser.add_argument("--control-socket", type=Path, help="Unix socket for local operator commands")
    parser.add_argument(
        "--camera-miss",
        choices=["retake", "record"],
        help="a capture the camera does not confirm: fly the pose again later, or only note it",
    )
    parser.add_argument(
        "--auto-continue",
        action="store_true",
        default=None,
        help="continue after each battery swap without waiting for an operator",
    )
    parser.add_argument(
        "--on-stop",
        choices=["continue", "hold", "return"],
        help="SIGTERM/Ctrl-C with the vehicle in the air: let it fly the mission on (default), hold, or return",
    )
    parser.add_argument(
        "--on-failure",
        choices=["return", "hold"],
        help="an error in the air: fly the safe way home (default) or hold and wait for the operator",
    )
    parser.add_argument(
        "--precise-capture",
        action="store_true",
        default=None,
        help="shoot when the vehicle's estimate is at the planned pose, not when PX4's hold ends",
    )
    parser.add_argument("--log-level", choices=["debug", "info", "warning", "error"])
    parser.add_argument(
        "-v", "--verbose", action="store_true", help="show libmavsdk's debug lines too (--log-level debug)"
    )


def _settings(args: argparse.Namespace, **extra: object) -> ExecutorSettings:
    return load_settings(
        args.config,
        connect=args.connect,
        mqtt=args.mqtt,
        vehicle_id=args.vehicle_id,
        command_token=args.command_token,
        control_socket=args.control_socket,
        camera_miss=args.camera_miss,
        auto_continue=args.auto_continue,
        on_stop=getattr(args, "on_stop", None),
        on_failure=getattr(args, "on_failure", None),
        precise_capture=getattr(args, "precise_capture", None),
        log_level="debug" if getattr(args, "verbose", False) else args.log_level,
        **extra,
    )


def _run_async(coro: object) -> object:
    """Run ``coro``; SIGTERM and SIGINT (Ctrl-C) cancel it so services stop cleanly.

    SIGINT gets its own handler too: a process started in the background of a script (``serve &``,
    a test harness, some supervisors) inherits SIGINT *ignored*, and then neither Python's
    KeyboardInterrupt nor asyncio.run's handler is installed: ``serve`` never stopped on SIGINT
    (PX4 serve test: still running 30 s after it).
    """

    async def main() -> object:
        task = asyncio.current_task()
        loop = asyncio.get_running_loop()
        for stop_signal in (signal.SIGTERM, signal.SIGINT):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(stop_signal, lambda: task.cancel() if task else None)
        try:
            return await coro  # type: ignore[misc]
        except asyncio.CancelledError:
            raise KeyboardInterrupt from None

    return asyncio.run(main())


def _fly(args: argparse.Namespace) -> int:
    from executor.api import run_survey
    from executor.survey_run import RunSummary

    settings = _settings(args)
    if args.resume is not None:
        run_dir = args.resume
        survey = run_dir / "survey.json"
    elif args.survey is None:
        raise InputError("give a survey file, or --resume RUNDIR", field="survey")
    else:
        survey = args.survey
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
        run_dir = args.run_dir or settings.runs_dir / f"{survey.stem}-{stamp}"
    summary: RunSummary = _run_async(  # type: ignore[assignment]
        run_survey(
            survey,
            settings.connect,
            run_dir,
            settings.mqtt_broker(),
            vehicle_id=settings.vehicle_id,
            auto_continue=settings.auto_continue,
            camera_miss=settings.camera_miss,
            on_stop=settings.on_stop,
            on_failure=settings.on_failure,
            precise_capture=settings.precise_capture,
            command_token=settings.command_token,
            control_socket=settings.control_socket,
            log_level=settings.log_level,
            resume=args.resume is not None,
            prompt=True,
            connect_timeout_s=settings.connect_timeout_s,
        )
    )
    print(f"run directory: {summary.run_dir}")
    print(
        f"geotags: {summary.photos_geotagged} of {summary.photos_planned} planned photos "
        f"in {summary.flights} flight(s)"
    )
    for name, path in summary.outputs.items():
        print(f"{name}: {path}")
    if summary.aborted:
        print(
            f"aborted by the operator: continue with 'archcapture fly --resume {summary.run_dir}'",
            file=sys.stderr,
        )
        return EXIT_INCOMPLETE
    if summary.photos_given_up:
        print(f"given up after repeated misses: {', '.join(summary.photos_given_up)}", file=sys.stderr)
        return EXIT_INCOMPLETE
    return 0


def _serve(args: argparse.Namespace) -> int:
    from executor.console import setup_logging
    from executor.daemon import Daemon

    settings = _settings(args, missions_dir=args.missions, runs_dir=args.runs)
    setup_logging(settings.log_level, settings.runs_dir)
    daemon = Daemon(settings, auto_start=args.auto_start)
    stop = asyncio.Event()
    try:
        _run_async(daemon.run(stop))
    except KeyboardInterrupt:
        return 0
    return 0


def _control(args: argparse.Namespace) -> int:
    command = Command(command=args.name, survey=args.survey, token=args.command_token, id="cli")
    try:
        reply = asyncio.run(send_control_command(args.socket, command))
    except (OSError, TimeoutError) as exc:
        raise FlightError(f"no executor answers on {args.socket}: {exc}") from exc
    print(reply.model_dump_json())
    return 0 if reply.accepted else 1


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``fly``, ``serve`` and ``control``."""
    fly = subparsers.add_parser(
        "fly",
        help="fly a survey (every battery) and log geotags",
        description="Fly a planned survey through MAVSDK, flight after flight.",
    )
    fly.add_argument("survey", nargs="?", type=Path, help="survey.json written by 'archcapture plan'")
    fly.add_argument("--run-dir", type=Path, help="where the journal, geo.txt and logs go")
    fly.add_argument("--resume", type=Path, metavar="RUNDIR", help="continue an interrupted run")
    _common(fly)
    fly.set_defaults(func=_fly)

    serve = subparsers.add_parser(
        "serve", help="ground-station daemon: MQTT, control socket, missions folder"
    )
    serve.add_argument("--missions", type=Path, help="folder watched for survey files")
    serve.add_argument("--runs", type=Path, help="folder for run directories and control.sock")
    serve.add_argument(
        "--auto-start", action="store_true", help="fly every new survey file without a start command"
    )
    _common(serve)
    serve.set_defaults(func=_serve)

    control = subparsers.add_parser("control", help="send a command to a running executor's control socket")
    control.add_argument("name", choices=["start", "pause", "resume", "abort", "continue", "status"])
    control.add_argument("--socket", type=Path, required=True, help="the executor's control socket")
    control.add_argument("--survey", help="for start: survey file name in the missions folder")
    control.add_argument("--command-token")
    control.set_defaults(func=_control)
