"""The Dockerfile checked outside Docker: its files exist, its build context builds, its commands run.

The build context is rebuilt in a temporary folder exactly as the ``COPY`` lines and
``.dockerignore`` shape it, and setuptools builds the package metadata from it, so a package
missing from the ``COPY`` lines, or ignored by ``.dockerignore``, fails here, not in a user's build.
"""

from __future__ import annotations

import fnmatch
import json
import shlex
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path, PurePosixPath

import pytest
from e2e_helpers import REPO, dotenv, interpolate, load_compose

from archcapture.cli import build_parser
from archcapture.demo_plan import find_sites_dir

Instruction = tuple[str, str]


def instructions() -> list[Instruction]:
    """(KEYWORD, arguments) of every Dockerfile instruction, continuation lines joined."""
    result: list[Instruction] = []
    pending = ""
    for raw in (REPO / "Dockerfile").read_text(encoding="utf-8").splitlines():
        line = raw.strip()
        if not pending and (not line or line.startswith("#")):
            continue
        if line.startswith("#"):
            continue
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        full = (pending + line).strip()
        pending = ""
        keyword, _, args = full.partition(" ")
        result.append((keyword.upper(), args.strip()))
    assert not pending, "the Dockerfile ends inside a continued line"
    return result


def ignore_patterns() -> list[str]:
    lines = (REPO / ".dockerignore").read_text(encoding="utf-8").splitlines()
    return [line.strip() for line in lines if line.strip() and not line.startswith("#")]


def ignored(relative: str, patterns: list[str]) -> bool:
    """Docker's .dockerignore matching (Go filepath.Match, with ``**``) for the patterns we use."""
    parts = PurePosixPath(relative).parts
    for pattern in patterns:
        if pattern.startswith("**/"):
            tail = pattern[3:]
            if any(fnmatch.fnmatchcase(part, tail) for part in parts):
                return True
        else:
            depth = len(PurePosixPath(pattern).parts)
            if fnmatch.fnmatchcase("/".join(parts[:depth]), pattern.rstrip("/")):
                return True
    return False


def copies() -> list[tuple[list[str], str]]:
    """(sources, destination) of every COPY from the build context (not those between stages)."""
    result = []
    for keyword, args in instructions():
        if keyword == "COPY":
            words = shlex.split(args)
            if not any(w.startswith("--from") for w in words):
                result.append((words[:-1], words[-1]))
    return result


def stages() -> list[list[Instruction]]:
    """The instructions of each stage (a FROM starts one; ARGs before the first FROM are left out)."""
    result: list[list[Instruction]] = []
    for keyword, args in instructions():
        if keyword == "FROM":
            result.append([])
        if result:
            result[-1].append((keyword, args))
    return result


def workdirs() -> list[str]:
    return [args for keyword, args in instructions() if keyword == "WORKDIR"]


def test_base_image_is_a_debian_bookworm_given_as_an_argument() -> None:
    """Debian bookworm's python3 is 3.11, the supported Python; no registry image is required."""
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    assert pyproject["project"]["requires-python"] == ">=3.11"
    keyword, args = instructions()[0]
    assert (keyword, args) == ("ARG", "BASE_IMAGE=debian:bookworm-slim")
    assert [s[0][1].split()[0] for s in stages()] == ["${BASE_IMAGE}", "${BASE_IMAGE}"]
    assert "# syntax=" not in (REPO / "Dockerfile").read_text(encoding="utf-8")


def test_final_stage_has_what_the_package_calls_and_no_compiler() -> None:
    """exiftool (dataset tags) and Mesa's offscreen GL (reconstruct) in the image; the compiler and
    pip's build files stay in the build stage, only the venv and the example sites come over."""
    build, final = stages()
    installed = " ".join(args for keyword, args in final if keyword == "RUN")
    # libgl1: glcontext's EGL backend loads libGL.so.1 too, and no EGL package depends on it.
    packages = ("python3", "libimage-exiftool-perl", "libegl1", "libegl-mesa0", "libgl1", "libgl1-mesa-dri")
    for package in packages:
        assert f" {package} " in f" {installed} ", package
    assert "build-essential" not in installed and "pip install" not in installed
    assert "build-essential" in " ".join(args for keyword, args in build if keyword == "RUN")
    moved = [shlex.split(args) for keyword, args in final if keyword == "COPY"]
    assert moved and all(words[0] == "--from=build" for words in moved)
    assert {words[1] for words in moved} == {"/opt/venv", "/opt/archcapture/examples"}
    assert any("exiftool -ver" in args for keyword, args in final if keyword == "RUN")


def test_copied_files_exist_and_are_not_ignored() -> None:
    patterns = ignore_patterns()
    for sources, _ in copies():
        for source in sources:
            path = REPO / source
            assert path.exists(), f"COPY {source}: not in the repository"
            assert not ignored(source.rstrip("/"), patterns), f"COPY {source}: excluded by .dockerignore"


def test_every_package_and_the_readme_are_copied() -> None:
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    copied = {source.rstrip("/") for sources, _ in copies() for source in sources}
    packages = {name.rstrip("*") for name in pyproject["tool"]["setuptools"]["packages"]["find"]["include"]}
    assert packages <= copied
    assert {"pyproject.toml", pyproject["project"]["readme"], "examples"} <= copied


def _build_context(dest: Path) -> Path:
    """The image's /opt/archcapture after the COPY lines, from the context .dockerignore leaves."""
    patterns = ignore_patterns()
    workdir = dest / "opt-archcapture"
    workdir.mkdir()
    for sources, target in copies():
        for source in sources:
            src = REPO / source
            if src.is_dir():
                destination = workdir / target
                for file in src.rglob("*"):
                    relative = file.relative_to(REPO).as_posix()
                    if file.is_file() and not ignored(relative, patterns):
                        out = destination / file.relative_to(src)
                        out.parent.mkdir(parents=True, exist_ok=True)
                        shutil.copy2(file, out)
            else:
                out = workdir / target / src.name if target.endswith("/") else workdir / target
                shutil.copy2(src, out)
    return workdir


def test_the_build_context_builds_the_package(tmp_path: Path) -> None:
    """``pip install .`` in the image builds from this tree: setuptools must find every package."""
    workdir = _build_context(tmp_path)
    assert not list(workdir.rglob("__pycache__")), ".dockerignore must drop byte code"
    assert not (workdir / "tests").exists()
    subprocess.run(
        [
            sys.executable,
            "-W",
            "ignore",
            "-c",
            "from setuptools import setup; setup()",
            "-q",
            "egg_info",
            "--egg-base",
            str(tmp_path),
        ],
        cwd=workdir,
        check=True,
        capture_output=True,
        timeout=60,
    )
    info = tmp_path / "archcapture.egg-info"
    top_level = set((info / "top_level.txt").read_text().split())
    packages = {
        "archcapture", "missions", "planning", "executor", "simulator", "viewer", "dataset", "reconstruction",
        "district",
    }
    assert top_level == packages
    assert "archcapture = archcapture.cli:main" in (info / "entry_points.txt").read_text()
    sources = (info / "SOURCES.txt").read_text().split()
    assert "archcapture/cli.py" in sources and "executor/cli.py" in sources


def test_run_steps_are_valid_shell_and_the_install_check_runs() -> None:
    runs = [args for keyword, args in instructions() if keyword == "RUN"]
    assert runs
    for command in runs:
        subprocess.run(["bash", "-n", "-c", command], check=True, timeout=10)
    install = next(c for c in runs if "pip install" in c)
    assert "python -m pip install ." in install
    # The check after the install: the entry point runs (here from the project's venv).
    check = install.split("&&")[-1].split()
    assert check[0] == "archcapture"
    exe = Path(sys.executable).parent / "archcapture"
    result = subprocess.run([str(exe), *check[1:]], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "archcapture" in result.stdout


def test_entrypoint_and_default_command() -> None:
    by_keyword = dict(instructions())
    assert json.loads(by_keyword["ENTRYPOINT"]) == ["archcapture"]
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    assert "archcapture" in pyproject["project"]["scripts"]
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(json.loads(by_keyword["CMD"]))
    assert exc.value.code == 0  # "--help"


def test_image_finds_the_example_sites(monkeypatch: pytest.MonkeyPatch) -> None:
    """The Dockerfile points ARCHCAPTURE_SITES at the copied examples; demo honours the variable."""
    env_line = next(
        args for keyword, args in instructions() if keyword == "ENV" and "ARCHCAPTURE_SITES" in args
    )
    value = next(w.split("=", 1)[1] for w in shlex.split(env_line) if w.startswith("ARCHCAPTURE_SITES="))
    workdir = next(w for w in workdirs() if w.startswith("/opt"))
    assert value == f"{workdir}/examples/sites"
    monkeypatch.setenv("ARCHCAPTURE_SITES", str(REPO / "examples" / "sites"))
    assert find_sites_dir() == REPO / "examples" / "sites"


def test_the_image_user_matches_compose() -> None:
    run = next(args for keyword, args in instructions() if keyword == "RUN" and "useradd" in args)
    uid = shlex.split(run)[shlex.split(run).index("--uid") + 1]
    compose = interpolate(load_compose(), {k: v for k, v in dotenv().items() if k != "ARCHCAPTURE_UID"})
    assert compose["services"]["executor"]["user"].split(":")[0] == uid
    assert Path(next(a for k, a in instructions() if k == "USER")).name == "archcapture"
