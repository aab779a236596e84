"""``--ray-address``: a district planned through Ray's client on a real ``ray start --head``, and the
addresses where no Ray answers, each ending in one line naming the address, exit 2, well inside 30 s.

The head listens on loopback ports chosen free for the run, uses token authentication (Ray's
default: the token is a file both the head and the command read through ``RAY_AUTH_TOKEN_PATH``)
and is started with ``--block`` in a session of its own, so the test stops exactly the
processes it started (``ray stop`` would stop every Ray on the machine). The head's tests are
opt-in (``ARCHCAPTURE_TEST_RAY_HEAD=1``, over a minute); the dead addresses run by default.
"""

from __future__ import annotations

import contextlib
import doctest
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_district import FIVE, write_site  # tests/district is on sys.path (pytest prepend mode)

import district.ray_connect
from district.ray_connect import host_port

REPO = Path(__file__).resolve().parents[2]
THREE = FIVE[:3]
HEAD_ENV = "ARCHCAPTURE_TEST_RAY_HEAD"  # opt-in: start a real Ray head (~20 s) and plan on it (~40-70 s)
ANSWER_WITHIN_S = 30.0  # the bound for an address where nothing answers, start-up included


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def answers(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1):
            return True
    except OSError:
        return False


def plan(
    site: Path, out: Path, address: str, env: dict[str, str]
) -> tuple[subprocess.CompletedProcess[str], float]:
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "archcapture", "plan", str(site), "-o", str(out), "--report", "none",
         "--no-progress", "--ray-address", address],
        capture_output=True, text=True, timeout=400, cwd=REPO, env={**os.environ, **env},
    )  # fmt: skip
    return done, time.perf_counter() - t0


@pytest.fixture(scope="module")
def token_env() -> Iterator[dict[str, str]]:
    folder = Path(tempfile.mkdtemp(prefix="ac-ray-"))  # short: Ray's unix sockets live under it
    token = folder / "auth_token"
    token.write_text(secrets.token_hex(32), encoding="utf-8")
    yield {"RAY_AUTH_TOKEN_PATH": str(token), "RAY_USAGE_STATS_ENABLED": "0", "PYTHONPATH": str(REPO)}
    shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def ray_head(token_env: dict[str, str]) -> Iterator[int]:
    """A real Ray head on loopback; yields its client port; stops its own process group afterwards."""
    if os.environ.get(HEAD_ENV) != "1":
        pytest.skip(f"a real Ray head takes over a minute on a loaded machine: opt in with {HEAD_ENV}=1")
    if shutil.which("ray", path=str(Path(sys.executable).parent)) is None:
        pytest.skip("the ray command is not installed next to this Python (pip install 'ray[client]')")
    gcs, client = free_port(), free_port()
    temp = Path(token_env["RAY_AUTH_TOKEN_PATH"]).parent / "t"
    log = temp.parent / "head.log"
    with log.open("w", encoding="utf-8") as log_file:
        head = subprocess.Popen(
            [str(Path(sys.executable).parent / "ray"), "start", "--head", "--block",
             "--node-ip-address=127.0.0.1", f"--port={gcs}", f"--ray-client-server-port={client}",
             "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={temp}"],
            stdout=log_file, stderr=subprocess.STDOUT, text=True, start_new_session=True,
            env={**os.environ, **token_env},
        )  # fmt: skip
    try:
        deadline = time.monotonic() + 90
        while not answers(client):
            if head.poll() is not None:
                pytest.fail(f"ray start --head exited {head.returncode}: {log.read_text()[-2000:]}")
            if time.monotonic() > deadline:
                pytest.fail("the Ray head's client port did not open within 90 s")
            time.sleep(0.5)
        yield client
    finally:
        stop_group(head)


def stop_group(head: subprocess.Popen[str]) -> None:
    """SIGTERM to the head's session (its GCS, raylet, workers; what ``ray stop`` sends), then SIGKILL.

    ``ray start --block`` counts a SIGTERM-ed child as a graceful exit and keeps waiting, so it
    is killed last, with whatever did not stop in the grace period.
    """
    with contextlib.suppress(ProcessLookupError):
        os.killpg(head.pid, signal.SIGTERM)
    time.sleep(5)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(head.pid, signal.SIGKILL)
    head.wait(timeout=30)


def test_a_district_plans_over_ray_client_on_a_real_head(
    ray_head: int, token_env: dict[str, str], tmp_path: Path
) -> None:
    site = write_site(tmp_path / "site", THREE)
    out = tmp_path / "out"
    done, _ = plan(site, out, f"ray://127.0.0.1:{ray_head}", token_env)
    assert done.returncode == 0, done.stdout + done.stderr
    for building in THREE:
        assert (out / building / "survey.json").is_file(), building
        assert list((out / building).rglob("*.plan")), building
    summary = (out / "district.json").read_text(encoding="utf-8")
    assert '"ray ' in summary  # planned on Ray (not --serial)


def test_the_head_without_its_token_is_refused_in_one_line(
    ray_head: int, token_env: dict[str, str], tmp_path: Path
) -> None:
    wrong = tmp_path / "wrong_token"
    wrong.write_text(secrets.token_hex(32), encoding="utf-8")
    address = f"ray://127.0.0.1:{ray_head}"
    done, took = plan(write_site(tmp_path / "site", THREE), tmp_path / "out", address,
                      {**token_env, "RAY_AUTH_TOKEN_PATH": str(wrong)})  # fmt: skip
    assert done.returncode != 0
    assert "Traceback" not in done.stderr, done.stderr
    assert took < ANSWER_WITHIN_S + 30, took  # a wrong token is not the case; only bounded
    last = done.stderr.strip().splitlines()[-1]
    assert address in last, done.stderr


def _silent_listener() -> tuple[socket.socket, threading.Event]:
    """A port that accepts TCP connections and never says a word (a firewall's tarpit, a wrong service)."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    stop = threading.Event()
    held: list[socket.socket] = []

    def hold() -> None:
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(server.accept()[0])
            except OSError:
                continue
        for conn in held:
            conn.close()

    threading.Thread(target=hold, daemon=True).start()
    return server, stop


@pytest.mark.parametrize("kind", ["ray-client-closed", "gcs-closed", "ray-client-silent", "gcs-silent"])
def test_an_address_where_no_ray_answers_fails_in_one_line_within_30_s(
    kind: str, token_env: dict[str, str], tmp_path: Path
) -> None:
    silent, stop = _silent_listener() if kind.endswith("silent") else (None, None)
    port = silent.getsockname()[1] if silent is not None else free_port()
    address = f"ray://127.0.0.1:{port}" if kind.startswith("ray-client") else f"127.0.0.1:{port}"
    try:
        done, took = plan(write_site(tmp_path / "site", THREE), tmp_path / "out", address, token_env)
    finally:
        if stop is not None and silent is not None:
            stop.set()
            silent.close()
    assert done.returncode == 2, done.stdout + done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    assert took < ANSWER_WITHIN_S, f"{took:.1f} s"
    errors = [line for line in done.stderr.splitlines() if "error" in line.lower()]
    assert len(errors) == 1 and address in errors[0], done.stderr
    assert not list((tmp_path / "out").glob("*/survey.json"))  # nothing was planned elsewhere instead


def test_host_port_reads_every_address_form() -> None:
    assert host_port("ray://10.1.2.3") == ("10.1.2.3", 10001)
    assert host_port("ray://head.example:20001") == ("head.example", 20001)
    assert host_port("head:6380") == ("head", 6380)
    assert host_port("[fe80::1]:7000") == ("fe80::1", 7000)
    result = doctest.testmod(district.ray_connect)
    assert result.attempted > 0 and result.failed == 0
