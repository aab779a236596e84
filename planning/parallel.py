"""Plan independent pieces (a band's wall layers) in forked worker processes, or in turn.

A crowded site's layers take 2-3 s each and share nothing but the read-only scene, so on a
machine with more than one core they are planned side by side (Lasipalatsi's three layers: 8 s
one after another). Forking, not spawning: the children start with the scene and its site model
already built, and only the small results travel back. Where fork is missing (macOS spawn default,
Windows), or one worker is asked for (a district task that holds one CPU of its own), the same
function runs in this process, so the result does not depend on how it was computed.
"""

from __future__ import annotations

import multiprocessing
import os
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

__all__ = ["available_workers", "fork_map"]

T = TypeVar("T")
R = TypeVar("R")

# The job of the pool being run: set before the workers fork, so they inherit the function and its
# items (a closure over the scene) instead of receiving them pickled; only the index travels.
_JOB: tuple[Callable[[Any], Any], Sequence[Any]] | None = None


def _run(index: int) -> Any:
    assert _JOB is not None, "fork_map's worker started without a job"
    func, items = _JOB
    return func(items[index])


def available_workers() -> int:
    """The CPUs this process may run on (its affinity mask, not the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # no affinity call on this platform
        return max(1, os.cpu_count() or 1)


def fork_map(func: Callable[[T], R], items: Sequence[T], workers: int | None = None) -> list[R]:
    """``[func(x) for x in items]``, in up to ``workers`` forked processes when that can help.

    An exception raised by ``func`` in a child is raised here, as it would be in turn.
    """
    count = min(len(items), available_workers() if workers is None else max(1, workers))
    if count <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        return [func(x) for x in items]
    global _JOB
    previous, _JOB = _JOB, (func, items)
    try:
        with warnings.catch_warnings():
            # Python 3.12+ warns of fork() beside threads (tqdm's monitor, Embree's pool); a child
            # only plans with the inherited scene and touches none of their locks.
            warnings.simplefilter("ignore", DeprecationWarning)
            with ProcessPoolExecutor(count, mp_context=multiprocessing.get_context("fork")) as pool:
                return list(pool.map(_run, range(len(items))))
    finally:
        _JOB = previous
