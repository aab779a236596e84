"""A plain ``pip install .`` into a fresh venv gives a working check: one photo rendered, and
``archcapture reconstruct`` on a small planned box survey exits 0 with one model.

This is the install a new user does (no Makefile step, no pin): pip resolves the project's own
dependencies (moderngl and its glcontext loader), the system needs only Mesa's EGL and llvmpipe
(``make egl``). It reuses pip's cache but still unpacks every wheel (ray, pycolmap, ...): a few
minutes, which the default run (and so CI) pays, since this is the install the README promises.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

RENDER_ONE = """
import json, sys
from pathlib import Path
import numpy as np
import reconstruction.render as render
from reconstruction.truth import load_truth
from missions.model import Camera
assert not render.__file__.startswith(sys.argv[2]), render.__file__  # the installed copy, not the tree
truth = load_truth(sys.argv[1])
k = render.intrinsics_for(Camera(hfov_deg=60.0, vfov_deg=45.0), 320)
with render.Renderer(truth, k, lighting=render.Lighting()) as r:
    photo = r.render(render.PhotoPose("a", np.array([0.0, -13.0, 2.0]), 0.0, 0.0))
print(json.dumps({"shape": list(photo.shape), "std": float(photo.std())}))
"""


@pytest.mark.slow
def test_plain_pip_install_renders_a_photo(tmp_path: Path) -> None:
    sys.path.insert(0, str(Path(__file__).parent))
    from test_reconstruction import write_site

    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    python = env_dir / "bin" / "python"
    clean = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    done = subprocess.run(
        [str(python), "-m", "pip", "install", "--quiet", str(REPO)],
        capture_output=True,
        text=True,
        timeout=1800,
        env=clean,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    site = write_site(tmp_path / "site", k=3)
    done = subprocess.run(
        [str(python), "-c", RENDER_ONE, str(site), str(REPO)],
        capture_output=True,
        text=True,
        timeout=300,
        env=clean,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    assert figures["shape"][1:] == [320, 3] and figures["std"] > 20

    archcapture = env_dir / "bin" / "archcapture"
    good = write_site(tmp_path / "site10", k=10, for_reconstruction=True)  # 29 photos, one predicted model
    done = subprocess.run(
        [str(archcapture), "plan", str(good), "-o", str(tmp_path / "plan")],
        capture_output=True,
        text=True,
        timeout=600,
        env=clean,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    done = subprocess.run(
        [
            str(archcapture),
            "reconstruct",
            str(tmp_path / "plan" / "survey.json"),
            "-o",
            str(tmp_path / "rec"),
            "--width",
            "960",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=1200,
        env=clean,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout)
    assert report["results"][0]["models"] == 1, report["results"][0]
