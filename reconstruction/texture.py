"""The ground truth's texture: noise baked into image tiles, so SIFT has features; optionally windows.

Why baked tiles and not a procedural shader: the renderer (moderngl on Mesa's llvmpipe) samples a
texture per pixel at almost no cost, while a ray caster shading every pixel in Python took over a
second per image (see docs/reconstruction.md), and baked tiles make the look of a surface the same
from every view.

How: the mesh is cut into triangles no longer than ``MAX_EDGE_M``; each triangle is projected
onto the plane of its dominant axis and falls in a square tile of ``TILE_M`` of its own facet
(told apart by the side they face and their depth along it, so parallel walls never share one).
Each tile gets its own image of multi-octave colour noise, seeded from the tile's key, with a
margin wide enough for every triangle whose centre lies in the tile. Blobs at every scale
from 2 px to 64 px give SIFT stable features from near and far.

``windows``: real facades repeat. Wall tiles (near-vertical facets) become a weak plaster (the
noise at a third of its contrast) with a grid of identical dark windows in frames every
``WINDOW_BAY_M`` across and ``WINDOW_STOREY_M`` up, laid out in world coordinates so the grid runs
on across tiles: features on one window match every other window, as on a real facade.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import trimesh
from PIL import Image

__all__ = ["TEXTURES", "TexturedPart", "noise_image", "texture_mesh"]

FloatArray = npt.NDArray[np.float64]

MARGIN_SHARE = 0.125  # triangles are cut to this share of a tile first, and tiles get this margin
DEPTH_BIN_M = 1.0  # surfaces facing the same way this far apart get different textures
ATLAS_MAX_PX = 8192  # one texture image at most this wide and tall (llvmpipe allows 16384)
NOISE_CELLS_PX = (64, 24, 8, 3)  # feature scales of the noise in texels, coarse to fine
NOISE_SLOPE = 0.2  # amplitude of an octave ~ its scale ** slope: fine blobs stay strong
TEXTURES = ("noise", "windows")
WINDOW_BAY_M = 3.0  # window axis to window axis along a wall
WINDOW_STOREY_M = 3.0  # storey height: one row of windows per storey, from z = 0
WINDOW_SIZE_M = (1.4, 1.6)  # glass width and height
WINDOW_SILL_M = 0.9  # sill above the storey's floor
WINDOW_FRAME_M = 0.08
PLASTER_CONTRAST = 0.33  # the noise's contrast kept on a windowed wall
PLASTER_RGB = (196.0, 184.0, 160.0)
GLASS_RGB = (52.0, 62.0, 74.0)
FRAME_RGB = (236.0, 236.0, 232.0)


@dataclass(frozen=True)
class TexturedPart:
    """Triangles with texture coordinates into one atlas image of noise (several tiles side by side)."""

    vertices: FloatArray  # (3F, 3): every face has its own three corners
    faces: npt.NDArray[np.int64]  # (F, 3)
    uv: FloatArray  # (3F, 2) in [0, 1]; v runs down the image's rows
    normals: FloatArray  # (3F, 3) each face's unit normal at its corners (flat shading)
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
    lo, hi = (np.float32(q) for q in np.percentile(total[::7, ::7], (1, 99)))
    total -= lo  # in place, in float32: an 8192 px atlas is 0.8 GB as float32, twice that as float64
    total *= np.float32(255.0) / (hi - lo)
    return np.clip(total, 0, 255, out=total).astype(np.uint8)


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


def _tiles(
    mesh: trimesh.Trimesh, tile_m: float
) -> tuple[FloatArray, FloatArray, FloatArray, npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Corners (F, 3, 3), normals (F, 3), tile-local uv in [0, 1] (F, 3, 2) and tile index (F,) of
    every small triangle, and each tile's key (T, 5): axis, sign, depth, tile column, tile row."""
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
    unique, index = np.unique(keys, axis=0, return_inverse=True)
    uv_local = (uv_world - (tile * tile_m - margin)[:, None, :]) / (tile_m + 2 * margin)
    return corners, normals, np.clip(uv_local, 0.0, 1.0), index.ravel(), unique


def _window_mask(u: FloatArray, z: FloatArray) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """Glass and frame masks at wall coordinates ``u`` (along) and ``z`` (up), in metres."""
    width, height = WINDOW_SIZE_M
    du = np.abs(np.mod(u, WINDOW_BAY_M) - WINDOW_BAY_M / 2)  # distance from the window's axis
    dz = np.mod(z, WINDOW_STOREY_M) - WINDOW_SILL_M  # height above the sill
    f = WINDOW_FRAME_M
    outer = (du <= width / 2 + f) & (dz >= -f) & (dz <= height + f)
    glass = (du <= width / 2 - f) & (dz >= f) & (dz <= height - f)
    return glass, outer & ~glass


def _paint_windows(tile: npt.NDArray[np.uint8], origin: FloatArray, span_m: float) -> None:
    """Turn one wall tile (its texel (0, 0) at plane coordinates ``origin``) into plaster and windows."""
    n = tile.shape[0]
    steps = (np.arange(n) + 0.5) * (span_m / n)
    u, z = np.meshgrid(origin[0] + steps, origin[1] + steps)  # columns along, rows up
    glass, frame = _window_mask(u, z)
    noise = tile.astype(np.float32) - 128.0
    plaster = np.asarray(PLASTER_RGB, np.float32) + PLASTER_CONTRAST * noise
    plaster[glass] = np.asarray(GLASS_RGB, np.float32) + 0.1 * noise[glass]
    plaster[frame] = np.asarray(FRAME_RGB, np.float32) + 0.05 * noise[frame]
    tile[:] = np.clip(plaster, 0, 255).astype(np.uint8)


def texture_mesh(
    mesh: trimesh.Trimesh, *, px_per_m: float, tile_m: float, seed: int, windows: bool = False
) -> list[TexturedPart]:
    """``mesh`` cut into tiles of ``tile_m`` at ``px_per_m`` texels per metre, packed into atlases.

    ``windows``: the near-vertical tiles get the repeating window facade instead of bare noise.
    """
    corners, normals, uv_local, index, keys = _tiles(mesh, tile_m)
    margin = tile_m * MARGIN_SHARE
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
        image = noise_image(rows * tile_px, cols * tile_px, seed * 7919 + first)
        if windows:
            for s in range(n):
                axis, _, _, tu, tv = keys[first + s]
                if axis == 2:  # a roof or the ground: no windows
                    continue
                r, c = s // cols, s % cols
                block = image[r * tile_px : (r + 1) * tile_px, c * tile_px : (c + 1) * tile_px]
                _paint_windows(block, np.array([tu, tv]) * tile_m - margin, tile_m + 2 * margin)
        parts.append(
            TexturedPart(
                vertices=verts,
                faces=np.arange(len(verts), dtype=np.int64).reshape(-1, 3),
                uv=uv.reshape(-1, 2),
                normals=np.repeat(normals[members], 3, axis=0),
                image=image,
            )
        )
    return parts
