"""Render the photos a survey takes of the ground truth: pyrender on OSMesa (CPU), textured, flat-shaded.

Why pyrender + OSMesa: measured on the 2 shared cores, it draws a 1200 x 800 textured view
of a site in 0.05-0.1 s, against 1-1.5 s for an Embree ray caster with per-pixel texture
lookups in numpy (docs/reconstruction.md). Flat shading (texture colour, no lights) keeps the
images independent of the view direction, as a matte facade under overcast light looks.

Poses follow the survey model: position in the local ENU frame, compass heading of the camera
(0 north, clockwise), gimbal pitch (0 horizontal, -90 nadir) and roll. COLMAP's camera frame
(x right, y down, z forward) is what :func:`cam_from_world` returns; OpenGL's (z backward, y up)
is used only inside :class:`Renderer`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt

from missions.model import Camera
from reconstruction.texture import part_trimesh, texture_mesh
from reconstruction.truth import GroundTruth, concatenate

__all__ = [
    "BUILDING_PX_PER_M",
    "GROUND_PX_PER_M",
    "Intrinsics",
    "PhotoPose",
    "Renderer",
    "cam_from_world",
    "intrinsics_for",
]

FloatArray = npt.NDArray[np.float64]

BUILDING_PX_PER_M = 100.0  # texels per metre on the building and obstacles: the photos' 1 cm pixels at 8 m
BUILDING_TILE_M = 4.0
GROUND_PX_PER_M = 25.0  # the ground is seen from farther and matters less
GROUND_TILE_M = 20.0
Z_NEAR_M = 0.3
Z_FAR_M = 400.0


@dataclass(frozen=True)
class PhotoPose:
    """Where a photo is taken from and where it looks (survey conventions)."""

    name: str
    position: FloatArray  # (3,) local ENU metres
    heading_deg: float
    pitch_deg: float
    roll_deg: float = 0.0


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera without distortion (a rendered image has none)."""

    width_px: int
    height_px: int
    fx: float
    fy: float
    cx: float
    cy: float


def intrinsics_for(camera: Camera, width_px: int) -> Intrinsics:
    """The pinhole of ``camera`` scaled to ``width_px``, height from the field-of-view ratio.

    >>> from missions.model import Camera
    >>> k = intrinsics_for(Camera(hfov_deg=90.0, vfov_deg=60.0), 1000)
    >>> k.width_px, k.height_px, round(k.fx, 1), round(k.fy, 1)
    (1000, 577, 500.0, 500.0)
    """
    fx = width_px / 2 / math.tan(math.radians(camera.hfov_deg) / 2)
    height = round(2 * fx * math.tan(math.radians(camera.vfov_deg) / 2))
    return Intrinsics(width_px, height, fx, fx, width_px / 2, height / 2)


def _axes(pose: PhotoPose) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(right, down, forward) unit vectors of the camera in the local ENU frame."""
    h, p, r = (math.radians(a) for a in (pose.heading_deg, pose.pitch_deg, pose.roll_deg))
    forward = np.array([math.sin(h) * math.cos(p), math.cos(h) * math.cos(p), math.sin(p)])
    right0 = np.array([math.cos(h), -math.sin(h), 0.0])
    up0 = np.cross(right0, forward)
    right = math.cos(r) * right0 - math.sin(r) * up0  # roll: positive turns the image clockwise
    up = np.cross(right, forward)
    return right, -up, forward


def cam_from_world(pose: PhotoPose) -> tuple[FloatArray, FloatArray]:
    """COLMAP's (R, t) with x_cam = R x_world + t.

    >>> pose = PhotoPose("a", np.array([0.0, -10.0, 2.0]), heading_deg=0.0, pitch_deg=0.0)
    >>> R, t = cam_from_world(pose)
    >>> np.round(R @ np.array([0.0, 0.0, 2.0]) + t, 6).tolist()  # a point 10 m north, ahead on the axis
    [0.0, 0.0, 10.0]
    """
    right, down, forward = _axes(pose)
    rotation = np.vstack([right, down, forward])
    return rotation, -rotation @ pose.position


def _gl_pose(pose: PhotoPose) -> FloatArray:
    """The camera-to-world matrix pyrender expects (camera looks along its -z, y up)."""
    right, down, forward = _axes(pose)
    matrix = np.eye(4)
    matrix[:3, 0], matrix[:3, 1], matrix[:3, 2], matrix[:3, 3] = right, -down, -forward, pose.position
    return matrix


class Renderer:
    """An offscreen renderer of one ground truth; a context manager (it holds an OSMesa context)."""

    def __init__(self, truth: GroundTruth, intrinsics: Intrinsics, *, seed: int = 0) -> None:
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
        import pyrender  # after PYOPENGL_PLATFORM: it picks the GL platform on import

        self._pyrender: Any = pyrender
        self.intrinsics = intrinsics
        self.scene = pyrender.Scene(bg_color=[0.55, 0.7, 0.9, 1.0], ambient_light=[1.0, 1.0, 1.0])
        solids = [truth.building, *truth.obstacles]
        textured = [(concatenate(solids), BUILDING_PX_PER_M, BUILDING_TILE_M)]
        textured.append((truth.ground, GROUND_PX_PER_M, GROUND_TILE_M))
        for index, (mesh, density, tile_m) in enumerate(textured):
            for part in texture_mesh(mesh, px_per_m=density, tile_m=tile_m, seed=seed * 1000 + index):
                self.scene.add(pyrender.Mesh.from_trimesh(part_trimesh(part), smooth=False))
        k = intrinsics
        self._camera = pyrender.IntrinsicsCamera(k.fx, k.fy, k.cx, k.cy, znear=Z_NEAR_M, zfar=Z_FAR_M)
        self._camera_node = self.scene.add(self._camera, pose=np.eye(4))
        self._renderer = pyrender.OffscreenRenderer(k.width_px, k.height_px)

    def render(self, pose: PhotoPose) -> npt.NDArray[np.uint8]:
        """The (H, W, 3) RGB photo taken from ``pose``."""
        self.scene.set_pose(self._camera_node, _gl_pose(pose))
        flags = self._pyrender.RenderFlags.FLAT | self._pyrender.RenderFlags.SKIP_CULL_FACES
        color, _ = self._renderer.render(self.scene, flags=flags)
        return np.asarray(color, dtype=np.uint8)

    def render_all(self, poses: Sequence[PhotoPose]) -> Iterator[tuple[PhotoPose, npt.NDArray[np.uint8]]]:
        """Each pose with its photo, in order."""
        for pose in poses:
            yield pose, self.render(pose)

    def close(self) -> None:
        """Release the OSMesa context."""
        self._renderer.delete()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
