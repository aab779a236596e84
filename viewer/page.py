"""``viewer.html``: one self-contained page showing ``scene.glb`` with three.js, fetching nothing.

three.js (vendored from npm in ``viewer/vendor/three``) goes into the page as ``data:`` URLs in an
import map, and the GLB as base64, so the page works from a file, offline, and when mailed on.
The page's own code is ``viewer/app.js``; ``window.archcapture`` exposes its scene for tests.
"""

from __future__ import annotations

import base64
import html
import json
from importlib import resources
from pathlib import Path

__all__ = ["THREE_VERSION", "page_html", "write_page"]

THREE_VERSION = "0.169.0"
# import-map name -> vendored file; GLTFLoader's relative import is rewritten to the map's name
MODULES = {
    "three": "three.module.min.js",
    "three/addons/utils/BufferGeometryUtils.js": "BufferGeometryUtils.js",
    "three/addons/loaders/GLTFLoader.js": "GLTFLoader.js",
    "three/addons/controls/OrbitControls.js": "OrbitControls.js",
}
RELATIVE_IMPORT = ("'../utils/BufferGeometryUtils.js'", "'three/addons/utils/BufferGeometryUtils.js'")


def _vendored(name: str) -> str:
    return resources.files("viewer").joinpath("vendor", "three", name).read_text(encoding="utf-8")


def _data_url(source: str) -> str:
    return "data:text/javascript;base64," + base64.b64encode(source.encode("utf-8")).decode("ascii")


def _import_map() -> str:
    imports = {}
    for name, file in MODULES.items():
        imports[name] = _data_url(_vendored(file).replace(*RELATIVE_IMPORT))
    return json.dumps({"imports": imports})


STYLE = """
html, body { margin: 0; height: 100%; overflow: hidden; font: 13px/1.35 system-ui, sans-serif;
  background: #f4f5f7; }
#view { position: absolute; inset: 0; }
#panel { position: absolute; top: 8px; left: 8px; background: rgba(255,255,255,.92); padding: 8px 10px;
  border-radius: 6px; box-shadow: 0 1px 4px rgba(0,0,0,.2); max-height: calc(100% - 32px); overflow: auto; }
#panel h1 { font-size: 14px; margin: 0 0 6px; }
#panel label { display: block; white-space: nowrap; }
#panel fieldset { border: 0; padding: 0; margin: 6px 0 0; }
#panel legend { font-weight: 600; padding: 0; }
#info { position: absolute; bottom: 8px; left: 8px; background: rgba(255,255,255,.95); padding: 8px 10px;
  border-radius: 6px; box-shadow: 0 1px 4px rgba(0,0,0,.2); min-width: 220px; white-space: pre; }
#info:empty { display: none; }
#legend { position: absolute; top: 8px; right: 8px; background: rgba(255,255,255,.92); padding: 8px 10px;
  border-radius: 6px; box-shadow: 0 1px 4px rgba(0,0,0,.2); }
.swatch { display: inline-block; width: 12px; height: 12px; margin-right: 4px; vertical-align: -2px; }
"""


def page_html(glb: bytes, title: str) -> str:
    """The page for the GLB bytes ``glb``."""
    app = resources.files("viewer").joinpath("app.js").read_text(encoding="utf-8")
    return "\n".join(
        [
            "<!doctype html>",
            '<html lang="en"><head><meta charset="utf-8">',
            f"<title>{html.escape(title)}</title>",
            f'<meta name="generator" content="archcapture viewer, three.js {THREE_VERSION}">',
            f"<style>{STYLE}</style>",
            f'<script type="importmap">{_import_map()}</script>',
            "</head><body>",
            '<div id="view"></div>',
            f'<div id="panel"><h1>{html.escape(title)}</h1><div id="toggles"></div></div>',
            '<div id="legend"></div><div id="info"></div>',
            '<script id="scene-glb" type="application/octet-stream">'
            + base64.b64encode(glb).decode("ascii")
            + "</script>",
            f'<script type="module">\n{app}\n</script>',
            "</body></html>",
            "",
        ]
    )


def write_page(glb_path: str | Path, page_path: str | Path, title: str) -> Path:
    """Write the page for the GLB file at ``glb_path`` (atomically)."""
    page_path = Path(page_path)
    tmp = page_path.with_name(page_path.name + ".tmp")
    tmp.write_text(page_html(Path(glb_path).read_bytes(), title), encoding="utf-8")
    tmp.replace(page_path)
    return page_path
