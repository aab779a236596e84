"""What makes the check realistic: true poses apart from the planned ones, GNSS-like priors, the look.

A real survey's photos are taken where the vehicle really was (off its plan by the controller's
error, the wind, the GNSS it flies by), and tagged with where its GNSS *thinks* it was. An honest
check keeps three sets of poses apart:

* **true poses**, where the photos are rendered from and the camera error is measured against:
  the simulator's truth log of a run, else the planned (or tagged) pose plus an execution error;
* **priors**, what SfM is told (pairing, the mapper's prior, the alignment): the tags with
  GNSS-like noise added, independent of the execution error;
* the **planned poses**, only a starting point.

``CheckOptions`` holds every knob with the defaults the issue asks for (execution error ~0.7 m
horizontal, 0.5 m vertical, 1.5 deg in yaw and pitch; GNSS 1.5 m horizontal, 3 m vertical; an RTK
preset of 3 cm / 5 cm), seeded so a check can be repeated; ``CheckOptions.ideal()`` is the old
mode (photos at the planned poses, exact priors, flat light, no noise).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt

from dataset.journal import read_geotags
from missions.errors import SurveyFileError
from missions.geodesy import LocalFrame
from missions.model import Survey
from reconstruction.render import Lighting, PhotoPose

__all__ = [
    "PRIOR_MODES",
    "RTK_SIGMA_M",
    "TRUTH_LOG_NAME",
    "CheckOptions",
    "ExecutionError",
    "GnssError",
    "execution_poses",
    "find_truth_log",
    "gnss_priors",
    "run_poses",
    "truth_log_poses",
]

FloatArray = npt.NDArray[np.float64]

TRUTH_LOG_NAME = "simulator-truth.jsonl"
PRIOR_MODES = ("mapper", "none", "both")
RTK_SIGMA_M = (0.03, 0.05)  # an RTK fix: a few centimetres horizontal, a little more vertical


@dataclass(frozen=True)
class ExecutionError:
    """How far a photo is really taken from where it was meant to be (1-sigma, Gaussian per axis)."""

    horizontal_m: float = 0.7
    vertical_m: float = 0.5
    yaw_deg: float = 1.5
    pitch_deg: float = 1.5


@dataclass(frozen=True)
class GnssError:
    """The position prior's error against the true position (1-sigma, Gaussian per axis)."""

    horizontal_m: float = 1.5
    vertical_m: float = 3.0

    @property
    def prior_stddev_m(self) -> float:
        """One standard deviation for the mapper's isotropic prior: the larger axis (never tighter
        than the truth), at least 1 cm."""
        return max(0.01, self.horizontal_m, self.vertical_m)


@dataclass(frozen=True)
class CheckOptions:
    """Every choice of one reconstruction check (realistic by default)."""

    ideal: bool = False
    execution: ExecutionError = field(default_factory=ExecutionError)
    gnss: GnssError = field(default_factory=GnssError)
    priors: str = "mapper"  # mapper: priors in the mapper; none: pairing and alignment only; both
    texture: str = "noise"  # noise, or windows (a repeating facade)
    lighting: Lighting = field(default_factory=Lighting)
    sensor_noise_dn: float = 2.0  # Gaussian read noise, 8-bit levels
    seed: int = 0

    @staticmethod
    def ideal_mode(**changes: object) -> CheckOptions:
        """The old check: photos at the poses given, exact priors, flat light, no sensor noise."""
        base = CheckOptions(
            ideal=True,
            execution=ExecutionError(0.0, 0.0, 0.0, 0.0),
            gnss=GnssError(0.0, 0.0),
            lighting=Lighting(sun=False),
            sensor_noise_dn=0.0,
        )
        return replace(base, **changes)  # type: ignore[arg-type]

    @property
    def prior_modes(self) -> tuple[str, ...]:
        """The mappings to run: ("mapper",), ("none",) or both."""
        return ("mapper", "none") if self.priors == "both" else (self.priors,)


def execution_poses(poses: list[PhotoPose], error: ExecutionError, seed: int) -> list[PhotoPose]:
    """``poses`` moved and turned by a seeded execution error (the true poses of a simulated flight).

    >>> p = [PhotoPose("a", np.zeros(3), 10.0, -20.0)]
    >>> q = execution_poses(p, ExecutionError(), 1)[0]
    >>> bool(np.any(q.position != 0)), q.name, execution_poses(p, ExecutionError(), 1)[0] == q
    (True, 'a', True)
    """
    rng = np.random.default_rng([seed, 1])
    out = []
    for pose in poses:
        dx, dy = rng.normal(0.0, error.horizontal_m, 2) if error.horizontal_m > 0 else (0.0, 0.0)
        dz = rng.normal(0.0, error.vertical_m) if error.vertical_m > 0 else 0.0
        dyaw = rng.normal(0.0, error.yaw_deg) if error.yaw_deg > 0 else 0.0
        dpitch = rng.normal(0.0, error.pitch_deg) if error.pitch_deg > 0 else 0.0
        out.append(
            PhotoPose(
                pose.name,
                pose.position + np.array([dx, dy, dz]),
                (pose.heading_deg + dyaw) % 360.0,
                float(np.clip(pose.pitch_deg + dpitch, -90.0, 90.0)),
                pose.roll_deg,
            )
        )
    return out


def gnss_priors(positions: FloatArray, error: GnssError, seed: int) -> FloatArray:
    """``positions`` (N, 3) with seeded GNSS-like noise: what the geotags would say."""
    rng = np.random.default_rng([seed, 2])
    noise = np.zeros_like(positions, dtype=float)
    if error.horizontal_m > 0:
        noise[:, :2] = rng.normal(0.0, error.horizontal_m, (len(positions), 2))
    if error.vertical_m > 0:
        noise[:, 2] = rng.normal(0.0, error.vertical_m, len(positions))
    return np.asarray(np.asarray(positions, dtype=float) + noise, dtype=np.float64)


def run_poses(run_dir: Path) -> list[PhotoPose]:
    """The flown photo poses of a run, as its geotags recorded them (local frame, camera angles)."""
    poses = []
    for tag in read_geotags(run_dir):
        if tag.x_m is None or tag.y_m is None or tag.z_m is None:
            raise SurveyFileError(f"geotag {tag.photo_id} has no local position", source=str(run_dir))
        poses.append(
            PhotoPose(
                f"{Path(tag.file_name).stem}.jpg",
                np.array([tag.x_m, tag.y_m, tag.z_m], dtype=float),
                tag.camera_yaw_deg,
                tag.camera_pitch_deg,
                tag.camera_roll_deg,
            )
        )
    return poses


def find_truth_log(run_dir: Path) -> Path | None:
    """The simulator's truth log of a run: in the run folder, or beside it (the demo's layout)."""
    for candidate in (run_dir / TRUTH_LOG_NAME, run_dir.parent / TRUTH_LOG_NAME):
        if candidate.is_file():
            return candidate
    return None


def _captures(path: Path) -> dict[str, dict[str, float]]:
    """The capture records of a truth log by file stem (a torn last line is skipped)."""
    out: dict[str, dict[str, float]] = {}
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise SurveyFileError(f"unreadable truth log: {exc}", source=str(path)) from exc
    for number, line in enumerate(lines, 1):
        try:
            record = json.loads(line)
        except json.JSONDecodeError as exc:
            if number == len(lines):
                break  # the simulator was stopped mid-line
            raise SurveyFileError(f"line {number} is not JSON: {exc.msg}", source=str(path)) from exc
        if isinstance(record, dict) and record.get("event") == "capture" and record.get("file"):
            out[Path(str(record["file"])).stem] = record
    return out


def truth_log_poses(survey: Survey, tagged: list[PhotoPose], path: Path) -> list[PhotoPose]:
    """The true pose of every tagged photo from the simulator's truth log (matched by file name).

    The truth log has the vehicle's true latitude, longitude and height above home, and the camera's
    true yaw and pitch; its local position is taken in the survey's frame, as the executor's own.
    """
    captures = _captures(path)
    frame = LocalFrame(survey.origin.latitude_deg, survey.origin.longitude_deg, survey.origin.altitude_amsl_m)
    out = []
    for pose in tagged:
        record = captures.get(Path(pose.name).stem)
        if record is None:
            raise SurveyFileError(f"no capture record for photo {pose.name}", source=str(path))
        try:
            x, y = frame.to_local(float(record["lat"]), float(record["lon"]))
            z = float(record["rel_alt"]) + survey.takeoff.z_m
            yaw, pitch = float(record["camera_yaw"]), float(record["gimbal_pitch"])
        except (KeyError, TypeError, ValueError) as exc:
            raise SurveyFileError(
                f"capture of {pose.name} lacks a true pose field", source=str(path)
            ) from exc
        if not all(math.isfinite(v) for v in (x, y, z, yaw, pitch)):
            raise SurveyFileError(f"capture of {pose.name} has a non-finite true pose", source=str(path))
        out.append(PhotoPose(pose.name, np.array([x, y, z], dtype=float), yaw % 360.0, pitch, 0.0))
    return out
