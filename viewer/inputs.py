"""What the 3-D view is made of: the survey, the solids around it, and the coverage per patch.

The viewer imports ``missions`` only, so the caller (the ``archcapture`` CLI, which may import
every package) hands the planner's geometry over in these plain types.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import trimesh

from missions.model import Survey
from missions.site import SitePart

__all__ = ["Coverage", "Solid", "Unobservable", "ViewInput"]

FloatArray = npt.NDArray[np.float64]


Solid = SitePart  # a level or an obstacle: missions' footprint extruded between two heights


@dataclass(frozen=True)
class Coverage:
    """Surface patches and how many photos see each (from the independent 3-D check)."""

    centres: FloatArray  # (N, 3) local metres
    normals: FloatArray  # (N, 3) unit outward normals
    views: npt.NDArray[np.int64]  # (N,)
    k: int  # views wanted of every patch
    patch_size_m: float = 1.0


@dataclass(frozen=True)
class Unobservable:
    """Wall patches no safe place can see (the planner's bound: no camera fits in front of them).

    They are not counted in the coverage (a light well, a notch, a slot); the view marks them
    in their own colour so they are not mistaken for wall the plan merely missed.
    """

    centres: FloatArray  # (M, 3) local metres
    normals: FloatArray  # (M, 3) unit outward normals
    patch_size_m: float = 1.0


@dataclass(frozen=True)
class ViewInput:
    """Everything one planned survey's 3-D view shows."""

    survey: Survey
    building: tuple[Solid, ...] = ()
    obstacles: tuple[Solid, ...] = ()
    building_mesh: trimesh.Trimesh | None = None
    site_mesh: trimesh.Trimesh | None = None
    coverage: tuple[Coverage, ...] = field(default=())
    unobservable: tuple[Unobservable, ...] = field(default=())
