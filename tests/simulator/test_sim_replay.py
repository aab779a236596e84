"""Replay the client side of recorded MAVSDK <-> PX4 SITL handshakes and compare the answers.

The fixture (``data/replay_handshakes.json``, built from the capture by
``data/build_replay_fixture.py``) holds what MAVSDK sent and what PX4 1.17 answered. Each test
sends the same client messages to the simulator over UDP and requires the same answers: message
types, order, sequence numbers and result codes (not timing).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from conftest import RawClient, message_from_fields
from pymavlink.dialects.v20 import development as mavlink

FIXTURE = json.loads((Path(__file__).parent / "data" / "replay_handshakes.json").read_text())
MISSION_ANSWERS = {
    "MISSION_REQUEST_INT",
    "MISSION_REQUEST",
    "MISSION_ACK",
    "MISSION_COUNT",
    "MISSION_ITEM_INT",
}


def _summary(msg: mavlink.MAVLink_message) -> dict[str, Any]:
    out: dict[str, Any] = {"msg": msg.get_type()}
    for key in ("seq", "count", "command", "frame"):
        if hasattr(msg, key):
            out[key] = getattr(msg, key)
    if msg.get_type() == "MISSION_ACK":
        out["result"] = int(msg.type)
    return out


def replay_transfer(client: RawClient, transfer: dict[str, Any]) -> list[dict[str, Any]]:
    """Play one recorded transfer interactively: answer each request with the recorded item."""
    recorded = transfer["client"]
    by_seq = {m["seq"]: m for m in recorded if m["msg"] in ("MISSION_ITEM_INT", "MISSION_ITEM")}
    requests = [m for m in recorded if m["msg"] in ("MISSION_REQUEST_INT", "MISSION_REQUEST")]
    answers: list[dict[str, Any]] = []
    client.drain()
    client.send(message_from_fields(recorded[0]["msg"], recorded[0]))
    for _ in range(len(transfer["px4"]) + 2):
        msg = client.recv(2.0, MISSION_ANSWERS)
        if msg is None:
            break
        answers.append(_summary(msg))
        kind = msg.get_type()
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            client.send(message_from_fields(by_seq[msg.seq]["msg"], by_seq[msg.seq]))
        elif kind in ("MISSION_COUNT", "MISSION_ITEM_INT") and transfer["kind"] == "download":
            if requests:
                req = requests.pop(0)
                client.send(message_from_fields(req["msg"], req))
            else:
                ack = next(m for m in recorded if m["msg"] == "MISSION_ACK")
                client.send(message_from_fields("MISSION_ACK", ack))
                break
        elif kind == "MISSION_ACK":
            break
    return answers


def test_mission_handshakes_match_px4(raw_sim: Any) -> None:
    """Uploads (NO_SPACE, 99 items, single-command missions, CONDITION_YAW rejection) and downloads."""
    _, client = raw_sim
    transfers = FIXTURE["upload_transfers"]
    assert len(transfers) >= 20
    mismatches = []
    for index, transfer in enumerate(transfers):
        answers = replay_transfer(client, transfer)
        if answers != transfer["px4"]:
            mismatches.append((index, transfer["px4"][-3:], answers[-3:]))
    assert not mismatches, mismatches
    results = [t["px4"][-1].get("result") for t in transfers if t["kind"] == "upload"]
    assert 4 in results and 3 in results and 0 in results  # NO_SPACE, UNSUPPORTED, ACCEPTED were exercised


def test_command_acks_match_px4(raw_sim: Any) -> None:
    """136 commands of the 'pre' phase (gimbal control, camera probes, REQUEST_MESSAGE...) in order."""
    _, client = raw_sim
    mismatches = []
    for entry in FIXTURE["pre_commands"]:
        fields = entry["client"]
        expected = entry["acks"]
        params = [fields[f"param{i}"] for i in range(1, 8)]
        got = client.command(
            fields["command"],
            params,
            fields["target_component"],
            acks=max(1, len(expected)),
            timeout_s=1.5 if expected else 0.15,
        )
        if got != expected:
            mismatches.append((fields["command"], fields["param1"], expected, got))
    assert not mismatches, mismatches


def test_arm_and_mission_mode_acks_match_px4(raw_sim: Any) -> None:
    """Arm then DO_SET_MODE(MISSION): PX4 acks the mode command twice, both ACCEPTED."""
    _, client = raw_sim
    ok_mavsdk = next(
        t for t in FIXTURE["upload_transfers"] if t["kind"] == "upload" and len(t["client"]) == 43
    )
    assert replay_transfer(client, ok_mavsdk)[-1] == {"msg": "MISSION_ACK", "result": 0}
    time.sleep(0.7)  # past the "start right after upload" window
    for entry in FIXTURE["flight_commands"]:
        fields = entry["client"]
        params = [fields[f"param{i}"] for i in range(1, 8)]
        assert client.command(fields["command"], params, acks=len(entry["acks"])) == entry["acks"]


def test_mission_start_right_after_upload_is_rejected_like_run0(raw_sim: Any) -> None:
    """run0 quirk: DO_SET_MODE(MISSION) 4 ms after an upload -> ACCEPTED then TEMPORARILY_REJECTED."""
    _, client = raw_sim
    ok_mavsdk = next(
        t for t in FIXTURE["upload_transfers"] if t["kind"] == "upload" and len(t["client"]) == 43
    )
    assert client.recv(5.0, {"HOME_POSITION"}) is not None  # armable once home is set
    assert replay_transfer(client, ok_mavsdk)[-1]["result"] == 0
    assert client.command(400, [1]) == [0]
    client.drain()
    assert client.command(176, [1, 4, 4], acks=2) == [0, 1]
    texts = []
    while (msg := client.recv(1.0, {"STATUSTEXT"})) is not None and len(texts) < 5:
        texts.append(msg.text)
    assert "Switching to Mission is currently not available" in texts
    hb = client.recv(2.0, {"HEARTBEAT"})
    assert hb is not None and hb.custom_mode != (4 << 16 | 4 << 24)  # still not in Mission


def _command_int(
    client: Any, command: int, frame: int, x: int, y: int, z: float, params: tuple = (0, 0, 0, 0)
) -> list[int]:
    """Send one COMMAND_INT and collect its acks (up to 1.5 s)."""
    client.send(mavlink.MAVLink_command_int_message(1, 1, frame, command, 0, 0, *params, x, y, z))
    results = []
    deadline = time.monotonic() + 1.5
    while not results and time.monotonic() < deadline:
        msg = client.recv(deadline - time.monotonic(), {"COMMAND_ACK"})
        if msg is not None and msg.command == command:
            results.append(int(msg.result))
    return results


def test_command_int_is_taken_in_the_global_int_frame_only_like_px4(raw_sim: Any) -> None:
    """PX4 1.17 (mavlink_receiver.cpp) refuses a COMMAND_INT in any frame but MAV_FRAME_GLOBAL_INT (5)
    with result 9 (UNSUPPORTED_MAV_FRAME): the executor's DO_SET_HOME in frame 0 got exactly that from
    PX4 SITL (recorded 2026-12-23, the box survey stopped before its first flight) while the simulator
    used to accept it. The refused command changes nothing; the same command in frame 5 is applied."""
    _, client = raw_sim
    home = client.recv(5.0, {"HOME_POSITION"})
    assert home is not None
    x, y = home.latitude, home.longitude
    wanted = home.altitude / 1000.0 + 1.5
    for frame in (0, 3, 6, 11):  # GLOBAL, GLOBAL_RELATIVE_ALT (+ its _INT twin), GLOBAL_TERRAIN_ALT_INT
        assert _command_int(client, 179, frame, x, y, wanted) == [9], f"frame {frame}"
    client.drain()
    unchanged = client.recv(5.0, {"HOME_POSITION"})
    assert unchanged is not None and abs(unchanged.altitude - home.altitude) < 20  # mm
    nan_bits = 0x7FF80000
    assert _command_int(client, 179, 5, nan_bits, nan_bits, wanted) == [2]  # NaN sent as int: DENIED
    assert _command_int(client, 179, 5, x, y, wanted) == [0]
    client.drain()
    moved = client.recv(5.0, {"HOME_POSITION"})
    assert moved is not None and abs(moved.altitude / 1000.0 - wanted) < 0.02
