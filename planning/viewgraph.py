"""The predicted view graph of a survey: which photos Structure from Motion can match.

A survey whose every patch is seen K times can still fall apart into several models: COLMAP joins a
photo only through features it shares with photos already in the model (docs/reconstruction.md,
/work/shared/reconstruction-planning.md). This predicts that before anything is flown. Nodes are
the photos; two photos are joined when they see enough of the same surface samples (the wall
patches of ``planning.evaluate`` and the roof patches, by the same frustum and ray-cast test) and
their view directions differ by at most ``MAX_EDGE_ANGLE_DEG`` (the midpoint of Smith et al. 2018's
matchability falloff: wider turns stop matching). Its connected components are the models to
expect; a bridge (an edge whose loss splits a component) and an articulation photo (a photo whose
loss splits it) are its weakest links.

Per surface sample it also gives Smith et al.'s reconstructability: the sum over pairs of photos
that see it of matchability x triangulation (parallax 5-30 deg does best).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import numpy as np
import numpy.typing as npt
import shapely
from scipy import sparse

from missions.model import ItemKind, MissionKind, Survey
from planning.evaluate import RANGE_FACTOR, CheckScene, Photo, check_scene, roof_patches_3d, sightings
from planning.geometry import FloatArray
from planning.scene import Scene

__all__ = [
    "MAX_EDGE_ANGLE_DEG",
    "MIN_SHARED_SAMPLES",
    "Alone",
    "ViewGraph",
    "survey_viewgraph",
    "write_viewgraph",
]

MAX_EDGE_ANGLE_DEG = 45.0  # most the view directions of a matched pair may differ
MIN_SHARED_SAMPLES = 12  # 1 m surface samples two photos must both see (COLMAP wants >= 15 inliers,
# a well-textured square metre gives several)
MIN_SHARED_FRACTION = 0.2  # ... and this share of the samples the smaller of the two sees
STRAY_GROUP = 3  # photos apart from the largest group in groups this large or larger make a model of their own
SMITH_TARGET = 3.0  # a sample with reconstructability below this is counted as weak


@dataclass(frozen=True)
class Alone:
    """A photo predicted to register with no other (a model of its own), and the figures that say why.

    ``partner`` is the photo sharing the most samples with it whose view direction is within
    ``MAX_EDGE_ANGLE_DEG`` (-1 if none shares any); ``gap_m`` is its distance to the nearest
    building or obstacle within ``min_clearance_m`` of its altitude, and ``room_m`` what the photos
    added for matching keep (``min_clearance_m + gps_error_m``, ``wall_missions._gnss_roomy``)."""

    index: int
    seen: int  # surface samples it sees
    partner: int
    shared: int  # samples it and ``partner`` both see
    gap_m: float
    room_m: float

    @property
    def kind(self) -> str:
        """Why, in a word: ``nothing`` (sees no sampled surface), ``sliver`` (fewer samples than a
        match needs) or ``weak`` (enough samples, but no partner shares enough of them)."""
        if self.seen == 0:
            return "nothing"
        return "sliver" if self.seen < MIN_SHARED_SAMPLES else "weak"

    @property
    def narrow(self) -> bool:
        """In a gap too narrow for the photos the planner adds for matching."""
        return self.gap_m < self.room_m


@dataclass(frozen=True)
class ViewGraph:
    """Photos as nodes, matchable pairs as weighted edges, and what splits it."""

    ids: tuple[str, ...]  # "<mission id>/<photo index in that mission>"
    missions: tuple[str, ...]
    positions: FloatArray  # (N, 3) local ENU m
    edges: tuple[tuple[int, int, float], ...]  # (a, b, share of the smaller photo's samples both see)
    components: tuple[tuple[int, ...], ...]  # largest first
    bridges: tuple[tuple[int, int], ...]
    articulation: tuple[int, ...]
    reconstructability: FloatArray  # (S,) Smith et al.'s score per surface sample
    sample_centres: FloatArray  # (S, 3)
    alone: tuple[Alone, ...] = ()  # every photo of a component of one, in photo order
    roof: tuple[bool, ...] = ()  # per photo: of a roof mission

    def holds_together(self) -> bool:
        """One model to expect: at most a stray photo or two apart from the largest group (one that
        alone sees a patch deep in a gap), never a group of its own and never 2 % of the photos.
        A graph of no photo has nothing to split (a survey with no photo is refused elsewhere)."""
        if not self.components:
            return True
        photos = sum(len(c) for c in self.components)
        rest = self.components[1:]
        return len(self.components[0]) >= 0.98 * photos and all(len(c) < STRAY_GROUP for c in rest)

    def weak_share(self) -> float:
        """Share of the surface samples any photo sees whose reconstructability is below ``SMITH_TARGET``."""
        seen = self.reconstructability > 0
        if not seen.any():
            return 0.0
        return float(np.mean(self.reconstructability[seen] < SMITH_TARGET))

    def as_json(self) -> dict[str, object]:
        """The form ``viewgraph.json`` holds (the 3-D viewer may draw it)."""
        return {
            "nodes": [
                {"id": i, "position": [round(float(v), 3) for v in p], "mission": m}
                for i, p, m in zip(self.ids, self.positions, self.missions, strict=True)
            ],
            "edges": [{"a": a, "b": b, "weight": round(w, 4)} for a, b, w in self.edges],
            "components": [list(c) for c in self.components],
            "bridges": [list(b) for b in self.bridges],
            "articulation": list(self.articulation),
        }


def _photos(survey: Survey) -> tuple[list[Photo], list[str], list[str], list[bool]]:
    photos, ids, missions, roof = [], [], [], []
    for m in survey.missions:
        n = 0
        for it in m.items:
            if it.kind is not ItemKind.PHOTO:
                continue
            photos.append(Photo(it.x_m, it.y_m, it.z_m, it.heading_deg, it.gimbal_pitch_deg))
            ids.append(f"{m.id}/{n}")
            missions.append(m.id)
            roof.append(m.kind is MissionKind.ROOF)
            n += 1
    return photos, ids, missions, roof


def _view_dirs(photos: list[Photo]) -> FloatArray:
    psi = np.radians([p.heading_deg for p in photos])
    th = np.radians([p.pitch_deg for p in photos])
    return np.column_stack([np.cos(th) * np.sin(psi), np.cos(th) * np.cos(psi), np.sin(th)])


def _ranges(scene: Scene, photos: list[Photo], roof: list[bool], roof_z: FloatArray) -> FloatArray:
    """Each photo's useful range: 3 d for wall photos, 3 x its height over the lowest roof for roof ones."""
    lowest = float(roof_z.min()) if len(roof_z) else 0.0
    wall = RANGE_FACTOR * scene.plan.distance_m
    return np.array([RANGE_FACTOR * max(p.z - lowest, 1.0) if r else wall for p, r in zip(photos, roof, strict=True)])


def _smith(inc: sparse.csr_matrix, positions: FloatArray, centres: FloatArray, normals: FloatArray, d_max: float) -> FloatArray:
    """Smith et al. 2018's reconstructability per sample: the sum over pairs of photos seeing it of
    matchability (falls off past 45 deg between the views, and with obliquity) x triangulation
    (rises past ~11 deg of parallax, falls with distance)."""
    out = np.zeros(inc.shape[1])
    csc = inc.tocsc()
    for s in range(inc.shape[1]):
        cams = csc.indices[csc.indptr[s] : csc.indptr[s + 1]]
        if len(cams) < 2:
            continue
        to = centres[s] - positions[cams]
        dist = np.linalg.norm(to, axis=1)
        v = to / np.maximum(dist, 1e-9)[:, None]
        alpha = np.radians(np.degrees(np.arccos(np.clip(v @ v.T, -1.0, 1.0))))
        theta = np.arccos(np.clip(-(v @ normals[s]), -1.0, 1.0))
        th_max = np.maximum(theta[:, None], theta[None, :])
        match = (1.0 - _sigmoid(alpha, math.radians(45.0), 8.0)) * np.cos(th_max)
        tri = _sigmoid(alpha, math.radians(11.25), 32.0) * (1.0 - np.maximum(dist[:, None], dist[None, :]) / d_max)
        score = np.where(th_max <= math.radians(85.0), np.clip(match, 0, None) * np.clip(tri, 0, None), 0.0)
        out[s] = float(np.triu(score, 1).sum())
    return out


def _sigmoid(x: FloatArray, x0: float, k: float) -> FloatArray:
    """Smith et al.'s logistic in radians: 1 / (1 + exp(-k (x - x0)))."""
    out: FloatArray = 1.0 / (1.0 + np.exp(-k * (x - x0)))
    return out


def survey_viewgraph(survey: Survey, scene: Scene, *, check: CheckScene | None = None) -> ViewGraph:
    """The predicted view graph of every photo of ``survey`` (walls and roofs)."""
    check = check if check is not None else check_scene(scene)
    photos, ids, missions, roof = _photos(survey)
    rc, rn, _ = roof_patches_3d(scene)
    centres = np.vstack([check.centres, rc]) if len(rc) else check.centres
    normals = np.vstack([check.normals, rn]) if len(rc) else check.normals
    positions = np.array([[p.x, p.y, p.z] for p in photos]).reshape(-1, 3)
    ranges = _ranges(scene, photos, roof, rc[:, 2] if len(rc) else np.zeros(0))
    cam, sample = sightings(scene, photos, check.mesh, centres, normals, ranges)
    inc = sparse.csr_matrix((np.ones(len(cam)), (cam, sample)), shape=(len(photos), len(centres)))
    shared = (inc @ inc.T).tocoo()
    per_photo = np.asarray(inc.sum(axis=1)).ravel()
    dirs = _view_dirs(photos) if photos else np.zeros((0, 3))
    cos_max = math.cos(math.radians(MAX_EDGE_ANGLE_DEG)) - 1e-6
    graph: nx.Graph = nx.Graph()
    graph.add_nodes_from(range(len(photos)))
    edges = []
    for a, b, n in zip(shared.row, shared.col, shared.data, strict=True):
        if a >= b or n < MIN_SHARED_SAMPLES:
            continue
        w = float(n / max(min(per_photo[a], per_photo[b]), 1.0))
        if w < MIN_SHARED_FRACTION or float(dirs[a] @ dirs[b]) < cos_max:
            continue
        edges.append((int(a), int(b), w))
        graph.add_edge(int(a), int(b), weight=w)
    comps = tuple(tuple(sorted(c)) for c in sorted(nx.connected_components(graph), key=len, reverse=True))
    bridges = tuple(sorted((min(a, b), max(a, b)) for a, b in nx.bridges(graph)))
    art = tuple(sorted(nx.articulation_points(graph)))
    d_max = float(max(ranges.max(initial=1.0), 1.0))
    score = _smith(inc, positions, centres, normals, d_max) if photos else np.zeros(len(centres))
    singles = sorted(c[0] for c in comps if len(c) == 1)
    turn_ok = dirs @ dirs.T >= cos_max if photos else np.zeros((0, 0), bool)
    alone = _alone(scene, singles, inc, turn_ok, positions)
    return ViewGraph(
        tuple(ids), tuple(missions), positions, tuple(edges), comps, bridges, art, score, centres, alone, tuple(roof)
    )


def _alone(
    scene: Scene, singles: list[int], inc: sparse.csr_matrix, turn_ok: npt.NDArray[np.bool_], positions: FloatArray
) -> tuple[Alone, ...]:
    """The figures behind each photo that matches nothing: what it sees, its best partner within
    the turn a match allows, and the room around it (a narrow gap is where the planner may add no
    photo for matching, so such a photo stays alone)."""
    plan = scene.plan
    room = plan.min_clearance_m + plan.gps_error_m
    hazards: dict[float, object] = {}
    out = []
    for i in singles:
        row = inc[i]
        seen = int(row.sum())
        shared = np.asarray((inc @ row.T).todense()).ravel()
        shared[i] = 0
        shared = np.where(turn_ok[i], shared, 0)
        partner = int(np.argmax(shared)) if shared.max(initial=0) > 0 else -1
        x, y, z = (float(v) for v in positions[i])
        key = round(z, 1)
        if key not in hazards:
            hazards[key] = scene.site_model.hazards(z - plan.min_clearance_m, z + plan.min_clearance_m)
        haz = hazards[key]
        empty = haz.is_empty  # type: ignore[attr-defined]
        gap = math.inf if empty else float(shapely.distance(shapely.Point(x, y), haz))
        out.append(Alone(i, seen, partner, int(shared[partner]) if partner >= 0 else 0, gap, room))
    return tuple(out)


def write_viewgraph(graph: ViewGraph, path: Path) -> None:
    """``viewgraph.json`` in the plan folder."""
    path.write_text(json.dumps(graph.as_json(), indent=1) + "\n", encoding="utf-8")


def summary_lines(graph: ViewGraph, for_reconstruction: bool = True) -> list[str]:
    """The report's section on the view graph: components, weakest links and where they are; for
    the coverage plan, a line saying that it was not planned for one model."""
    n = len(graph.ids)
    mode = (
        []
        if for_reconstruction
        else [
            "This is the coverage plan (`plan.for_reconstruction: false`): the fewest photos for K "
            "views, not planned for one model; the default plan is.",
            "",
        ]
    )
    lines = [
        "## Predicted view graph (will Structure from Motion make one model?)",
        "",
        *mode,
        f"Photos are joined where both see >= {MIN_SHARED_SAMPLES} of the same 1 m surface samples "
        f"(>= {MIN_SHARED_FRACTION:.0%} of the smaller one's) and their view directions differ by "
        f"<= {MAX_EDGE_ANGLE_DEG:.0f} deg (`planning.viewgraph`; `viewgraph.json`).",
        "",
        f"- photos: {n}, matchable pairs: {len(graph.edges)}",
        f"- components (models to expect): {len(graph.components)}"
        + (" — " + ", ".join(_describe(graph, c) for c in graph.components[:6]) if graph.components else ""),
        f"- bridges (a pair whose loss splits a model): {len(graph.bridges)}"
        + ("".join(f"; {graph.ids[a]}–{graph.ids[b]}" for a, b in graph.bridges[:5])),
        f"- articulation photos (a photo whose loss splits a model): {len(graph.articulation)}"
        + ("".join(f"; {graph.ids[i]} at {_at(graph, i)}" for i in graph.articulation[:5])),
        f"- surface samples seen whose reconstructability (Smith et al. 2018) is below {SMITH_TARGET:.0f}: "
        f"{graph.weak_share():.1%}",
    ]
    if len(graph.components) == 1 and not graph.bridges:
        lines.append("- one 2-edge-connected graph: no single lost pair of photos splits the model")
    return [*lines, *alone_lines(graph), ""]


MAX_ALONE_LINES = 12  # runs of lone photos named one by one; the rest are counted


def alone_lines(graph: ViewGraph) -> list[str]:
    """One line per run of photos predicted to register with no other (consecutive photos of one
    mission alone for the same reason share a line), naming them and saying why, so that a
    surveyor knows which photos will not join the model."""
    if not graph.alone:
        return []
    runs: list[list[Alone]] = []
    for a in graph.alone:
        last = runs[-1][-1] if runs else None
        if (
            last is not None
            and a.index == last.index + 1
            and graph.missions[a.index] == graph.missions[last.index]
            and (a.kind, a.narrow) == (last.kind, last.narrow)
            and a.kind != "weak"
        ):
            runs[-1].append(a)
        else:
            runs.append([a])
    out = [f"- photos predicted to register with no other (a model of one photo each): {len(graph.alone)}"]
    out += [f"  - {_run_names(graph, run)}: {_why(graph, run)}" for run in runs[:MAX_ALONE_LINES]]
    if len(runs) > MAX_ALONE_LINES:
        rest = sum(len(r) for r in runs[MAX_ALONE_LINES:])
        more = len(runs) - MAX_ALONE_LINES
        out.append(f"  - and {rest} more in {more} runs (`viewgraph.json`'s one-photo components)")
    return out


def _run_names(graph: ViewGraph, run: list[Alone]) -> str:
    first, last = run[0].index, run[-1].index
    if first == last:
        return f"{graph.ids[first]} at {_at(graph, first)}"
    tail = graph.ids[last].rsplit("/", 1)[1]
    here, there = _at(graph, first), _at(graph, last)
    where = here if here == there else f"{here} to {there}"
    return f"{graph.ids[first]}–{tail} ({len(run)} photos, {where})"


def _span(values: list[float], fmt: str) -> str:
    lo, hi = min(values), max(values)
    return format(lo, fmt) if format(lo, fmt) == format(hi, fmt) else f"{format(lo, fmt)}–{format(hi, fmt)}"


def _why(graph: ViewGraph, run: list[Alone]) -> str:
    """The reason, with its figures (a span over a run)."""
    a = run[0]
    if a.kind == "nothing":
        roof = bool(graph.roof) and graph.roof[a.index]
        text = (
            "looks down on no roof or wall (open ground or a courtyard; the prediction samples no ground)"
            if roof
            else "sees no wall or roof surface (its view is blocked, or faces past the building)"
        )
    elif a.kind == "sliver":
        seen = _span([r.seen for r in run], ".0f")
        text = f"sees only {seen} surface samples (a sliver; a match needs >= {MIN_SHARED_SAMPLES})"
    elif a.partner < 0:
        text = f"no photo within {MAX_EDGE_ANGLE_DEG:.0f} deg of its view sees any of its {a.seen} samples"
    else:
        text = (
            f"its best partner {graph.ids[a.partner]} shares {a.shared} of its {a.seen} samples "
            f"(a match needs >= {MIN_SHARED_SAMPLES} and >= {MIN_SHARED_FRACTION:.0%})"
        )
    if a.narrow:
        text += (
            f"; in a {_span([r.gap_m for r in run], '.1f')} m gap: no room for a matching neighbour "
            f"(photos added for matching keep {a.room_m:.1f} m, min clearance + GNSS error)"
        )
    return text


def _at(graph: ViewGraph, i: int) -> str:
    x, y, z = graph.positions[i]
    return f"({x:.1f}, {y:.1f}, {z:.1f}) m"


def _describe(graph: ViewGraph, comp: tuple[int, ...]) -> str:
    missions = sorted({graph.missions[i] for i in comp})
    return f"{len(comp)} photos ({', '.join(missions[:4])}{', ...' if len(missions) > 4 else ''})"


def degree_summary(graph: ViewGraph) -> npt.NDArray[np.int64]:
    """Matchable partners per photo (for the picture)."""
    deg = np.zeros(len(graph.ids), np.int64)
    for a, b, _ in graph.edges:
        deg[a] += 1
        deg[b] += 1
    return deg
