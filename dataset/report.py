"""The hand-over's report: what ``archcapture dataset --json`` prints and ``OUT/dataset.json`` holds."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["DamagedImage", "DatasetReport", "FlightMatch", "ImageMatch"]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class ImageMatch(_Frozen):
    """One geotag and the image file it was given."""

    photo_id: str
    flight: int
    image: str = Field(description="the file's name in the project (images/)")
    source: str = Field(description="the file on the card")
    method: str = Field(description="file_url (the camera's name) or time (EXIF time with the solved offset)")
    residual_s: float | None = Field(description="geotag time - corrected image time (time matches)")


class DamagedImage(_Frozen):
    """A card file that is not a whole image (empty, truncated, not an image): left out, named."""

    source: str = Field(description="the file on the card")
    why: str = Field(description="exiftool's error on it, or what decoding it found")


class FlightMatch(_Frozen):
    """How one flight's geotags were matched."""

    flight: int
    method: str = Field(description="file_url, time, or none (nothing matched)")
    geotags: int
    matched: int
    clock_offset_s: float | None = Field(description="added to the camera's clock gives UTC")
    residual_rms_s: float | None
    residual_max_s: float | None


class DatasetReport(_Frozen):
    """Every figure of one hand-over."""

    run_dir: str
    images_dir: str
    out: str
    geotags: int
    images: int
    matched: int
    by_file_url: int
    by_time: int
    missing: list[str] = Field(description="photo ids whose image was not found")
    extra: list[str] = Field(description="card files no geotag claims (re-takes, test shots)")
    damaged: list[DamagedImage] = Field(
        default_factory=list, description="card files left out as not whole images (the command exits 2)"
    )
    flights: list[FlightMatch]
    matches: list[ImageMatch]
    pose_priors: int = Field(description="position priors written into the COLMAP database")
    files: list[str] = Field(description="what was written, relative to out")
