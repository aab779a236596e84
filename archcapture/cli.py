"""The ``archcapture`` command: a thin shell that parses, calls the library, prints one line on error.

Each package contributes its own sub-commands through ``register(subparsers)`` in its ``cli``
module, so this file only assembles them. ``sim`` runs the simulator as its own process
(``python -m simulator``): no production code imports ``simulator``. ``plan`` also writes the
3-D view: planning may not import the viewer, so the hook that joins them lives here; and a site
of many target buildings goes to ``district`` (on Ray), through a second hook, for the same reason.
"""

from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from typing import Any

from archcapture import __version__
from missions.errors import ArchcaptureError

__all__ = ["build_parser", "main"]

# Modules whose register(subparsers) adds sub-commands, in the order --help lists them.
COMMAND_MODULES = (
    "planning.cli",
    "viewer.cli",
    "executor.cli",
    "missions.cli",
    "dataset.cli",
    "reconstruction.cli",
    "archcapture.demo",
)


def _write_view(planned: Any) -> None:
    """``plan``'s hook: the planner's scene and 3-D check, as the viewer's types, to the 3-D view."""
    from viewer.inputs import Coverage, Unobservable, ViewInput
    from viewer.view import write_planned_view

    scene, check = planned.scene, planned.check
    k = planned.survey.plan.k
    coverage = tuple(
        Coverage(c.centres, c.normals, c.views, k)
        for c in (check, planned.roof_check)
        if c is not None and c.centres is not None and c.normals is not None and len(c.views)
    )
    unobservable = tuple(
        Unobservable(c.hidden_centres, c.hidden_normals)
        for c in (check,)
        if c is not None and c.hidden_centres is not None and c.hidden_normals is not None
    )
    view = ViewInput(
        planned.survey,
        building=scene.levels,
        obstacles=scene.obstacles,
        building_mesh=scene.building_mesh,
        site_mesh=scene.site_mesh,
        coverage=coverage,
        unobservable=unobservable,
    )
    write_planned_view(view, planned.out)


def _plan_district(args: argparse.Namespace, geo: Any) -> int:
    """``plan``'s hook for a site of many targets: the district planner (Ray), each survey with its 3-D view."""
    from district.cli import run

    return run(args, geo, _write_view)


def _run_simulator(args: argparse.Namespace) -> int:
    """Hand over to ``python -m simulator`` with the remaining arguments."""
    command = [sys.executable, "-m", "simulator", *args.sim_args]
    if os.name == "posix":
        os.execv(sys.executable, command)
    return subprocess.call(command)


def _add_sim(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "sim",
        help="start the built-in PX4-like MAVLink vehicle simulator (see 'archcapture sim --help')",
        add_help=False,
        description="Start the built-in simulator; every argument goes to 'python -m simulator'.",
    )
    parser.add_argument("sim_args", nargs=argparse.REMAINDER)
    parser.set_defaults(func=_run_simulator)


def build_parser() -> argparse.ArgumentParser:
    """The whole command line, every package's sub-commands included."""
    parser = argparse.ArgumentParser(
        prog="archcapture",
        description="Plan and fly drone photo surveys of buildings for high-quality 3D reconstruction.",
    )
    parser.add_argument("--version", action="version", version=f"archcapture {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module_name in COMMAND_MODULES:
        register: Callable[..., None] = importlib.import_module(module_name).register
        if module_name == "planning.cli":
            register(subparsers, on_planned=_write_view, on_district=_plan_district)
        else:
            register(subparsers)
    _add_sim(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one sub-command; our errors become one line on stderr and their exit code."""
    words = list(sys.argv[1:] if argv is None else argv)
    if words[:1] == ["sim"]:  # argparse.REMAINDER drops leading options ("sim --speed 20"): hand over as is
        return _run_simulator(argparse.Namespace(sim_args=words[1:]))
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code: int | None = args.func(args)
    except ArchcaptureError as exc:
        print(f"archcapture {args.command}: error: {exc.one_line()}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"archcapture {args.command}: interrupted", file=sys.stderr)
        return 130
    except MemoryError:
        # numpy's allocation failures (a texture atlas, a raster of a huge site): one line, not a traceback
        hint = "a smaller site or --width may fit"
        print(f"archcapture {args.command}: error: out of memory ({hint})", file=sys.stderr)
        return 1
    except BrokenPipeError:
        # The reader went away (``archcapture check ... | head``): not an error of ours.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    return int(code or 0)
