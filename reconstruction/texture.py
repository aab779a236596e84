"""The ground truth's texture: rich, non-repeating noise baked into image tiles, so SIFT has features.

Why baked tiles and not a shader: pyrender draws textured meshes with its own shaders, and
OSMesa on two CPU cores renders a textured scene in well under a tenth of a second per image,
while a ray caster shading every pixel in Python took over a second (see docs/reconstruction.md).

How: the mesh is cut into triangles no longer than ``MAX_EDGE_M``; each triangle is projected
onto the plane of its dominant axis and falls in a square tile of ``TILE_M`` of its own facet
(told apart by the side they face and their depth along it, so parallel walls never share one).
Each tile gets its own image of multi-octave colour noise, seeded from the tile's key, with a
margin wide enough for every triangle whose centre lies in the tile. Blobs at every scale
from 2 px to 64 px give SIFT stable features from near and far.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import trimesh
from PIL import Image

__all__ = ["TexturedPart", "noise_image", "part_trimesh", "texture_mesh"]

FloatArray = npt.NDArray[np.float64]

MARGIN_SHARE = 0.125  # triangles are cut to this share of a tile first, and tiles get this margin
DEPTH_BIN_M = 1.0  # surfaces facing the same way this far apart get different textures
ATLAS_MAX_PX = 8192  # one texture image at most this wide and tall (OSMesa allows 16384)
NOISE_CELLS_PX = (64, 24, 8, 3)  # feature scales of the noise in texels, coarse to fine
NOISE_SLOPE = 0.2  # amplitude of an octave ~ its scale ** slope: fine blobs stay strong


@dataclass(frozen=True)
class TexturedPart:
    """Triangles with texture coordinates into one atlas image of noise (several tiles side by side)."""

    vertices: FloatArray  # (3F, 3): every face has its own three corners
    faces: npt.NDArray[np.int64]  # (F, 3)
    uv: FloatArray  # (3F, 2) in [0, 1]
    image: npt.NDArray[np.uint8]  # (H, W, 3)


def noise_image(height_px: int, width_px: int, seed: int) -> npt.NDArray[np.uint8]:
    """Multi-octave colour value noise, contrast-stretched to the full 8-bit range.

    >>> img = noise_image(64, 48, 1)
    >>> img.shape, img.dtype
    ((64, 48, 3), dtype('uint8'))
    >>> bool((noise_image(64, 48, 1) == img).all()), bool((noise_image(64, 48, 2) != img).any())
    (True, True)
    """
    rng = np.random.default_rng(seed)
    total = np.zeros((height_px, width_px, 3), dtype=np.float32)
    for cell in NOISE_CELLS_PX:
        rows, cols = height_px // cell + 2, width_px // cell + 2
        weight = np.float32((cell / NOISE_CELLS_PX[0]) ** NOISE_SLOPE)
        for channel in range(3):
            grid = Image.fromarray(rng.standard_normal((rows, cols)).astype(np.float32), mode="F")
            up = np.asarray(grid.resize((cols * cell, rows * cell), Image.Resampling.BICUBIC))
            total[:, :, channel] += up[:height_px, :width_px] * weight
    lo, hi = np.percentile(total[::7, ::7], (1, 99))
    return np.asarray(np.clip((total - lo) * (255.0 / (hi - lo)), 0, 255), dtype=np.uint8)


def _facet_keys(
    normals: FloatArray, centres: FloatArray, axis: npt.NDArray[np.int64]
) -> npt.NDArray[np.int64]:
    """Which side a triangle faces (dominant axis and sign) and how far along that axis, to the metre.

    Neighbouring facets of a curved surface fall together (one tile, not one per facet), while
    surfaces facing the same way a metre or more apart never share a texture.
    """
    rows = np.arange(len(axis))
    sign = np.sign(normals[rows, axis]).astype(np.int64)
    depth = np.round(centres[rows, axis] / DEPTH_BIN_M).astype(np.int64)
    return np.column_stack([axis, sign, depth])


def _tiles(mesh: trimesh.Trimesh, tile_m: float) -> tuple[FloatArray, FloatArray, npt.NDArray[np.int64]]:
    """Corners (F, 3, 3), tile-local uv in [0, 1] (F, 3, 2) and tile index (F,) of every small triangle."""
    margin = tile_m * MARGIN_SHARE
    vertices, faces = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=margin)  # type: ignore[no-untyped-call]
    corners = np.asarray(vertices, dtype=float)[faces]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    length = np.linalg.norm(normals, axis=1)
    good = length > 1e-12
    corners, normals = corners[good], normals[good] / length[good, None]
    axis = np.abs(normals).argmax(axis=1)
    plane_axes = np.array([[1, 2], [0, 2], [0, 1]])[axis]  # the two coordinates kept by the projection
    uv_world = np.take_along_axis(corners, plane_axes[:, None, :].repeat(3, axis=1), axis=2)
    tile = np.floor(uv_world.mean(axis=1) / tile_m).astype(np.int64)
    keys = np.column_stack([_facet_keys(normals, corners.mean(axis=1), axis), tile])
    _, index = np.unique(keys, axis=0, return_inverse=True)
    uv_local = (uv_world - (tile * tile_m - margin)[:, None, :]) / (tile_m + 2 * margin)
    return corners, np.clip(uv_local, 0.0, 1.0), index.ravel()


def texture_mesh(mesh: trimesh.Trimesh, *, px_per_m: float, tile_m: float, seed: int) -> list[TexturedPart]:
    """``mesh`` cut into tiles of ``tile_m`` at ``px_per_m`` texels per metre, packed into noise atlases."""
    corners, uv_local, index = _tiles(mesh, tile_m)
    tile_px = max(16, round(tile_m * (1 + 2 * MARGIN_SHARE) * px_per_m))
    per_row = max(1, ATLAS_MAX_PX // tile_px)
    count = int(index.max()) + 1
    parts = []
    for first in range(0, count, per_row * per_row):
        n = min(per_row * per_row, count - first)
        cols = math.ceil(math.sqrt(n))
        rows = math.ceil(n / cols)
        members = np.flatnonzero((index >= first) & (index < first + n))
        slot = index[members] - first
        offset = np.column_stack([slot % cols, slot // cols]).astype(float)
        uv = (offset[:, None, :] + uv_local[members]) / np.array([cols, rows], dtype=float)
        verts = corners[members].reshape(-1, 3)
        parts.append(
            TexturedPart(
                vertices=verts,
                faces=np.arange(len(verts), dtype=np.int64).reshape(-1, 3),
                uv=uv.reshape(-1, 2),
                image=noise_image(rows * tile_px, cols * tile_px, seed * 7919 + first),
            )
        )
    return parts


def part_trimesh(part: TexturedPart) -> trimesh.Trimesh:
    """A trimesh with the atlas as its texture, as pyrender reads it."""
    visual = trimesh.visual.TextureVisuals(uv=part.uv, image=Image.fromarray(part.image))  # type: ignore[no-untyped-call]
    return trimesh.Trimesh(part.vertices, part.faces, visual=visual, process=False)
