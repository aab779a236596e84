"""Each package's public names are pinned: a rename or a lost export is a deliberate, visible change."""

from __future__ import annotations

import importlib

import pytest

PUBLIC = {
    "missions.site": [
        "CAMERA_PRESETS",
        "DEFAULT_LEVEL_HEIGHT_M",
        "CameraPreset",
        "CameraSpec",
        "DemGrid",
        "Feature",
        "FeatureCollection",
        "GeoJSONFile",
        "LatLon",
        "LineStringGeometry",
        "MultiPolygonGeometry",
        "Origin",
        "PointGeometry",
        "PolygonGeometry",
        "SiteFile",
        "SiteGeometry",
        "SitePart",
        "TargetFilter",
        "TileBuilding",
        "TileGeometry",
        "check_building_limits",
        "feature_heights",
        "format_validation_error",
        "load_geojson",
        "load_site",
        "read_site",
        "read_structured",
        "read_tile",
    ],
    "missions.io": ["load_survey", "looks_like_survey", "save_survey", "survey_from_data"],
    "missions.split": [
        "ROUTE_SIMPLIFY_M",
        "estimate_flight_time_s",
        "estimate_remaining_time_s",
        "leg_time_s",
        "mission_flight",
        "move_time_s",
        "split_survey",
    ],
    "missions.safety": [
        "FlightCheck",
        "Leg",
        "Violation",
        "assert_flight_safe",
        "check_flight",
        "check_flights",
        "flight_legs",
        "keepout_at",
    ],
    "missions.export": [
        "OutputFiles",
        "flights_geojson",
        "mission_geojson",
        "plan_document",
        "plan_items",
        "survey_kml",
        "wpl_text",
        "write_geojson",
        "write_kml",
        "write_outputs",
        "write_plan",
        "write_wpl",
    ],
    "missions.mavlink_items": ["Command", "Frame", "RawItem", "count_items", "flight_items"],
    "missions.errors": [
        "ArchcaptureError",
        "FlightError",
        "InputError",
        "PlanningError",
        "SafetyError",
        "SiteError",
        "SplitError",
        "SurveyFileError",
    ],
    "planning.scene": ["Level", "Obstacle", "Scene", "load_scene", "model_levels", "model_obstacles"],
    "planning.sitemodel": [
        "CELL_M",
        "HEIGHT_STEP_M",
        "Raster",
        "SMEAR_M",
        "SiteModel",
        "Solid",
        "TERRAIN_STEP_M",
        "build_site_model",
        "prism",
        "ring_ground",
        "smear_m",
    ],
    "planning.tile": ["Tile", "build_tile", "neighbourhood_model", "tile_scene"],
    "district.runner": ["DistrictOptions", "DistrictRun", "building_dir", "input_key", "run_district"],
    "district.work": ["BuildingResult", "WorkOrder", "plan_building"],
    "district.summary": [
        "SWAP_MIN",
        "TRANSIT_KM_H",
        "WORKDAY_H",
        "nearest_neighbour_order",
        "totals",
        "write_district_json",
        "write_summary",
    ],
    "district.cli": ["KILL_ENV", "run"],
    "planning.freespace": [
        "FreeSpace",
        "Tour",
        "free_candidates",
        "free_space",
        "free_view_depths",
        "normal_depths",
        "shrunk_note",
        "tour_through",
        "tours",
    ],
    "planning.shortfall": ["REASONS", "Shortfall", "shortfall"],
    "viewer": [
        "Coverage",
        "Solid",
        "ViewInput",
        "build_scene",
        "view_folder",
        "write_glb",
        "write_page",
        "write_planned_view",
        "write_run_view",
    ],
    "viewer.glb": [
        "FLIGHT_COLOURS",
        "GROUPS",
        "ROOT",
        "build_scene",
        "coverage_colours",
        "flight_segments",
        "frustum_matrix",
        "line_path",
        "linear_rgba",
        "node_name",
        "vertex_painted",
        "write_glb",
    ],
    "dataset": [
        "DatasetReport",
        "MatchResult",
        "build_dataset",
        "match_images",
        "read_geotags",
    ],
    "reconstruction": [
        "CheckOptions",
        "ExecutionError",
        "GnssError",
        "GroundTruth",
        "Lighting",
        "MappingFigures",
        "PhotoPose",
        "ReconstructionReport",
        "load_truth",
        "reconstruct_poses",
        "reconstruct_survey",
        "survey_poses",
    ],
}


# Other areas' packages: these names must stay (others may be added by their owners).
KEPT = {
    "missions": [
        "ArchcaptureError",
        "Camera",
        "DroneLimits",
        "Flight",
        "FlightError",
        "FlightItem",
        "FlightItemKind",
        "GeoPoint",
        "Geotag",
        "InputError",
        "ItemKind",
        "Mission",
        "MissionItem",
        "MissionKind",
        "MissionStats",
        "PlanSettings",
        "PlanningError",
        "Polygon2D",
        "SCHEMA_VERSION",
        "SafetyError",
        "SiteError",
        "SplitError",
        "Survey",
        "SurveyFileError",
        "TakeoffPoint",
    ],
    "planning": ["plan_details", "plan_survey"],
    "executor": [
        "ExecutorSettings",
        "FlightOptions",
        "FlightRunner",
        "Geotag",
        "Journal",
        "Phase",
        "RunSummary",
        "Session",
        "SurveyRunner",
        "export_all",
        "fly",
        "load_settings",
        "load_survey",
        "resume_survey",
        "run_survey",
        "select_phase",
    ],
    "archcapture.cli": ["build_parser", "main"],
}


@pytest.mark.parametrize("module_name", sorted(KEPT))
def test_package_names_kept(module_name: str) -> None:
    module = importlib.import_module(module_name)
    missing = sorted(set(KEPT[module_name]) - set(module.__all__))
    assert not missing, f"{module_name} lost {missing}"
    for name in module.__all__:
        assert hasattr(module, name), f"{module_name}.{name} is listed but missing"


def test_every_command_is_there_with_help() -> None:
    from archcapture.cli import build_parser

    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    assert set(commands) >= {
        "plan",
        "fly",
        "serve",
        "sim",
        "demo",
        "schema",
        "export",
        "check",
        "dataset",
        "reconstruct",
    }
    for name in ("plan", "schema", "export", "check", "dataset", "reconstruct"):
        assert commands[name].format_help().count("\n") > 3


@pytest.mark.parametrize("module_name", sorted(PUBLIC))
def test_public_names(module_name: str) -> None:
    module = importlib.import_module(module_name)
    assert sorted(module.__all__) == sorted(PUBLIC[module_name])
    for name in module.__all__:
        assert hasattr(module, name), f"{module_name}.{name} is listed but missing"


def test_missions_package_exports_the_model() -> None:
    import missions
    from missions import model

    assert set(model.__all__) - {"XY"} <= set(missions.__all__)


def test_dataset_and_reconstruction_import_neither_executor_nor_simulator() -> None:
    """They read run folders as files: the executor and the simulator are not theirs to import."""
    import subprocess
    import sys

    code = (
        "import sys, dataset, dataset.cli, reconstruction, reconstruction.cli, reconstruction.sfm, "
        "reconstruction.render\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('executor', 'simulator')]\nassert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_missions_imports_no_other_package() -> None:
    """missions is the contract: it must load without planning, executor or simulator."""
    import subprocess
    import sys

    code = (
        "import sys, missions, missions.site, missions.io, missions.split, missions.safety, missions.export, "
        "missions.cli\nbad = [m for m in sys.modules if m.split('.')[0] in ('planning', 'executor', 'simulator')]"
        "\nassert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_viewer_imports_missions_only_and_planning_not_the_viewer() -> None:
    """viewer reads files and imports missions only; planning never imports the viewer."""
    import subprocess
    import sys

    checks = {
        "viewer, viewer.cli, viewer.run, viewer.view": ("planning", "executor", "simulator"),
        "planning, planning.cli, planning.report, planning.plotting": ("viewer", "executor", "simulator"),
    }
    for modules, banned in checks.items():
        found = f"[m for m in sys.modules if m.split('.')[0] in {banned!r}]"
        code = f"import sys, {modules}\nbad = {found}\nassert not bad, bad"
        subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
