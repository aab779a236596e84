"""Choosing camera poses (Sharma et al. 2019, sec. 4.5): fewest photos, greedy, exact ILP, GA.

All solvers read a boolean visibility matrix A (candidates x patches) and the coverage target K.
The quality measure is the paper's K-coverage deficit

    U = sum_{k=1..K} (tau - L_k) = sum_j (K - min(c_j, K)),

with tau the number of patches, L_k those seen by >= k chosen poses and c_j the views of patch j.

* ``min-photos`` (default): the fewest poses giving every patch min(K, views it can get at all)
  views: a set multi-cover integer program (HiGHS via ``scipy.optimize.milp``) under a time limit,
  warm-started in effect by a greedy cover that it must beat.
* ``greedy``: greedy on f(S) = sum_j min(c_j, K) for a fixed N, then 1-swap local search with
  seeded kicks (iterated local search).
* ``exact``: the fixed-N problem as an integer program (max sum z_j, z_j <= A^T x, z_j <= K,
  sum x = N) with a time limit, reporting HiGHS's proven bound and gap.
* ``ga``: the paper's genetic algorithm (bounded real genes: arc position and angle per pose,
  scattered crossover, adaptive Gaussian mutation, elitism, stall-based termination), seeded.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy import sparse
from scipy.optimize import Bounds, LinearConstraint, milp

__all__ = [
    "SOLVERS",
    "Selection",
    "deficit",
    "paper_photo_count",
    "solve",
    "solve_exact",
    "solve_ga",
    "solve_greedy",
    "solve_min_photos",
]

SOLVERS = ("min-photos", "greedy", "exact", "ga")
MIN_PHOTOS_NODE_LIMIT = 300  # branch-and-bound nodes of the default solver's ILP (a deterministic budget)
EXACT_NODE_LIMIT = 5000  # the same for ``exact``; the time limit is only a safety net
REFILL_GAIN_FRACTION = 0.8  # kicks refill among poses with at least this share of the best gain
STAB_TAIL = 0.25  # a view window is stabbed among its farthest quarter of candidates
ILS_KICKS = 150  # perturbation rounds of the greedy solver's iterated local search
GA_POPULATION = 60
GA_MAX_GENERATIONS = 300
GA_STALL_GENERATIONS = 40
GA_ELITE = 2

BoolMatrix = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class Selection:
    """The chosen candidate indices and what they achieve."""

    chosen: npt.NDArray[np.int64]
    deficit_u: float
    lower_bound_u: float | None
    solver: str
    time_s: float
    notes: tuple[str, ...] = field(default=())


def demand(a: BoolMatrix, k: int) -> npt.NDArray[np.int64]:
    """Views each patch can get at most, capped at K: the best any selection can do."""
    out: npt.NDArray[np.int64] = np.minimum(a.sum(axis=0), k).astype(np.int64)
    return out


def deficit(a: BoolMatrix, chosen: npt.ArrayLike, k: int) -> float:
    """The K-coverage deficit U of a selection (repeated indices count once)."""
    idx = np.unique(np.asarray(chosen, dtype=np.int64))
    counts = a[idx].sum(axis=0) if len(idx) else np.zeros(a.shape[1], int)
    return float(np.sum(k - np.minimum(counts, k)))


def paper_photo_count(path_length_m: float, footprint_width_m: float, k: int, cap: int) -> int:
    """The paper's N for a mission, in its K + 1 variant: (K + 1) x path length / image width."""
    return int(max(1, min(cap, math.ceil((k + 1) * path_length_m / max(footprint_width_m, 1e-6)))))


Windows = Sequence[npt.NDArray[np.int64]]


def _greedy_cover(a: BoolMatrix, need: npt.NDArray[np.int64]) -> list[int]:
    """Greedy set multi-cover: add the pose that serves most unmet demand until all is met."""
    residual = need.copy()
    chosen: list[int] = []
    used = np.zeros(a.shape[0], bool)
    af = a.astype(np.float32)
    while residual.any():
        gains = af @ (residual > 0).astype(np.float32)
        gains[used] = -1
        best = int(np.argmax(gains))
        if gains[best] <= 0:
            break
        chosen.append(best)
        used[best] = True
        residual = np.maximum(residual - a[best], 0)
    return _prune(a, chosen, need)


def _prune(
    a: BoolMatrix, chosen: list[int], need: npt.NDArray[np.int64], windows: Windows = ()
) -> list[int]:
    """Drop poses whose removal keeps every demand met and every view window filled (least
    useful first)."""
    chosen = list(chosen)
    counts = a[chosen].sum(axis=0)
    in_window: list[list[int]] = [[] for _ in range(a.shape[0])]
    for wi, w in enumerate(windows):
        for c in w:
            in_window[int(c)].append(wi)
    filled = np.zeros(len(windows), np.int64)
    for c in chosen:
        for wi in in_window[c]:
            filled[wi] += 1
    order = sorted(chosen, key=lambda c: int(a[c].sum()))
    for c in order:
        after = counts - a[c]
        if np.all(after >= need) and all(filled[wi] > 1 for wi in in_window[c]):
            chosen.remove(c)
            counts = after
            for wi in in_window[c]:
                filled[wi] -= 1
    return chosen


def _stab_windows(a: BoolMatrix, windows: Windows) -> list[int]:
    """Poses hitting every view window, the interval-stabbing way: windows in walking order, each
    one not yet hit gets the pose that sees most among its farthest candidates (its last
    ``STAB_TAIL`` share), so each photo reaches as far along the path as it can. On a closed
    loop this is within one photo of the fewest."""
    chosen: list[int] = []
    hit = np.zeros(a.shape[0], bool)
    seen = a.sum(axis=1)
    for w in windows:
        if hit[w].any():
            continue
        tail = w[int(len(w) * (1.0 - STAB_TAIL)) :]
        best = int(tail[np.argmax(seen[tail])])
        chosen.append(best)
        hit[best] = True
    return chosen


def _cover_ilp(
    a: BoolMatrix, need: npt.NDArray[np.int64], time_limit_s: float
) -> tuple[npt.NDArray[np.int64] | None, float | None, list[str]]:
    """The fewest poses meeting ``need`` (HiGHS, node limit): (poses or None, proven bound, notes)."""
    t0 = time.perf_counter()
    rows = np.flatnonzero(need > 0)
    if not len(rows):
        return np.zeros(0, np.int64), 0.0, []
    useful = np.flatnonzero(a[:, rows].any(axis=1))
    sub = sparse.csr_matrix(a[np.ix_(useful, rows)].T.astype(float))
    res = milp(
        c=np.ones(len(useful)),
        constraints=[LinearConstraint(sub, lb=need[rows].astype(float), ub=np.inf)],
        integrality=np.ones(len(useful)),
        bounds=Bounds(0, 1),
        options={"time_limit": time_limit_s, "node_limit": MIN_PHOTOS_NODE_LIMIT, "presolve": True},
    )
    notes = []
    if time.perf_counter() - t0 >= time_limit_s:
        notes.append(f"integer program stopped by the {time_limit_s:.1f} s safety time limit")
    if res.x is None:
        return None, None, [*notes, f"integer program gave no solution in {time_limit_s:.1f} s; greedy cover kept"]
    bound = getattr(res, "mip_dual_bound", None)
    chosen = useful[np.flatnonzero(res.x > 0.5)].astype(np.int64)
    return chosen, float(bound) if bound is not None and np.isfinite(bound) else None, notes


def solve_min_photos(
    a: BoolMatrix, k: int, *, time_limit_s: float = 10.0, windows: Windows = ()
) -> Selection:
    """The fewest poses that give every patch as many views as it can get, up to K, with a pose
    in every view window (``planning.overlap``: consecutive photos overlap enough to match).

    Two stages: the windows are hit first (``_stab_windows``), then the integer program covers
    what those poses leave of the K views; a last pass drops any pose that neither needs. Solved
    jointly, HiGHS took the full 10 s per layer on a 12-storey tower without proving the optimum
    (the window rows make the LP relaxation fractional; its best: 34 photos a layer); the stages
    take a fraction of a second for 34-40.

    The ILP's budget is a node limit, so the result does not depend on the machine's speed;
    the time limit is only a safety net (if it strikes, the plan may differ between runs,
    and a note says so).
    """
    t0 = time.perf_counter()
    need = demand(a, k)
    windows = [w for w in windows if len(w)]
    fixed = _stab_windows(a, windows)
    seen = a[fixed].sum(axis=0) if fixed else np.zeros(a.shape[1], np.int64)
    residual = np.maximum(need - seen, 0).astype(np.int64)
    free = a.copy()
    free[fixed] = False  # a pose already taken serves nothing more
    greedy = _prune(a, fixed + _greedy_cover(free, residual), need, windows)
    best = np.array(sorted(greedy), dtype=np.int64)
    notes: list[str] = []
    if a.shape[0]:
        ilp, bound, more = _cover_ilp(free, residual, time_limit_s)
        notes += more
        if ilp is not None:
            joint = np.array(sorted(_prune(a, fixed + [int(c) for c in ilp], need, windows)), dtype=np.int64)
            if len(joint) < len(best) and np.all(a[joint].sum(axis=0) >= need):
                best = joint
            if bound is not None:
                notes.append(
                    f"photo count {len(best)}; K views of what the {len(fixed)} window photos leave: "
                    f"proven lower bound {math.ceil(bound - 1e-6)} more"
                )
    lower = float(np.sum(k - need))
    return Selection(best, deficit(a, best, k), lower, "min-photos", time.perf_counter() - t0, tuple(notes))


def _greedy_fixed(a: BoolMatrix, n: int, k: int) -> list[int]:
    """Greedy on f(S) = sum_j min(c_j, K): each step adds the pose with the largest gain."""
    counts = np.zeros(a.shape[1], np.int64)
    chosen: list[int] = []
    used = np.zeros(a.shape[0], bool)
    af = a.astype(np.float32)
    for _ in range(min(n, a.shape[0])):
        gains = af @ (counts < k).astype(np.float32)
        gains[used] = -1
        best = int(np.argmax(gains))
        chosen.append(best)
        used[best] = True
        counts += a[best]
    return chosen


def _swap_search(a: BoolMatrix, chosen: list[int], k: int, deadline: float) -> list[int]:
    """1-swap local search: replace a chosen pose by the best outsider while U drops."""
    af = a.astype(np.float32)
    chosen = list(chosen)
    counts = a[chosen].sum(axis=0).astype(np.int64)
    value = int(np.minimum(counts, k).sum())
    improved = True
    while improved and time.perf_counter() < deadline:
        improved = False
        for pos in range(len(chosen)):
            c = chosen[pos]
            without = counts - a[c]
            base = int(np.minimum(without, k).sum())
            gains = af @ (without < k).astype(np.float32)
            gains[chosen] = -1
            best = int(np.argmax(gains))
            if base + gains[best] > value + 0.5:
                chosen[pos] = best
                counts = without + a[best]
                value = int(np.minimum(counts, k).sum())
                improved = True
    return chosen


def _refill(a: BoolMatrix, keep: list[int], n: int, k: int, rng: np.random.Generator) -> list[int]:
    """Add poses to ``keep`` until there are ``n``, each drawn among the near-best gains."""
    af = a.astype(np.float32)
    chosen = list(keep)
    counts = a[chosen].sum(axis=0).astype(np.int64) if chosen else np.zeros(a.shape[1], np.int64)
    while len(chosen) < min(n, a.shape[0]):
        gains = af @ (counts < k).astype(np.float32)
        gains[chosen] = -1
        top = np.flatnonzero(gains >= REFILL_GAIN_FRACTION * gains.max())
        best = int(rng.choice(top))
        chosen.append(best)
        counts += a[best]
    return chosen


def solve_greedy(a: BoolMatrix, n: int, k: int, *, time_limit_s: float = 5.0, seed: int = 0) -> Selection:
    """Greedy for N poses, swap local search, then a few seeded kicks (iterated local search).

    A kick drops 1 to a third of the poses at random and refills greedily; the swap search then
    runs again; equal or better results are accepted (walking plateaus) and the best is kept.
    ``ILS_KICKS`` kicks, or fewer if U reaches 0 or time runs out.
    """
    t0 = time.perf_counter()
    deadline = t0 + time_limit_s
    best = _swap_search(a, _greedy_fixed(a, n, k), k, deadline)
    best_u = deficit(a, best, k)
    rng = np.random.default_rng(seed)
    current, current_u = best, best_u
    floor = float(np.sum(k - demand(a, k)))  # no selection does better: stop there
    for _ in range(ILS_KICKS):
        if best_u <= floor or time.perf_counter() > deadline:
            break
        drop = int(rng.integers(1, max(2, len(current) // 3) + 1))
        keep = list(rng.permutation(current)[drop:])
        trial = _swap_search(a, _refill(a, keep, n, k, rng), k, deadline)
        u = deficit(a, trial, k)
        if u <= current_u:  # sideways moves walk plateaus
            current, current_u = trial, u
        if u < best_u:
            best, best_u = trial, u
    chosen = best
    sel = np.array(sorted(set(chosen)), dtype=np.int64)
    return Selection(
        sel, deficit(a, sel, k), float(np.sum(k - demand(a, k))), "greedy", time.perf_counter() - t0
    )


def solve_exact(a: BoolMatrix, n: int, k: int, *, time_limit_s: float = 10.0) -> Selection:
    """The fixed-N problem solved by HiGHS; the result carries the proven bound on U."""
    t0 = time.perf_counter()
    nc, npatch = a.shape
    n = min(n, nc)
    # variables: x (nc binaries) then z (npatch continuous in [0, K])
    c = np.concatenate([np.zeros(nc), -np.ones(npatch)])
    cover = sparse.hstack([-sparse.csr_matrix(a.T.astype(float)), sparse.identity(npatch)]).tocsr()
    count = sparse.csr_matrix(np.concatenate([np.ones(nc), np.zeros(npatch)])[None, :])
    res = milp(
        c=c,
        constraints=[LinearConstraint(cover, -np.inf, 0.0), LinearConstraint(count, n, n)],
        integrality=np.concatenate([np.ones(nc), np.zeros(npatch)]),
        bounds=Bounds(np.zeros(nc + npatch), np.concatenate([np.ones(nc), np.full(npatch, float(k))])),
        options={"time_limit": time_limit_s, "node_limit": EXACT_NODE_LIMIT, "presolve": True},
    )
    notes: list[str] = []
    if res.x is None:
        fallback = solve_greedy(a, n, k, time_limit_s=time_limit_s)
        return Selection(
            fallback.chosen,
            fallback.deficit_u,
            None,
            "exact",
            time.perf_counter() - t0,
            (f"integer program found no solution in {time_limit_s:.1f} s; greedy kept",),
        )
    sel = np.flatnonzero(res.x[:nc] > 0.5).astype(np.int64)
    bound = getattr(res, "mip_dual_bound", None)
    lower = k * npatch + float(bound) if bound is not None and np.isfinite(bound) else None
    u = deficit(a, sel, k)
    if lower is not None:
        lower = min(lower, u)
        notes.append(f"U = {u:.0f}, proven bound {lower:.1f}, gap {u - lower:.1f}")
    if res.status != 0:
        notes.append("stopped by the node or time limit before proving optimality")
    return Selection(sel, u, lower, "exact", time.perf_counter() - t0, tuple(notes))


def solve_ga(
    a: BoolMatrix,
    n: int,
    k: int,
    *,
    s_m: npt.NDArray[np.float64],
    pos_index: npt.NDArray[np.int64],
    n_headings: int,
    seed: int,
    time_limit_s: float = 10.0,
) -> Selection:
    """The paper's GA: genes (arc position, angle index) per pose, decoded to the nearest candidate.

    ``pos_index`` (non-decreasing) groups candidates by position; the angle gene picks one of
    that position's headings. ``n_headings`` is kept for the call signature; the per-position
    counts are used.
    """
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    n_pos = len(s_m)
    n = min(n, a.shape[0])
    total = float(s_m[-1] + (s_m[1] - s_m[0] if n_pos > 1 else 1.0))
    counts_per_pos = np.bincount(pos_index, minlength=n_pos)
    starts = np.concatenate([[0], np.cumsum(counts_per_pos)[:-1]])
    n_headings = int(counts_per_pos.max())
    lo = np.zeros(2 * n)
    hi = np.concatenate([np.full(n, total), np.full(n, float(n_headings - 1))])

    def decode(pop: np.ndarray) -> np.ndarray:
        p = np.clip(np.round(pop[:, :n] / total * n_pos).astype(int), 0, n_pos - 1) % n_pos
        h = np.clip(np.round(pop[:, n:]).astype(int), 0, counts_per_pos[p] - 1)
        genes: np.ndarray = starts[p] + h
        return genes

    def fitness(pop: np.ndarray) -> np.ndarray:
        idx = decode(pop)
        counts = np.zeros((len(pop), a.shape[1]), np.int64)
        for g in range(n):
            counts += a[idx[:, g]]
        cost: np.ndarray = (k - np.minimum(counts, k)).sum(axis=1).astype(float)
        return cost

    pop = rng.uniform(lo, hi, size=(GA_POPULATION, 2 * n))
    pop[:, :n] = np.sort(pop[:, :n], axis=1)
    fit = fitness(pop)
    best_fit, stall, sigma, gens = float(fit.min()), 0, 0.25, 0
    for gens in range(1, GA_MAX_GENERATIONS + 1):
        order = np.argsort(fit, kind="stable")
        elite = pop[order[:GA_ELITE]]
        # tournament selection of parents
        a_idx = rng.integers(0, GA_POPULATION, size=(GA_POPULATION - GA_ELITE, 2))
        b_idx = rng.integers(0, GA_POPULATION, size=(GA_POPULATION - GA_ELITE, 2))
        pa = np.where(fit[a_idx[:, 0]] <= fit[a_idx[:, 1]], a_idx[:, 0], a_idx[:, 1])
        pb = np.where(fit[b_idx[:, 0]] <= fit[b_idx[:, 1]], b_idx[:, 0], b_idx[:, 1])
        mask = rng.random((GA_POPULATION - GA_ELITE, 2 * n)) < 0.5  # scattered crossover
        children = np.where(mask, pop[pa], pop[pb])
        mutate = rng.random(children.shape) < 1.0 / n
        children = children + mutate * rng.normal(0.0, 1.0, children.shape) * sigma * (hi - lo)
        children = np.clip(children, lo, hi)
        pop = np.vstack([elite, children])
        fit = fitness(pop)
        gen_best = float(fit.min())
        if gen_best < best_fit - 1e-9:
            best_fit, stall = gen_best, 0
            sigma = min(0.5, sigma * 1.1)
        else:
            stall += 1
            sigma = max(0.01, sigma * 0.9)  # adaptive mutation: shrink while stalled
        if stall >= GA_STALL_GENERATIONS or time.perf_counter() - t0 > time_limit_s:
            break
    best = pop[int(np.argmin(fit))][None, :]
    chosen = np.unique(decode(best)[0]).astype(np.int64)
    return Selection(
        chosen,
        deficit(a, chosen, k),
        float(np.sum(k - demand(a, k))),
        "ga",
        time.perf_counter() - t0,
        (f"GA stopped after {gens} generations",),
    )


def solve(
    name: str,
    a: BoolMatrix,
    k: int,
    *,
    n: int,
    s_m: npt.NDArray[np.float64],
    pos_index: npt.NDArray[np.int64],
    n_headings: int,
    seed: int,
    time_limit_s: float,
    windows: Windows = (),
) -> Selection:
    """Dispatch to a solver by name (one of ``SOLVERS``); the view windows bind the default
    solver only (the fixed-N solvers keep the paper's N)."""
    if name == "min-photos":
        return solve_min_photos(a, k, time_limit_s=time_limit_s, windows=windows)
    if name == "greedy":
        return solve_greedy(a, n, k, time_limit_s=time_limit_s, seed=seed)
    if name == "exact":
        return solve_exact(a, n, k, time_limit_s=time_limit_s)
    if name == "ga":
        return solve_ga(
            a, n, k, s_m=s_m, pos_index=pos_index, n_headings=n_headings, seed=seed, time_limit_s=time_limit_s
        )
    raise ValueError(f"unknown solver {name!r}; choose one of {', '.join(SOLVERS)}")
