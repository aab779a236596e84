"""Render the photos a survey takes of the ground truth: moderngl on a headless EGL context (CPU).

Why moderngl: it is maintained, its wheels bring their own GL loader (glcontext), and on a
machine without a GPU its EGL backend runs on Mesa's llvmpipe (Debian's libegl1, libegl-mesa0
and libgl1-mesa-dri), surfaceless, no display: measured on the 2 shared cores it draws a
1200 x 800 textured, sunlit view in 0.14-0.36 s (docs/reconstruction.md), against 1-1.5 s for
an Embree ray caster with per-pixel texture lookups in numpy. (pyrender, used before, is unmaintained and
pins a PyOpenGL whose OSMesa binding cannot render offscreen.)

Two looks (``Lighting``): ``flat`` (texture colour only, as a matte facade under overcast light:
the ideal mode) and ``sun``, Lambert shading under a directional sun plus ambient light, each
face lit on the side the camera sees; sensor noise is added by the caller (``add_sensor_noise``).

Poses follow the survey model: position in the local ENU frame, compass heading of the camera
(0 north, clockwise), gimbal pitch (0 horizontal, -90 nadir) and roll. COLMAP's camera frame
(x right, y down, z forward) is what :func:`cam_from_world` returns; OpenGL's (z backward, y up)
is used only inside :class:`Renderer`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt
import trimesh

from missions.errors import ArchcaptureError
from missions.model import Camera
from reconstruction.texture import TexturedPart, texture_mesh
from reconstruction.truth import GroundTruth, concatenate

__all__ = [
    "BUILDING_PX_PER_M",
    "GROUND_PX_PER_M",
    "Intrinsics",
    "Lighting",
    "PhotoPose",
    "RenderError",
    "Renderer",
    "TextureCache",
    "add_sensor_noise",
    "cam_from_world",
    "intrinsics_for",
]

FloatArray = npt.NDArray[np.float64]

BUILDING_PX_PER_M = 100.0  # texels per metre on the building and obstacles: the photos' 1 cm pixels at 8 m
BUILDING_TILE_M = 4.0
GROUND_PX_PER_M = 25.0  # the ground is seen from farther and matters less
GROUND_TILE_M = 20.0
# Trees and neighbours farther than this from the building's bounding box are seen from tens of
# metres (a photo's pixel covers ~4 cm at 30 m) and get the ground's texel density: at the
# building's, a city block of neighbours (Kamppi: 28 buildings round a 300 m square) needed
# 24 GB of atlases and the machine killed the check.
NEAR_M = 20.0
Z_NEAR_M = 0.3
Z_FAR_M = 400.0
SKY_RGB = (0.55, 0.7, 0.9)


class RenderError(ArchcaptureError):
    """No headless OpenGL context could be made (a missing system library, not bad input): exit 1."""


@dataclass(frozen=True)
class Lighting:
    """How the scene is lit: ``sun`` False is flat (texture colour only), else Lambert + ambient.

    The defaults: a sun from the south-east 40 degrees high, 45 % ambient (sky light), so a face
    turned away from the sun keeps 45 % of its brightness and one facing it gets all of it.
    """

    sun: bool = True
    azimuth_deg: float = 135.0  # compass direction the sun is in
    elevation_deg: float = 40.0
    ambient: float = 0.45
    diffuse: float = 0.55

    @property
    def towards_sun(self) -> FloatArray:
        """Unit vector from the scene to the sun (local ENU)."""
        a, e = math.radians(self.azimuth_deg), math.radians(self.elevation_deg)
        return np.array([math.sin(a) * math.cos(e), math.cos(a) * math.cos(e), math.sin(e)])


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
    """The camera-to-world matrix of OpenGL's convention (camera looks along its -z, y up)."""
    right, down, forward = _axes(pose)
    matrix = np.eye(4)
    matrix[:3, 0], matrix[:3, 1], matrix[:3, 2], matrix[:3, 3] = right, -down, -forward, pose.position
    return matrix


def _projection(k: Intrinsics) -> FloatArray:
    """OpenGL's clip-from-camera matrix of the pinhole ``k`` (image row 0 at the top after a flip)."""
    n, f = Z_NEAR_M, Z_FAR_M
    return np.array(
        [
            [2 * k.fx / k.width_px, 0.0, 1 - 2 * k.cx / k.width_px, 0.0],
            [0.0, 2 * k.fy / k.height_px, 2 * k.cy / k.height_px - 1, 0.0],
            [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )


def add_sensor_noise(photo: npt.NDArray[np.uint8], sigma_dn: float, seed: int) -> npt.NDArray[np.uint8]:
    """``photo`` with Gaussian read noise of ``sigma_dn`` (8-bit levels) added, seeded, clipped.

    >>> flat = np.full((4, 4, 3), 100, np.uint8)
    >>> noisy = add_sensor_noise(flat, 2.0, 1)
    >>> bool((noisy != flat).any()), bool((add_sensor_noise(flat, 2.0, 1) == noisy).all())
    (True, True)
    """
    if sigma_dn <= 0:
        return photo
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal(photo.shape, dtype=np.float32) * np.float32(sigma_dn)
    return np.asarray(np.clip(photo.astype(np.float32) + noise, 0, 255), dtype=np.uint8)


_VERTEX_SHADER = """
#version 330
uniform mat4 mvp;
in vec3 in_position;
in vec3 in_normal;
in vec2 in_uv;
out vec3 v_world;
out vec3 v_normal;
out vec2 v_uv;
void main() {
    v_world = in_position;
    v_normal = in_normal;
    v_uv = in_uv;
    gl_Position = mvp * vec4(in_position, 1.0);
}
"""

_FRAGMENT_SHADER = """
#version 330
uniform sampler2D atlas;
uniform vec3 eye;
uniform vec3 towards_sun;
uniform float ambient;
uniform float diffuse;
uniform bool lit;
in vec3 v_world;
in vec3 v_normal;
in vec2 v_uv;
out vec4 colour;
void main() {
    vec3 albedo = texture(atlas, v_uv).rgb;
    if (lit) {
        vec3 n = normalize(v_normal);
        if (dot(n, eye - v_world) < 0.0) n = -n;  // the side the camera sees
        albedo *= ambient + diffuse * max(dot(n, towards_sun), 0.0);
    }
    colour = vec4(albedo, 1.0);
}
"""


def _context() -> Any:
    """A headless OpenGL 3.3+ context: EGL on whatever Mesa driver there is (llvmpipe on a CPU)."""
    import moderngl

    try:
        return moderngl.create_context(standalone=True, backend="egl")  # type: ignore[arg-type]  # stub: dict
    except Exception as exc:  # glcontext raises plain Exception/ValueError with the loader's message
        raise RenderError(
            f"no headless OpenGL (EGL) context: {exc}".splitlines()[0]
            + " (install Debian's libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri: make egl)"
        ) from exc


def split_near(
    mesh: trimesh.Trimesh, bounds: FloatArray, reach_m: float
) -> tuple[trimesh.Trimesh | None, trimesh.Trimesh | None]:
    """``mesh``'s faces within ``reach_m`` (horizontally) of the box ``bounds``, and the rest
    (None for an empty side): what is textured at the building's density and what at the ground's."""
    centres = np.asarray(mesh.triangles_center)[:, :2]
    lo, hi = np.asarray(bounds, dtype=float)[0, :2], np.asarray(bounds, dtype=float)[1, :2]
    gap = np.linalg.norm(np.maximum(np.maximum(lo - centres, centres - hi), 0.0), axis=1)
    near = gap <= reach_m

    def part(mask: npt.NDArray[np.bool_]) -> trimesh.Trimesh | None:
        if not mask.any():
            return None
        return trimesh.Trimesh(vertices=mesh.vertices, faces=np.asarray(mesh.faces)[mask], process=False)

    return part(near), part(~near)


TextureCache = dict[tuple[int, float, float, int, bool], tuple[trimesh.Trimesh, list[TexturedPart]]]


def _textured(
    cache: TextureCache | None, mesh: trimesh.Trimesh, density: float, tile_m: float, seed: int, windows: bool
) -> list[TexturedPart]:
    """``texture_mesh``'s parts of ``mesh``, from ``cache`` when it has them (keyed by the mesh
    object, which the entry keeps alive so that its id is never reused)."""
    key = (id(mesh), density, tile_m, seed, windows)
    if cache is not None and key in cache:
        return cache[key][1]
    parts = texture_mesh(mesh, px_per_m=density, tile_m=tile_m, seed=seed, windows=windows)
    if cache is not None:
        cache[key] = (mesh, parts)
    return parts


class Renderer:
    """An offscreen renderer of one ground truth; a context manager (it holds a GL context)."""

    def __init__(
        self,
        truth: GroundTruth,
        intrinsics: Intrinsics,
        *,
        seed: int = 0,
        lighting: Lighting | None = None,
        texture: str = "noise",
        textures: TextureCache | None = None,
    ) -> None:
        """``textures``: a cache the caller keeps to render the same truth again (another plan of the
        same site) without baking its textures again; they depend only on the truth, the seed and
        the texture kind, and took 1.5-4.5 min of each plan's check on Den Haag, Kamppi and Delft."""
        self.intrinsics = intrinsics
        self.lighting = lighting or Lighting(sun=False)
        self._ctx = _context()
        try:
            self._program = self._ctx.program(vertex_shader=_VERTEX_SHADER, fragment_shader=_FRAGMENT_SHADER)
            self._parts: list[tuple[Any, Any, Any]] = []
            # the window facade is the building's; trees, neighbours and terrain keep the noise
            layers = [(truth.building, BUILDING_PX_PER_M, BUILDING_TILE_M, texture == "windows")]
            others = [*truth.obstacles, *truth.surroundings]
            if others:
                near, far = split_near(concatenate(others), truth.building_bounds, NEAR_M)
                layers += [(near, BUILDING_PX_PER_M, BUILDING_TILE_M, False)] if near is not None else []
                layers += [(far, GROUND_PX_PER_M, GROUND_TILE_M, False)] if far is not None else []
            layers.append((truth.ground, GROUND_PX_PER_M, GROUND_TILE_M, False))
            for index, (mesh, density, tile_m, windows) in enumerate(layers):
                parts = _textured(textures, mesh, density, tile_m, seed * 1000 + index, windows)
                self._parts += [self._upload(part) for part in parts]
            k = intrinsics
            self._fbo = self._ctx.simple_framebuffer((k.width_px, k.height_px), components=3)
            self._projection = _projection(k)
            self._set_lighting()
        except Exception:
            self.close()
            raise

    def _upload(self, part: TexturedPart) -> tuple[Any, Any, Any]:
        """A vertex buffer, its vertex array and its mipmapped atlas texture on the GPU context."""
        data = np.hstack([part.vertices, part.normals, part.uv]).astype("f4")
        buffer = self._ctx.buffer(data.tobytes())
        vao = self._ctx.vertex_array(
            self._program, [(buffer, "3f 3f 2f", "in_position", "in_normal", "in_uv")]
        )
        height, width = part.image.shape[:2]
        texture = self._ctx.texture((width, height), 3, np.ascontiguousarray(part.image).tobytes())
        texture.build_mipmaps()
        return buffer, vao, texture

    def _set_lighting(self) -> None:
        light = self.lighting
        self._program["lit"].value = light.sun
        self._program["towards_sun"].value = tuple(float(v) for v in light.towards_sun)
        self._program["ambient"].value = light.ambient
        self._program["diffuse"].value = light.diffuse

    def render(self, pose: PhotoPose) -> npt.NDArray[np.uint8]:
        """The (H, W, 3) RGB photo taken from ``pose``."""
        import moderngl

        k = self.intrinsics
        mvp = self._projection @ np.linalg.inv(_gl_pose(pose))
        self._program["mvp"].write(mvp.T.astype("f4").tobytes())  # GLSL matrices are column-major
        self._program["eye"].value = tuple(float(v) for v in pose.position)
        self._fbo.use()
        self._fbo.clear(*SKY_RGB, 1.0, depth=1.0)
        self._ctx.enable(moderngl.DEPTH_TEST)
        self._ctx.disable(moderngl.CULL_FACE)
        for _, vao, texture in self._parts:
            texture.use(0)
            vao.render(moderngl.TRIANGLES)
        raw = self._fbo.read(components=3, alignment=1)
        image = np.frombuffer(raw, dtype=np.uint8).reshape(k.height_px, k.width_px, 3)
        return np.ascontiguousarray(image[::-1])  # GL's first row is the bottom one

    def render_all(self, poses: Sequence[PhotoPose]) -> Iterator[tuple[PhotoPose, npt.NDArray[np.uint8]]]:
        """Each pose with its photo, in order."""
        for pose in poses:
            yield pose, self.render(pose)

    def close(self) -> None:
        """Release the GL context and everything on it."""
        ctx = getattr(self, "_ctx", None)
        if ctx is not None:
            ctx.release()
            self._ctx = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
