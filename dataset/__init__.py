"""The hand-over from a flown run to a reconstruction tool: images matched, tagged, ODM/COLMAP files.

Reads the run's journal as a file (``dataset.journal``), never through the executor's code.
"""

from dataset.handover import build_dataset
from dataset.journal import read_geotags
from dataset.matching import MatchResult, match_images
from dataset.report import DatasetReport

__all__ = ["DatasetReport", "MatchResult", "build_dataset", "match_images", "read_geotags"]
