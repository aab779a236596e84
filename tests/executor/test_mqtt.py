"""The MQTT bridge against a real mosquitto: status + will, commands refused or accepted, reconnects."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import aiomqtt
import pytest
from executor_fixtures import Broker, run_async

from executor.control import Hub
from executor.messages import CommandReply, Progress, Status
from executor.mqtt import MqttBridge
from executor.settings import MqttBroker

pytestmark = pytest.mark.timeout(60)

VID = "t1"
ROOT = f"archcapture/v1/{VID}"


def _conf(b: Broker, password: str | None = None) -> MqttBroker:
    return MqttBroker(hostname="127.0.0.1", port=b.port, username=b.username, password=password or b.password)


async def _next(
    messages: aiomqtt.client.MessagesIterator,
    topic: str,
    timeout_s: float = 10.0,
    where: callable | None = None,
) -> dict:  # type: ignore[valid-type]
    async with asyncio.timeout(timeout_s):
        async for message in messages:
            if message.topic.matches(topic):
                data = json.loads(message.payload)  # type: ignore[arg-type]
                if where is None or where(data):
                    return data  # type: ignore[no-any-return]
    raise AssertionError("unreachable")


def _operator(b: Broker, password: str | None = None) -> aiomqtt.Client:
    return aiomqtt.Client(
        "127.0.0.1",
        b.port,
        username=b.username,
        password=password or b.password,
        identifier="operator",
        timeout=5,
    )


@run_async
async def test_status_commands_and_replies(broker: Broker) -> None:
    hub = Hub(token="tok")
    hub.set_phase("surveying")
    async with _operator(broker) as op:
        await op.subscribe(f"{ROOT}/#", qos=1)
        async with MqttBridge(broker=_conf(broker), vehicle_id=VID, hub=hub) as bridge:
            status = await _next(op.messages, f"{ROOT}/status")
            assert status["state"] == "online" and status["vehicle_id"] == VID
            await asyncio.wait_for(bridge.connected.wait(), 5)
            # garbage, unknown, unauthorised, unsafe: each answered with an error, none queued
            for payload in (
                b"\x00garbage",
                b'{"command": "fly-into-the-sun", "token": "tok"}',
                b'{"command": "pause", "id": "a"}',
                b'{"command": "pause", "token": "bad", "id": "b"}',
                b'{"command": "continue", "token": "tok", "id": "c"}',
            ):
                await op.publish(f"{ROOT}/cmd", payload, qos=1)
                reply = CommandReply.model_validate(await _next(op.messages, f"{ROOT}/cmd/reply"))
                assert not reply.accepted and reply.error, payload
            assert hub.take({"pause", "continue"}) is None
            await op.publish(f"{ROOT}/cmd", b'{"command": "pause", "token": "tok", "id": "ok"}', qos=1)
            reply = CommandReply.model_validate(await _next(op.messages, f"{ROOT}/cmd/reply"))
            assert reply.accepted and reply.id == "ok" and reply.phase == "surveying"
            assert hub.take({"pause"}) is not None
            hub.report("progress", Progress(phase="surveying", flight=1, photos_done=3, photos_total=9))
            progress = await _next(op.messages, f"{ROOT}/progress")
            assert progress["photos_done"] == 3
            hub.event("battery_swap", "swap now")
            event = await _next(op.messages, f"{ROOT}/event")
            assert event["kind"] == "battery_swap"
        # a clean exit leaves "offline" retained
        status = await _next(op.messages, f"{ROOT}/status", where=lambda d: d["state"] == "offline")
        assert status["phase"] == "surveying"


@run_async
async def test_a_flush_that_runs_out_of_time_still_leaves_offline_retained(
    broker: Broker, caplog: pytest.LogCaptureFixture
) -> None:
    """A clean exit suppresses the broker's last will, so the executor must say ``offline`` itself
    even when sending the queued backlog used up the flush's deadline (a loaded machine, a slow
    link): otherwise the retained status says ``online`` for a vehicle that is gone. And the exit
    ends: a cancellation lost in aiomqtt's acknowledgement wait (Python 3.11's ``wait_for``) left
    the bridge waiting for a task that never stopped, about one clean exit in four (now cut short
    by the bridge's own bound, which says so): eight in a row must end on their own."""
    for attempt in range(8):
        hub = Hub()
        try:
            async with asyncio.timeout(15):  # connecting, then the exit
                async with MqttBridge(broker=_conf(broker), vehicle_id=VID, hub=hub, flush_s=0.0) as bridge:
                    await bridge.connected.wait()
                    for i in range(300):  # queued at the moment of exit: the flush cannot send them in 0 s
                        hub.event("note", f"backlog {i}")
        except TimeoutError:
            raise AssertionError(f"bridge {attempt + 1}: connecting and exiting took more than 15 s") from None
        async with _operator(broker) as op:  # a newcomer reads what the broker keeps
            await op.subscribe(f"{ROOT}/status", qos=1)
            status = await _next(op.messages, f"{ROOT}/status")
        assert status["state"] == "offline", attempt
        stuck = [r.getMessage() for r in caplog.records if "did not stop" in r.getMessage()]
        assert not stuck, f"bridge {attempt + 1}: {stuck}"


@run_async
async def test_last_will_marks_a_killed_executor_offline(broker: Broker, tmp_path: Path) -> None:
    script = tmp_path / "bridge.py"
    script.write_text(
        textwrap.dedent(f"""
        import asyncio
        from executor.control import Hub
        from executor.mqtt import MqttBridge
        from executor.settings import MqttBroker
        async def main():
            b = MqttBroker(hostname="127.0.0.1", port={broker.port}, username="op", password="s3cret")
            async with MqttBridge(broker=b, vehicle_id="{VID}", hub=Hub()) as bridge:
                await bridge.connected.wait()
                print("up", flush=True)
                await asyncio.sleep(60)
        asyncio.run(main())
    """)
    )
    async with _operator(broker) as op:
        await op.subscribe(f"{ROOT}/status", qos=1)
        proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE)
        try:
            assert proc.stdout is not None
            await asyncio.wait_for(asyncio.to_thread(proc.stdout.readline), 20)
            await _next(op.messages, f"{ROOT}/status", where=lambda d: d["state"] == "online")
            proc.kill()  # no goodbye: the broker publishes the will after the keepalive runs out
            status = await _next(
                op.messages, f"{ROOT}/status", timeout_s=30, where=lambda d: d["state"] == "offline"
            )
            assert Status.model_validate(status).vehicle_id == VID
        finally:
            proc.kill()
            proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()


@run_async
async def test_broker_restart_reconnects_and_republishes(broker: Broker) -> None:
    hub = Hub()
    hub.set_phase("surveying")
    async with MqttBridge(broker=_conf(broker), vehicle_id=VID, hub=hub, max_backoff_s=0.5) as bridge:
        await asyncio.wait_for(bridge.connected.wait(), 5)
        hub.report("progress", Progress(phase="surveying", flight=2, photos_done=5, photos_total=9))
        broker.stop()
        await asyncio.sleep(0.5)
        for k in range(50):  # reports while the broker is away: must not block or raise
            hub.event("tick", f"event {k}")
        broker.start()
        async with _operator(broker) as op:
            await op.subscribe(f"{ROOT}/#", qos=1)
            status = await _next(op.messages, f"{ROOT}/status", timeout_s=15)
            assert status["state"] == "online"
            progress = await _next(op.messages, f"{ROOT}/progress", timeout_s=15)
            assert progress["flight"] == 2 and progress["photos_done"] == 5
        assert bridge.connections >= 2


@run_async
async def test_wrong_password_is_refused_by_the_broker(broker: Broker) -> None:
    with pytest.raises(aiomqtt.MqttError):
        async with _operator(broker, password="wrong"):
            pass
    hub = Hub()
    async with MqttBridge(
        broker=_conf(broker, password="wrong"), vehicle_id=VID, hub=hub, max_backoff_s=0.2
    ) as b:
        await asyncio.sleep(1.0)
        assert not b.connected.is_set() and b.connections == 0


@run_async
async def test_tls_broker_with_a_private_ca(tmp_path: Path) -> None:
    """mqtts:// with the CA file from the settings: the bridge connects, its status goes out.

    (A refused handshake is not tested here: paho leaks the failed TLS socket, which pytest reports.)
    """
    import getpass
    import shutil

    from executor.settings import load_settings
    from executor_fixtures import MOSQUITTO, free_port

    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")

    def run(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=tmp_path)

    run(
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-days",
        "2",
        "-subj",
        "/CN=test-ca",
        "-keyout",
        "ca.key",
        "-out",
        "ca.crt",
    )
    run(
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-subj",
        "/CN=localhost",
        "-keyout",
        "server.key",
        "-out",
        "server.csr",
    )
    (tmp_path / "ext.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    run(
        "x509",
        "-req",
        "-in",
        "server.csr",
        "-CA",
        "ca.crt",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-days",
        "2",
        "-out",
        "server.crt",
        "-extfile",
        "ext.cnf",
    )
    port = free_port()
    passwd = tmp_path / "passwd"
    subprocess.run(
        ["mosquitto_passwd", "-b", "-c", str(passwd), "op", "s3cret"], check=True, capture_output=True
    )
    conf = tmp_path / "tls.conf"
    conf.write_text(
        f"listener {port} 127.0.0.1\ncafile {tmp_path}/ca.crt\ncertfile {tmp_path}/server.crt\n"
        f"keyfile {tmp_path}/server.key\nallow_anonymous false\npassword_file {passwd}\npersistence false\n"
        f"user {getpass.getuser()}\n"
    )
    tls_broker = Broker(port, "op", "s3cret", conf, None)  # type: ignore[arg-type]
    assert Path(MOSQUITTO).exists()
    tls_broker.start()
    try:
        url = f"mqtts://op:s3cret@localhost:{port}"
        good = load_settings(None, mqtt=url, mqtt_ca_file=str(tmp_path / "ca.crt")).mqtt_broker()
        assert good is not None and good.tls
        async with MqttBridge(broker=good, vehicle_id=VID, hub=Hub()) as bridge:
            await asyncio.wait_for(bridge.connected.wait(), 10)
            assert bridge.connections == 1
    finally:
        tls_broker.stop()


@run_async
async def test_broker_acl_denying_a_topic_leaves_the_rest_working(tmp_path: Path) -> None:
    """An ACL that forbids the executor one topic (progress): the broker drops those messages and
    nothing else changes; status, events and command replies still flow, and the bridge stays up."""
    import getpass
    import shutil as _shutil

    from executor_fixtures import MOSQUITTO, free_port

    if not Path(MOSQUITTO).exists() or _shutil.which("mosquitto_passwd") is None:
        pytest.skip("mosquitto is not installed (make mosquitto)")
    port = free_port()
    passwd = tmp_path / "passwd"
    for i, (user, pw) in enumerate((("op", "s3cret"), ("exec", "e1"))):
        flags = ["-b", "-c"] if i == 0 else ["-b"]
        subprocess.run(["mosquitto_passwd", *flags, str(passwd), user, pw], check=True, capture_output=True)
    acl = tmp_path / "acl"
    acl.write_text(
        textwrap.dedent(
            f"""\
            user op
            topic readwrite #
            user exec
            topic write {ROOT}/status
            topic write {ROOT}/event
            topic write {ROOT}/telemetry
            topic write {ROOT}/geotag
            topic write {ROOT}/cmd/reply
            topic read {ROOT}/cmd
            """
        ),
        encoding="utf-8",
    )
    conf = tmp_path / "mosquitto.conf"
    conf.write_text(
        f"listener {port} 127.0.0.1\nallow_anonymous false\npassword_file {passwd}\nacl_file {acl}\n"
        f"persistence false\nuser {getpass.getuser()}\n",
        encoding="utf-8",
    )
    b = Broker(port, "op", "s3cret", conf, None)  # type: ignore[arg-type]
    b.start()
    try:
        hub = Hub(token="tok")
        hub.set_phase("surveying")
        executor_login = MqttBroker(hostname="127.0.0.1", port=port, username="exec", password="e1")
        async with _operator(b) as op:
            await op.subscribe(f"{ROOT}/#", qos=1)
            async with MqttBridge(broker=executor_login, vehicle_id=VID, hub=hub) as bridge:
                await asyncio.wait_for(bridge.connected.wait(), 5)
                assert (await _next(op.messages, f"{ROOT}/status"))["state"] == "online"
                hub.report("progress", Progress(phase="surveying", flight=1, photos_done=3, photos_total=9))
                hub.event("battery_swap", "swap now")
                # the event (allowed) arrives; the progress (denied) published just before it does not
                seen: list[str] = []
                async with asyncio.timeout(10):
                    async for message in op.messages:
                        seen.append(str(message.topic))
                        if message.topic.matches(f"{ROOT}/event"):
                            break
                assert f"{ROOT}/progress" not in seen, seen
                await op.publish(f"{ROOT}/cmd", b'{"command": "pause", "token": "tok", "id": "acl"}', qos=1)
                reply = CommandReply.model_validate(await _next(op.messages, f"{ROOT}/cmd/reply"))
                assert reply.accepted and reply.id == "acl"
                assert bridge.connected.is_set() and bridge.connections == 1
    finally:
        b.stop()
