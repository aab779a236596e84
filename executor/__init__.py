"""The flight executor: flies a planned survey through MAVSDK (PX4), battery after battery, and logs geotags.

Public API for scripted runs (see ``docs/executor.md``)::

    from executor import run_survey, resume_survey, fly, SurveyRunner, Session

Layout: ``link`` (mavsdk connection, telemetry cache), ``preflight``, ``upload``, ``flight`` (one
battery's state machine), ``survey_run`` (flight after flight, swaps, resume), ``abort`` (safe
way home), ``geotags``, ``journal`` (SQLite WAL), ``control`` (command hub, control socket),
``mqtt``, ``messages``, ``console``, ``settings``, ``daemon`` (``serve``), ``api``.
"""

from executor.api import Session, fly, resume_survey, run_survey
from executor.flight import FlightOptions, FlightRunner, Phase, select_phase
from executor.geotags import export_all
from executor.journal import Journal
from executor.settings import ExecutorSettings, load_settings
from executor.survey_run import RunSummary, SurveyRunner, load_survey
from missions.geotag import Geotag

__all__ = [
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
]
