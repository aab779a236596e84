"""The simulator as a process: command line, readiness line, signals, truth log, control port."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import wait_until

from simulator import control
from simulator.testing import free_udp_port, running_simulator


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--fault", "explode:at=1"], "unknown fault 'explode'"),
        (["--fault", "deny:count=1"], "'cmd' is required"),
        (["--home", "47.3,8.5"], "--home must be LAT,LON,ALT_AMSL"),
        (["--speed", "0"], "must be > 0"),
        (["--camera", "usb"], "invalid choice"),
        (["--sih", "--wind", "3,0"], "SIH has no wind and no GNSS drift"),
        (["--sih", "--gps-noise-m", "2"], "SIH has no wind and no GNSS drift"),
    ],
)
def test_bad_arguments_exit_2_with_one_clear_line(args: list[str], needle: str) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "simulator", *args], capture_output=True, text=True, timeout=20
    )
    assert proc.returncode == 2
    assert needle in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_ready_line_then_clean_exit_on_signal_within_a_second(tmp_path: Path, sig: signal.Signals) -> None:
    truth = tmp_path / "truth.jsonl"
    api = free_udp_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "simulator", "--api-port", str(api), "--no-gcs", "--truth-log", str(truth)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith(f"simulator ready api=127.0.0.1:{api}")
        time.sleep(0.3)
        start = time.monotonic()
        proc.send_signal(sig)
        assert proc.wait(timeout=5) == 0
        assert time.monotonic() - start < 1.0
    finally:
        if proc.poll() is None:
            proc.kill()
        if proc.stdout is not None:
            proc.stdout.close()
    events = [json.loads(line)["event"] for line in truth.read_text().splitlines()]
    assert events[0] == "start" and events[-1] == "stop"


def test_control_port_state_faults_and_errors() -> None:
    with running_simulator(speed=10, no_gcs=True, swap_s=1e6, faults=["battery_drop:at=1,to=0.5"]) as sim:
        state = sim.state()
        assert state["mode"] == "AUTO.LOITER" and state["armed"] is False and state["landed"] is True
        assert wait_until(lambda: sim.state()["battery"] == pytest.approx(0.5), 3.0)  # scheduled fault ran
        assert sim.control({"fault": "miss_capture", "count": 2}) == {"ok": True}
        bad = sim.control({"fault": "deny"})
        assert bad["ok"] is False and "'cmd' is required" in bad["error"]
        bad = sim.control({"fault": "battery_drop", "to": "low"})
        assert bad["ok"] is False and "'to' must be a number" in bad["error"]
        assert sim.control({"hello": 1})["ok"] is False
        assert sim.control({"param": "RTL_RETURN_ALT", "value": 40}) == {"ok": True}
        records = sim.truth()
        assert [r["fault"] for r in records if r["event"] == "fault_injected"] == [
            "battery_drop",
            "miss_capture",
        ]


def test_running_simulator_leaves_no_process_behind() -> None:
    with running_simulator(speed=10, no_gcs=True) as sim:
        pid = sim.process.pid
        port = sim.control_port
        assert control.send(port, {"query": "state"})["ok"]
    assert sim.process.poll() is not None
    with pytest.raises(control.ControlError):
        control.send(port, {"query": "state"}, timeout_s=0.5)
    assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text().lower()


def test_archcapture_sim_passes_arguments_through() -> None:
    code = "import sys; from archcapture.cli import main; sys.exit(main(['sim', '--speed', '-1']))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and "must be > 0" in proc.stderr
