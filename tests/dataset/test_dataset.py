"""``archcapture dataset`` on a real run flown with the MAVLink camera: matching, ODM files, tags, COLMAP.

Every check reads the outputs back with an independent reader: exiftool for the tags, pycolmap
for the database, plain parsing for ODM's files, sqlite3 for the journal.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from conftest import FlownRun, journal_rows, run_dataset, write_card
from PIL import Image

# one pytest-xdist worker for the module (make test): its flown run (several flights) is one fixture
pytestmark = pytest.mark.xdist_group("test_dataset")

CLOCK_OFFSET_S = 7.4  # the camera's clock runs this far ahead of UTC (several seconds, as the issue asks)


def _records(flown: FlownRun) -> list[dict[str, object]]:
    return [json.loads(r) for _, _, r in journal_rows(flown.run_dir)]


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_the_run_has_several_flights_and_camera_file_names(flown: FlownRun) -> None:
    records = _records(flown)
    assert len(records) >= 12 and len({r["flight"] for r in records}) >= 2
    assert {str(r["file_name"]) for r in records} <= {c.file for c in flown.captures}


def _unclaimed(flown: FlownRun) -> set[str]:
    """Files the camera wrote that no geotag claims (captures the executor refused or could not place)."""
    return {c.file for c in flown.captures} - {str(r["file_name"]) for r in _records(flown)}


def test_named_card_with_one_missing_and_one_extra_image(flown: FlownRun, tmp_path: Path) -> None:
    records = _records(flown)
    lost = records[2]
    by_file = {c.file: c.utc_s for c in flown.captures}
    files: dict[str, float | None] = {
        c.file: c.utc_s + CLOCK_OFFSET_S for c in flown.captures if c.file != lost["file_name"]
    }  # every file the camera wrote but one
    files["IMG_09999.jpg"] = by_file[str(records[3]["file_name"])] + CLOCK_OFFSET_S + 0.3  # a stray test shot
    card = write_card(tmp_path / "card" / "DCIM", files)
    before = _digest(card)
    out = tmp_path / "project"
    done = run_dataset(flown.run_dir, tmp_path / "card", "-o", out, "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["matched"] == len(records) - 1 == report["by_file_url"]
    assert report["missing"] == [lost["photo_id"]]
    assert set(report["extra"]) == {"IMG_09999.jpg", *_unclaimed(flown)}
    assert _digest(card) == before  # the card is only read
    pairs = {m["photo_id"]: m["image"] for m in report["matches"]}
    assert all(pairs[str(r["photo_id"])] == r["file_name"] for r in records if r is not lost)
    assert len(set(pairs.values())) == len(pairs)  # never two poses on one file

    # ODM geo.txt: projection line, then name lon lat alt yaw pitch roll h_acc v_acc with the real names
    lines = (out / "geo.txt").read_text(encoding="utf-8").splitlines()
    assert lines[0] == "EPSG:4326"
    rows = [line.split() for line in lines[1:]]
    assert all(len(row) == 9 for row in rows)
    assert sorted(row[0] for row in rows) == sorted(p.name for p in (out / "images").iterdir())
    tag_of = {str(r["file_name"]): r for r in records}
    for name, lon, lat, alt, _yaw, pitch, *_ in rows:
        assert float(lon) == pytest.approx(float(tag_of[name]["longitude_deg"]), abs=1e-9)
        assert float(lat) == pytest.approx(float(tag_of[name]["latitude_deg"]), abs=1e-9)
        assert float(alt) == pytest.approx(float(tag_of[name]["altitude_amsl_m"]), abs=1e-3)
        assert float(pitch) == pytest.approx(float(tag_of[name]["camera_pitch_deg"]), abs=0.01)
    groups = dict(
        line.split() for line in (out / "image_groups.txt").read_text(encoding="utf-8").splitlines()
    )
    assert groups == {name: f"flight-{int(tag_of[name]['flight']):02d}" for name, *_ in rows}


def test_tags_read_back_by_exiftool(flown: FlownRun, tmp_path: Path) -> None:
    import exiftool

    records = _records(flown)
    card = write_card(tmp_path / "card", {c.file: c.utc_s for c in flown.captures})
    out = tmp_path / "project"
    assert run_dataset(flown.run_dir, card, "-o", out).returncode == 0
    with exiftool.ExifToolHelper() as et:
        read = et.get_tags(sorted(str(p) for p in (out / "images").iterdir()), tags=None, params=["-n"])
    assert len(read) == len(records)
    tag_of = {str(r["file_name"]): r for r in records}
    for meta in read:
        tag = tag_of[Path(meta["SourceFile"]).name]
        assert meta["Composite:GPSLatitude"] == pytest.approx(float(tag["latitude_deg"]), abs=1e-7)
        assert meta["Composite:GPSLongitude"] == pytest.approx(float(tag["longitude_deg"]), abs=1e-7)
        assert meta["EXIF:GPSAltitude"] == pytest.approx(abs(float(tag["altitude_amsl_m"])), abs=1e-3)
        xmp = {
            k: float(v) for k, v in meta.items() if k.startswith("XMP:") and k != "XMP:XMPToolkit"
        }  # "+5.999"
        assert xmp["XMP:RelativeAltitude"] == pytest.approx(float(tag["relative_altitude_m"]), abs=1e-3)
        assert xmp["XMP:AbsoluteAltitude"] == pytest.approx(float(tag["altitude_amsl_m"]), abs=1e-3)
        assert xmp["XMP:GimbalPitchDegree"] == pytest.approx(float(tag["camera_pitch_deg"]), abs=0.01)
        assert xmp["XMP:GimbalRollDegree"] == pytest.approx(float(tag["camera_roll_deg"]), abs=0.01)
        yaw_error = (xmp["XMP:GimbalYawDegree"] - float(tag["camera_yaw_deg"]) + 180) % 360 - 180
        assert abs(yaw_error) < 0.01 and -180 <= xmp["XMP:GimbalYawDegree"] < 180
        heading = float(tag["vehicle_heading_deg"])
        assert abs((xmp["XMP:FlightYawDegree"] - heading + 180) % 360 - 180) < 0.01
        assert "EXIF:DateTimeOriginal" in meta  # the capture time is kept
    assert not list((out / "images").glob("*_original"))


def test_colmap_reads_the_database_with_position_priors(flown: FlownRun, tmp_path: Path) -> None:
    import pycolmap

    records = _records(flown)
    card = write_card(tmp_path / "card", {c.file: c.utc_s for c in flown.captures})
    out = tmp_path / "project"
    assert run_dataset(flown.run_dir, card, "-o", out).returncode == 0
    with pycolmap.Database.open(str(out / "colmap" / "database.db")) as db:
        images = {img.image_id: img for img in db.read_all_images()}
        priors = db.read_all_pose_priors()
        assert db.num_cameras() == 1
    assert sorted(img.name for img in images.values()) == sorted(str(r["file_name"]) for r in records)
    assert len(priors) == len(records)
    tag_of = {str(r["file_name"]): r for r in records}
    for prior in priors:
        image = images[prior.corr_data_id.id]
        tag = tag_of[image.name]
        assert prior.coordinate_system == pycolmap.PosePriorCoordinateSystem.CARTESIAN
        expected = [float(tag["x_m"]), float(tag["y_m"]), float(tag["z_m"])]
        assert np.allclose(prior.position.ravel(), expected, atol=1e-6)
    text = (out / "colmap" / "priors.txt").read_text(encoding="utf-8").split()
    assert len(text) == 4 * len(records)


def test_time_matching_solves_a_clock_offset_per_flight(flown: FlownRun, tmp_path: Path) -> None:
    """A card renamed by some tool (DSC_nnnn.JPG): names say nothing, EXIF time with the clock offset does."""
    records = _records(flown)
    flight_of = {str(r["file_name"]): int(str(r["flight"])) for r in records}
    flights = sorted(set(flight_of.values()))
    offset = {f: CLOCK_OFFSET_S + 0.4 * k for k, f in enumerate(flights)}  # the camera's clock drifts
    lost = records[1]
    rename = {c.file: f"DSC_{k + 1:04d}.JPG" for k, c in enumerate(flown.captures)}
    files: dict[str, float | None] = {}
    for k, c in enumerate(flown.captures):
        # a file no geotag claims was taken during the flight before the next claimed one
        flight = flight_of.get(
            c.file, next((flight_of[d.file] for d in flown.captures[k:] if d.file in flight_of), 1)
        )
        if c.file != lost["file_name"]:
            files[rename[c.file]] = c.utc_s + offset[flight]
    retake = records[4]  # a refused shot of that pose 2.2 s before the accepted one
    retake_s = next(c.utc_s for c in flown.captures if c.file == retake["file_name"])
    files["DSC_0900.JPG"] = retake_s - 2.2 + offset[flight_of[str(retake["file_name"])]]
    card = write_card(tmp_path / "card", files)
    out = tmp_path / "project"
    done = run_dataset(flown.run_dir, card, "-o", out, "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["by_time"] == len(records) - 1 and report["by_file_url"] == 0
    expected = {str(r["photo_id"]): rename[str(r["file_name"])] for r in records if r is not lost}
    assert {m["photo_id"]: m["image"] for m in report["matches"]} == expected
    assert report["missing"] == [lost["photo_id"]]
    assert set(report["extra"]) == {"DSC_0900.JPG", *(rename[f] for f in _unclaimed(flown))}
    for flight in report["flights"]:
        assert flight["method"] == "time"
        assert flight["clock_offset_s"] == pytest.approx(-offset[flight["flight"]], abs=0.01)
        assert flight["residual_max_s"] < 0.01  # sub-second EXIF times: only the millisecond rounding is left
    first = run_dataset(flown.run_dir, card, "-o", tmp_path / "plain")
    assert "camera clock offset" in first.stdout and "DSC_0900.JPG" in first.stdout


def test_time_matching_with_whole_second_exif_times(flown: FlownRun, tmp_path: Path) -> None:
    records = _records(flown)
    rename = {c.file: f"P{k:03d}.JPG" for k, c in enumerate(flown.captures)}
    # an hour behind (a time zone) and 12.6 s off, no sub-seconds
    card = write_card(
        tmp_path / "card", {rename[c.file]: c.utc_s - 3600 + 12.6 for c in flown.captures}, subseconds=False
    )
    done = run_dataset(flown.run_dir, card, "-o", tmp_path / "project", "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    taken = {rename[c.file]: c.utc_s for c in flown.captures}
    expected = {str(r["photo_id"]): rename[str(r["file_name"])] for r in records}
    got = {m["photo_id"]: m["image"] for m in report["matches"]}
    assert set(got) == set(expected) and len(set(got.values())) == len(got)
    # whole seconds cannot tell apart two shots of one pose less than a second apart (PX4's
    # re-trigger on resume): either is that pose's photo; anything else is a wrong pairing
    assert all(abs(taken[got[p]] - taken[expected[p]]) < 1.0 for p in expected), (got, expected)
    assert sum(got[p] == expected[p] for p in expected) >= len(expected) - 2
    for flight in report["flights"]:
        assert flight["residual_max_s"] <= 1.01  # EXIF seconds are truncated (geotags: to the ms)


def _one_line_exit_2(done: object, needle: str) -> None:
    assert done.returncode == 2
    err = done.stderr
    assert err.count("\n") == 1 and "Traceback" not in err and needle in err, err


def test_bad_input_is_one_line_exit_2_and_nothing_written(flown: FlownRun, tmp_path: Path) -> None:
    records = _records(flown)
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "out"
    _one_line_exit_2(run_dataset(flown.run_dir, empty, "-o", out), "no image files")
    assert not out.exists()

    untimed = write_card(tmp_path / "untimed", {f"DSC_{k:04d}.JPG": None for k in range(len(records))})
    _one_line_exit_2(run_dataset(flown.run_dir, untimed, "-o", out), "no EXIF capture time")
    assert not out.exists()

    no_tags = tmp_path / "run-without-geotags"
    no_tags.mkdir()
    with (
        sqlite3.connect(f"file:{flown.run_dir / 'journal.sqlite'}?mode=ro", uri=True) as src,
        sqlite3.connect(no_tags / "journal.sqlite") as dst,
    ):
        src.backup(dst)
        dst.execute("DELETE FROM geotags")
    _one_line_exit_2(run_dataset(no_tags, untimed, "-o", out), "no geotags")
    _one_line_exit_2(run_dataset(tmp_path / "nowhere", untimed, "-o", out), "not a directory")

    out.mkdir()
    (out / "keep.txt").write_text("mine", encoding="utf-8")
    card = write_card(tmp_path / "card", {c.file: c.utc_s for c in flown.captures})
    _one_line_exit_2(run_dataset(flown.run_dir, card, "-o", out), "not an empty folder")
    assert [p.name for p in out.iterdir()] == ["keep.txt"] and (out / "keep.txt").read_text() == "mine"
    shutil.rmtree(out)


def test_damaged_jpegs_are_named_exit_2_and_every_other_file_is_tied(flown: FlownRun, tmp_path: Path) -> None:
    """A truncated JPEG, one with its header overwritten, an empty one: left out and named; the rest tied."""
    records = _records(flown)
    card = write_card(tmp_path / "card", {c.file: c.utc_s + CLOCK_OFFSET_S for c in flown.captures})
    names = [str(r["file_name"]) for r in records]
    truncated, garbled, empty = sorted(names[1:4])  # the error line names the first on the card's order
    whole = (card / truncated).read_bytes()
    (card / truncated).write_bytes(whole[: len(whole) * 3 // 5])  # cut in the image data: EXIF still readable
    garbage = bytearray((card / garbled).read_bytes())
    garbage[:64] = bytes(range(64))  # no JPEG start-of-image marker
    (card / garbled).write_bytes(bytes(garbage))
    (card / empty).write_bytes(b"")
    before = _digest(card)
    out = tmp_path / "project"
    done = run_dataset(flown.run_dir, card, "-o", out)
    _one_line_exit_2(done, str(card / truncated))
    assert "truncated" in done.stderr and "2 more" in done.stderr, done.stderr
    assert _digest(card) == before  # the card is only read, its damaged files too
    report = json.loads((out / "dataset.json").read_text(encoding="utf-8"))
    assert {Path(d["source"]).name for d in report["damaged"]} == {truncated, garbled, empty}
    lost = {str(r["photo_id"]) for r in records if r["file_name"] in (truncated, garbled, empty)}
    assert set(report["missing"]) == lost
    assert report["matched"] == len(records) - 3
    assert sorted(p.name for p in (out / "images").iterdir()) == sorted(
        set(names) - {truncated, garbled, empty}
    )
    copies = sorted((out / "images").iterdir())
    for image in copies:  # every copy whole
        with Image.open(image) as decoded:
            decoded.load()
    import exiftool

    with exiftool.ExifToolHelper() as et:  # and tied: its geotag inside, read by exiftool
        tags = et.get_tags([str(p) for p in copies], tags=["EXIF:GPSLatitude"])
    assert all(isinstance(t.get("EXIF:GPSLatitude"), float) for t in tags) and len(tags) == len(copies)
    geo_names = [line.split()[0] for line in (out / "geo.txt").read_text(encoding="utf-8").splitlines()[1:]]
    assert sorted(geo_names) == sorted(p.name for p in (out / "images").iterdir())
    assert "left out, not a whole image" in done.stdout


def test_a_card_of_only_damaged_files_writes_nothing(flown: FlownRun, tmp_path: Path) -> None:
    card = tmp_path / "card"
    card.mkdir()
    (card / "DSC_0001.JPG").write_bytes(b"")
    (card / "DSC_0002.JPG").write_bytes(b"\xff\xd8\xff\xe0" + bytes(200))
    out = tmp_path / "project"
    _one_line_exit_2(run_dataset(flown.run_dir, card, "-o", out), str(card / "DSC_0001.JPG"))
    assert not out.exists()


def test_the_reconstruction_check_reads_the_flown_poses(flown: FlownRun) -> None:
    """``archcapture reconstruct --run`` renders where the photos were taken: at the geotags."""
    from reconstruction.pipeline import run_poses

    records = _records(flown)
    poses = run_poses(flown.run_dir)
    assert [p.name for p in poses] == [f"{Path(str(r['file_name'])).stem}.jpg" for r in records]
    for pose, r in zip(poses, records, strict=True):
        assert np.allclose(pose.position, [float(r["x_m"]), float(r["y_m"]), float(r["z_m"])])
        assert (pose.heading_deg, pose.pitch_deg) == (r["camera_yaw_deg"], r["camera_pitch_deg"])
