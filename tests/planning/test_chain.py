"""The layer's photos as a chain SfM can match: a group hanging on a single match gets a second route."""

from __future__ import annotations

import numpy as np

from planning.chain import matchable, reinforced_selection

N_PATCHES = 90


def _sees(*spans: tuple[int, int]) -> np.ndarray:
    row = np.zeros(N_PATCHES, bool)
    for a, b in spans:
        row[a:b] = True
    return row


def _ring_with_a_tail() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ten photos round a ring (each shares half its patches with the next), a tail of two photos
    off the ring's first photo by one match (4 patches only those two see), and two spare
    candidates: one that matches the tail's end and the ring's first two photos, one that matches
    the ring only."""
    ring = [_sees((6 * j, 6 * j + 12)) if j < 9 else _sees((54, 60), (0, 6)) for j in range(10)]
    ring[0] |= _sees((80, 84))
    tail = [_sees((60, 72), (80, 84)), _sees((66, 78))]
    spare = [_sees((70, 78), (8, 14)), _sees((30, 42))]
    vis = np.array(ring + tail + spare)
    return vis, np.zeros(len(vis)), np.arange(12)


def _bridges_left(vis: np.ndarray, headings: np.ndarray, chosen: np.ndarray) -> int:
    import networkx as nx

    links = matchable(vis, headings, chosen, chosen)
    np.fill_diagonal(links, False)
    return sum(1 for _ in nx.bridges(nx.from_numpy_array(links.astype(np.int8))))


def test_a_tail_hanging_on_one_match_gets_a_second_route() -> None:
    vis, headings, chosen = _ring_with_a_tail()
    assert _bridges_left(vis, headings, chosen) == 2  # ring-tail and tail-tail: the tail hangs by one match
    out, added, left = reinforced_selection(vis, headings, chosen)
    assert 12 in out and 13 not in out  # the spare that ties the tail's end back, not the one beside the ring
    assert added == 1 and left == 0
    assert _bridges_left(vis, headings, out) == 0


def test_a_tail_no_candidate_can_double_is_reported_and_kept() -> None:
    vis, headings, chosen = _ring_with_a_tail()
    allowed = np.ones(len(vis), bool)
    allowed[12] = False  # the only candidate that could tie the tail stands in the GNSS margin
    out, added, left = reinforced_selection(vis, headings, chosen, allowed)
    assert added == 0 and set(out) == set(chosen)
    assert left == 2
