"""A COLMAP database of the project's images with position priors, ready for COLMAP's pose-prior mapper.

``pycolmap.import_images`` adds the cameras (from EXIF where the image has it) and the images;
then each image gets one position prior in the survey's local ENU frame (``CARTESIAN``, metres,
the same frame as ``priors.txt``), with the GNSS error as its standard deviation. COLMAP's
reader also turns EXIF GPS into WGS84 priors; those are replaced, so there is exactly one prior
per image and the model comes out in the survey's frame:

    colmap feature_extractor --database_path colmap/database.db --image_path images
    colmap spatial_matcher   --database_path colmap/database.db
    colmap pose_prior_mapper --database_path colmap/database.db --image_path images --output_path sparse
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["priors_lines", "write_colmap_database", "write_pose_priors"]

FloatArray = npt.NDArray[np.float64]


def _pycolmap() -> Any:
    import pycolmap

    return pycolmap


def write_pose_priors(
    database_path: Path, names: Sequence[str], positions: FloatArray, stddev_m: float
) -> int:
    """One CARTESIAN position prior (local ENU metres) per image named, replacing any the database had."""
    pycolmap = _pycolmap()
    by_name = dict(zip(names, positions, strict=True))
    written = 0
    with pycolmap.Database.open(str(database_path)) as db:
        db.clear_pose_priors()
        for image in db.read_all_images():
            if image.name not in by_name:
                continue
            prior = pycolmap.PosePrior()
            prior.position = np.asarray(by_name[image.name], dtype=float).reshape(3, 1)
            prior.position_covariance = np.eye(3) * stddev_m**2
            prior.coordinate_system = pycolmap.PosePriorCoordinateSystem.CARTESIAN
            prior.corr_data_id = image.data_id
            db.write_pose_prior(prior)
            written += 1
    return written


def write_colmap_database(
    database_path: Path, images_dir: Path, names: Sequence[str], positions: FloatArray, stddev_m: float
) -> int:
    """A new database with every image named (one camera) and its position prior; returns the priors."""
    pycolmap = _pycolmap()
    pycolmap.Database.open(str(database_path)).close()  # import_images wants the file to exist
    pycolmap.import_images(
        str(database_path), str(images_dir), camera_mode=pycolmap.CameraMode.SINGLE, image_names=list(names)
    )
    return write_pose_priors(database_path, names, positions, stddev_m)


def priors_lines(names: Sequence[str], positions: FloatArray) -> list[str]:
    """``name x y z`` lines (local ENU metres) for ``colmap model_aligner --ref_images_path``.

    >>> priors_lines(["a.jpg"], np.array([[1.0, -2.0, 3.5]]))
    ['a.jpg 1.000 -2.000 3.500']
    """
    return [f"{n} {p[0]:.3f} {p[1]:.3f} {p[2]:.3f}" for n, p in zip(names, positions, strict=True)]
