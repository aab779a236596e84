"""Viewer test helpers and the one real `archcapture plan` of the synthetic box they share."""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BOX = REPO / "examples" / "sites" / "synthetic-box" / "site.yaml"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"]


def run_cli(*args: str, timeout: float = 180) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "archcapture", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
    )


@pytest.fixture(scope="session")
def planned(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The output folder of ``archcapture plan`` on the synthetic box (with its 3-D view)."""
    out = tmp_path_factory.mktemp("plan") / "plan"
    result = run_cli("plan", str(BOX), "-o", str(out), "--no-progress")
    assert result.returncode == 0, result.stderr
    return out


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    """Headless chromium, closed after each module that uses it: while playwright's sync API is
    open it keeps an asyncio loop running on the main thread, so every later ``asyncio.run`` in
    the process (the flight tests, in the same pytest-xdist worker) fails "cannot be called from a
    running event loop"."""
    assert Path(CHROMIUM).exists(), "chromium is not installed: run 'make chromium' (make test does)"
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        yield b
        b.close()
