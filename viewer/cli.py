"""Sub-command ``view``: open the 3-D view of a planned survey, or of a flown run."""

from __future__ import annotations

import argparse

__all__ = ["register", "run_view"]


def run_view(args: argparse.Namespace) -> int:
    """Write (for a run) and open the page; print where it is."""
    from viewer.view import open_page, view_folder

    page = view_folder(args.folder, args.plan)
    opened = not args.no_open and open_page(page)
    print(f"3-D view: {page}" + ("" if opened else " (open it in a browser)"))
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``view``."""
    parser = subparsers.add_parser(
        "view",
        help="open the 3-D view (viewer.html) of a planned survey, or of a flown run with its track",
        description="FOLDER is an 'archcapture plan' output (opens its viewer.html) or a run folder of "
        "'archcapture fly' (writes RUN/scene.glb and RUN/viewer.html with the flown track and the photos "
        "taken, coloured by planned-vs-actual error, over the planned scene).",
    )
    parser.add_argument("folder", help="planned output folder or run folder")
    parser.add_argument("--plan", help="the planned output folder of a run (default: ../plan beside it)")
    parser.add_argument("--no-open", action="store_true", help="write and print the page, do not open it")
    parser.set_defaults(func=run_view)
