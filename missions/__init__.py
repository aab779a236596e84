"""The survey and mission model: the contract planning writes and the executor reads.

Imports nothing of ``planning``, ``executor`` or ``simulator``.
"""

from missions.errors import (
    ArchcaptureError,
    FlightError,
    InputError,
    PlanningError,
    SafetyError,
    SiteError,
    SplitError,
    SurveyFileError,
)
from missions.geotag import Geotag
from missions.model import (
    SCHEMA_VERSION,
    Camera,
    DroneLimits,
    Flight,
    FlightItem,
    FlightItemKind,
    GeoPoint,
    ItemKind,
    Mission,
    MissionItem,
    MissionKind,
    MissionStats,
    PlanSettings,
    Polygon2D,
    Survey,
    TakeoffPoint,
)

__all__ = [
    "SCHEMA_VERSION",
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
    "SafetyError",
    "SiteError",
    "SplitError",
    "Survey",
    "SurveyFileError",
    "TakeoffPoint",
]
