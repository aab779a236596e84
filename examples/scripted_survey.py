#!/usr/bin/env python3
"""Fly a list of surveys unattended with the executor's Python API, one battery swap at a time.

    python examples/scripted_survey.py --connect udpin://0.0.0.0:14540 --runs runs/ \
        out/kamppi/survey.json out/setback/survey.json

* Each survey gets its own run directory ``RUNS/NN-<name>`` (journal, ``geo.txt``, geotag CSV).
* Between flights the executor lands and waits for a battery swap. This script then waits for a
  signal: swap the battery and run ``kill -USR1 <pid>`` (the pid is printed), or pass
  ``--auto-continue`` to go on as soon as the vehicle reports a charged battery.
* Interrupted (Ctrl-C, SIGTERM, ``kill -9``, a flat laptop): run the same command again. Surveys
  whose journal has every photo are skipped, the interrupted one is resumed from its journal
  (no photo taken twice, none skipped: the executor re-attaches to a flight still in the air),
  and the rest follow.

The executor's API used here: ``executor.run_survey`` / ``executor.resume_survey`` (async),
``executor.Journal`` (to see how far a run got) and ``executor.RunSummary``.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import sys
from pathlib import Path

from executor import Journal, RunSummary, resume_survey, run_survey
from missions.errors import ArchcaptureError
from missions.model import Survey


def run_name(index: int, survey_file: Path) -> str:
    """``NN-<name>``: stable across re-runs, so an interrupted run is found again.

    ``archcapture plan`` always writes ``survey.json``, so its folder names the survey.
    """
    name = survey_file.parent.name if survey_file.stem == "survey" else survey_file.stem
    return f"{index:02d}-{name or 'survey'}"


def run_state(run_dir: Path) -> str:
    """``new``, ``complete`` or ``interrupted`` (a journal with photos still to take)."""
    try:
        journal = Journal.open(run_dir)
    except ArchcaptureError:
        return "new"
    with journal:
        survey = Survey.model_validate_json(journal.meta("survey_json"))
        done = set(journal.done_ids())
    return "complete" if set(survey.photo_ids) <= done else "interrupted"


class SwapSignal:
    """Set by SIGUSR1: the operator says the battery is swapped and the vehicle may go."""

    def __init__(self) -> None:
        self._go = asyncio.Event()
        self._announced: int | None = None

    def new_survey(self) -> None:
        """Flight numbers start again with each survey: announce its swaps afresh."""
        self._announced = None

    def install(self) -> None:
        asyncio.get_running_loop().add_signal_handler(signal.SIGUSR1, self._go.set)

    def __call__(self, next_flight: int, battery: float) -> bool:
        """The executor's ``on_swap`` callback, polled while it waits: True once, per signal."""
        if self._announced != next_flight:
            self._announced = next_flight
            print(
                f"battery swap before flight {next_flight} (battery {battery:.0%}): swap it, then "
                f"kill -USR1 {os.getpid()}",
                flush=True,
            )
        if self._go.is_set():
            self._go.clear()
            print(f"continuing with flight {next_flight}", flush=True)
            return True
        return False


async def fly_all(
    surveys: list[Path], *, connect: str, runs: Path, mqtt: str | None, auto_continue: bool
) -> int:
    """Fly every survey in order; returns the number that are not complete afterwards."""
    swap = SwapSignal()
    swap.install()
    incomplete = 0
    for index, survey_file in enumerate(surveys, start=1):
        run_dir = runs / run_name(index, survey_file)
        state = run_state(run_dir)
        if state == "complete":
            print(f"{survey_file}: already complete in {run_dir}", flush=True)
            continue
        swap.new_survey()
        on_swap = None if auto_continue else swap
        print(
            f"{survey_file}: {'resuming' if state == 'interrupted' else 'starting'} in {run_dir}", flush=True
        )
        if state == "interrupted":
            summary: RunSummary = await resume_survey(
                run_dir, connect, mqtt=mqtt, auto_continue=auto_continue, on_swap=on_swap, console=False
            )
        else:
            summary = await run_survey(
                survey_file,
                connect,
                run_dir,
                mqtt,
                auto_continue=auto_continue,
                on_swap=on_swap,
                console=False,
            )
        print(
            f"{survey_file}: {summary.photos_geotagged}/{summary.photos_planned} photos in "
            f"{summary.flights} flight(s); geo.txt {summary.outputs.get('geo.txt')}",
            flush=True,
        )
        incomplete += 0 if summary.complete else 1
    return incomplete


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("surveys", nargs="+", type=Path, help="survey.json files, flown in this order")
    parser.add_argument("--connect", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL")
    parser.add_argument("--runs", type=Path, default=Path("runs"), help="folder for the run directories")
    parser.add_argument("--mqtt", help="broker URL for status/progress (mqtt://user:password@host:1883)")
    parser.add_argument("--auto-continue", action="store_true", help="do not wait for SIGUSR1 after swaps")
    args = parser.parse_args(argv)
    missing = [str(p) for p in args.surveys if not p.is_file()]
    if missing:
        print(f"scripted_survey: error: no such survey file: {', '.join(missing)}", file=sys.stderr)
        return 2
    print(f"scripted_survey: pid {os.getpid()}", flush=True)
    try:
        incomplete = asyncio.run(
            fly_all(
                args.surveys,
                connect=args.connect,
                runs=args.runs,
                mqtt=args.mqtt,
                auto_continue=args.auto_continue,
            )
        )
    except ArchcaptureError as exc:
        print(
            f"scripted_survey: error: {exc.one_line()} (run the same command again to resume)",
            file=sys.stderr,
        )
        return exc.exit_code
    except KeyboardInterrupt:
        print("scripted_survey: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    return 1 if incomplete else 0


if __name__ == "__main__":
    raise SystemExit(main())
