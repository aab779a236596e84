"""Build the ``delft-cityjson`` example site: a real 3D BAG excerpt as a CityJSON 2.0 file (CC-BY 4.0).

The source is the same 3D BAG tile as ``make_3dbag.py`` uses, ``tile_901_trimmed.jsonl``
(CityJSON Features, EPSG:7415 = RD New + NAP heights), shipped in the test files of the
``cjdb`` source distribution on PyPI::

    pip download --no-deps --no-binary :all: cjdb && tar xzf cjdb-*.tar.gz
    python examples/sites/make_cityjson.py cjdb-*/tests/files/cjfiles/tile_901_trimmed.jsonl

It writes ``examples/sites/delft-cityjson/city.json``: the target building and every building
whose bounding box lies within EXCERPT_RADIUS_M of the target's, each with all its LoDs (0, 1.2,
1.3, 2.2) and a few attributes, one shared vertex list with the tile's ``transform``, and the
CRS in ``metadata.referenceSystem``. The geometry is copied, not changed: the site file reads
it as any CityJSON a user brings (``building: city.json``, ``building_id: ...``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent / "delft-cityjson"
TARGET = "NL.IMBAG.Pand.0503100000033964"  # a 33 x 25 m block, 12.6 m, with row houses and a tower near
EXCERPT_RADIUS_M = 40.0
KEPT_ATTRIBUTES = ("h_maaiveld", "h_dak_max", "dak_type", "oorspronkelijkbouwjaar", "identificatie")


def shifted(boundaries: Any, offset: int) -> Any:
    """Boundaries with every vertex index moved by ``offset`` (any nesting depth)."""
    if isinstance(boundaries, int):
        return boundaries + offset
    return [shifted(b, offset) for b in boundaries]


def box(feature: dict[str, Any], scale: list[float], translate: list[float]) -> tuple[float, ...]:
    xs = [v[0] * scale[0] + translate[0] for v in feature["vertices"]]
    ys = [v[1] * scale[1] + translate[1] for v in feature["vertices"]]
    return min(xs), min(ys), max(xs), max(ys)


def gap_m(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    dx = max(a[0] - b[2], b[0] - a[2], 0.0)
    dy = max(a[1] - b[3], b[1] - a[3], 0.0)
    return float((dx * dx + dy * dy) ** 0.5)


def main(tile: Path) -> None:
    lines = [json.loads(line) for line in tile.read_text(encoding="utf-8").splitlines() if line.strip()]
    header, features = lines[0], [f for f in lines[1:] if f.get("type") == "CityJSONFeature"]
    scale, translate = header["transform"]["scale"], header["transform"]["translate"]
    by_id = {f["id"]: f for f in features}
    target_box = box(by_id[TARGET], scale, translate)
    chosen = [f for f in features if gap_m(box(f, scale, translate), target_box) <= EXCERPT_RADIUS_M]
    objects: dict[str, Any] = {}
    vertices: list[list[int]] = []
    for feature in chosen:
        offset = len(vertices)
        vertices += feature["vertices"]
        for object_id, obj in feature["CityObjects"].items():
            out = {k: v for k, v in obj.items() if k not in ("geometry", "attributes")}
            attributes = {k: v for k, v in obj.get("attributes", {}).items() if k in KEPT_ATTRIBUTES}
            if attributes:
                out["attributes"] = attributes
            out["geometry"] = [
                {**g, "lod": str(g["lod"]), "boundaries": shifted(g["boundaries"], offset)}
                for g in obj.get("geometry", [])
            ]
            objects[object_id] = out
    metadata = header["metadata"]
    city = {
        "type": "CityJSON",
        "version": "2.0",
        "transform": header["transform"],
        "metadata": {
            "identifier": f"{metadata['citymodelIdentifier']}-excerpt-{TARGET}",
            "referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/7415",
            "title": f"{metadata['datasetTitle']}: excerpt round {TARGET} ({EXCERPT_RADIUS_M:g} m)",
            "referenceDate": metadata["datasetReferenceDate"],
            "pointOfContact": {
                "contactName": "3D geoinformation group, TU Delft (3D BAG, CC-BY 4.0)",
                "emailAddress": metadata["datasetPointOfContact"]["emailAddress"],
                "website": metadata["datasetPointOfContact"]["website"],
            },
        },
        "CityObjects": objects,
        "vertices": vertices,
    }
    HERE.mkdir(exist_ok=True)
    (HERE / "city.json").write_text(json.dumps(city, separators=(",", ":")) + "\n", encoding="utf-8")
    buildings = [o for o in objects.values() if o["type"] == "Building"]
    print(f"wrote {HERE / 'city.json'}: {len(buildings)} buildings, {len(vertices)} vertices")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
