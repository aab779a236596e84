"""The 3-D view of a survey: ``scene.glb`` (trimesh) and a self-contained ``viewer.html`` (three.js).

Reads surveys and run folders as files and imports ``missions`` only (never the planner or the
executor); ``archcapture plan`` hands it the planner's geometry as ``ViewInput``.
"""

from viewer.glb import build_scene, write_glb
from viewer.inputs import Coverage, Solid, ViewInput
from viewer.page import write_page
from viewer.view import view_folder, write_planned_view, write_run_view

__all__ = [
    "Coverage",
    "Solid",
    "ViewInput",
    "build_scene",
    "view_folder",
    "write_glb",
    "write_page",
    "write_planned_view",
    "write_run_view",
]
