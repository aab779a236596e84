"""The MQTT bridge (aiomqtt): status, telemetry, progress, geotags and events out; commands in.

Why it can never affect the flight: the flight only ever calls :meth:`Hub.report`, which puts a
message into this bridge's bounded queue and returns; the broker's state, slowness or absence
is handled in this bridge's own tasks (reconnect with backoff, the current status and progress
published again after each reconnect). A last will marks the vehicle ``offline`` (retained)
when the executor dies without saying goodbye.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import ssl
from collections.abc import Callable
from types import TracebackType

import aiomqtt
from pydantic import BaseModel

from executor.control import Hub
from executor.link import Snapshot
from executor.messages import Progress, Status, Telemetry, topic, utc_now
from executor.settings import MqttBroker

__all__ = ["MqttBridge"]

log = logging.getLogger("executor.mqtt")

_LEAVES = {"event": "event", "progress": "progress", "geotag": "geotag"}
_OFFLINE_S = 2.0  # the deadline of the last word, ``offline``, whatever the flush took
_CANCEL_S = 2.0  # after that, how long a cancelled bridge may take to end
MQTT_TIMEOUT_S = 5.0  # connect, subscribe, a publish's acknowledgement: later, the link is treated as broken


async def _publish(
    client: aiomqtt.Client, name: str, payload: str, *, qos: int = 1, retain: bool = False
) -> None:
    """``client.publish`` under a deadline of our own (``MQTT_TIMEOUT_S``), not aiomqtt's wait.

    aiomqtt waits for the broker's acknowledgement with ``asyncio.wait_for``, which in Python 3.11
    returns the result and drops a cancellation that arrives as the acknowledgement does. The task
    then went on as if never cancelled: the bridge's task group waited for it for good and the
    executor did not exit (7 of 25 clean exits with a backlog hung). Without a timeout aiomqtt
    simply awaits the acknowledgement, which a cancellation always reaches; ``asyncio.timeout``
    keeps the old bound, and an expired one is the same ``MqttError`` (reconnect) as before.
    """
    try:
        async with asyncio.timeout(MQTT_TIMEOUT_S):
            await client.publish(name, payload, qos=qos, retain=retain, timeout=math.inf)
    except TimeoutError:
        raise aiomqtt.MqttError(f"publishing {name} timed out after {MQTT_TIMEOUT_S:.0f} s") from None


class _Stopped(Exception):
    pass


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


class MqttBridge:
    """``async with MqttBridge(broker=..., vehicle_id=..., hub=...)``: runs until the block ends."""

    def __init__(
        self,
        *,
        broker: MqttBroker,
        vehicle_id: str,
        hub: Hub,
        snapshot: Callable[[], Snapshot | None] | None = None,
        telemetry_period_s: float = 1.0,
        queue_size: int = 2000,
        max_backoff_s: float = 10.0,
        flush_s: float = 2.0,
    ) -> None:
        if telemetry_period_s <= 0 or queue_size < 10 or flush_s < 0:
            raise ValueError("telemetry_period_s must be > 0, queue_size >= 10 and flush_s >= 0")
        self.broker = broker
        self.vehicle_id = vehicle_id
        self.hub = hub
        self.snapshot = snapshot
        self.telemetry_period_s = telemetry_period_s
        self.max_backoff_s = max_backoff_s
        self.flush_s = flush_s  # how long a clean exit may spend sending what is still queued
        self._out: asyncio.Queue[tuple[str, str, bool]] = asyncio.Queue(maxsize=queue_size)
        self._stop = asyncio.Event()
        self._status = Status(state="online", vehicle_id=vehicle_id, phase=hub.phase)
        self._progress: Progress | None = None
        self.connected = asyncio.Event()
        self.connections = 0
        self._task: asyncio.Task[None] | None = None
        hub.listen(self._on_report)

    # -- lifecycle --------------------------------------------------------------------------
    async def __aenter__(self) -> MqttBridge:
        self._task = asyncio.create_task(self._run(), name="executor.mqtt")
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._stop.set()
        if self._task is None:
            return
        # asyncio.wait, not a timeout round ``await task``: a timeout cancels the awaited task and
        # then waits for it to end, unbounded, which a task that lost a cancellation never does.
        bound = self.flush_s + _OFFLINE_S + 1.0
        done, _ = await asyncio.wait([self._task], timeout=bound)
        if not done:
            log.warning("MQTT bridge did not stop within %.1f s: cancelling it", bound)
            self._task.cancel()
            done, _ = await asyncio.wait([self._task], timeout=_CANCEL_S)
        if not done:  # asyncio.run cancels what is left, task by task, when the executor ends
            log.error("MQTT bridge still running %.1f s after its cancellation: left to the exit", _CANCEL_S)
            return
        with contextlib.suppress(asyncio.CancelledError):
            await self._task  # done: its exception, if any, is the caller's

    def _topic(self, leaf: str) -> str:
        return topic(self.vehicle_id, leaf)

    def _on_report(self, kind: str, payload: BaseModel) -> None:
        if kind == "status" and isinstance(payload, Status):
            self._status = payload.model_copy(update={"vehicle_id": self.vehicle_id})
            self._enqueue(self._topic("status"), self._status.model_dump_json(), retain=True)
        elif kind in _LEAVES:
            if isinstance(payload, Progress):
                self._progress = payload
            self._enqueue(self._topic(_LEAVES[kind]), payload.model_dump_json(), retain=False)

    def _enqueue(self, name: str, payload: str, *, retain: bool) -> None:
        if self._out.full():  # keep the newest: drop the oldest rather than block anyone
            with contextlib.suppress(asyncio.QueueEmpty):
                self._out.get_nowait()
        self._out.put_nowait((name, payload, retain))

    def _tls(self) -> ssl.SSLContext | None:
        if not self.broker.tls:
            return None
        context = ssl.create_default_context(cafile=str(self.broker.ca_file) if self.broker.ca_file else None)
        if self.broker.cert_file:
            context.load_cert_chain(
                str(self.broker.cert_file), str(self.broker.key_file) if self.broker.key_file else None
            )
        if self.broker.tls_insecure:
            context.check_hostname = False
            context.verify_mode = ssl.CERT_NONE
        return context

    def _client(self) -> aiomqtt.Client:
        offline = self._status.model_copy(update={"state": "offline"}).model_dump_json()
        return aiomqtt.Client(
            self.broker.hostname,
            self.broker.port,
            username=self.broker.username,
            password=self.broker.password,
            identifier=f"archcapture-{self.vehicle_id}-{os.getpid()}",
            will=aiomqtt.Will(self._topic("status"), offline, qos=1, retain=True),
            tls_context=self._tls(),
            timeout=MQTT_TIMEOUT_S,
            keepalive=10,
        )

    # -- the connection loop ----------------------------------------------------------------
    async def _run(self) -> None:
        backoff = 0.25
        stopped = False
        while not self._stop.is_set() and not stopped:
            try:
                async with self._client() as client:
                    self.connections += 1
                    backoff = 0.25
                    await self._hello(client)
                    self.connected.set()
                    async with asyncio.TaskGroup() as tasks:
                        tasks.create_task(self._publish_out(client), name="executor.mqtt.publish")
                        tasks.create_task(self._commands(client), name="executor.mqtt.commands")
                        tasks.create_task(self._telemetry(client), name="executor.mqtt.telemetry")
                        tasks.create_task(self._until_stop(client), name="executor.mqtt.stop")
            except* _Stopped:
                stopped = True
            except* (aiomqtt.MqttError, OSError) as group:
                self.connected.clear()
                log.warning("MQTT broker unavailable (%s); retrying in %.1f s", group.exceptions[0], backoff)
            self.connected.clear()
            if stopped:
                break
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(backoff):
                    await self._stop.wait()
            backoff = min(backoff * 2, self.max_backoff_s)

    async def _hello(self, client: aiomqtt.Client) -> None:
        """After every (re)connect: status online (retained), last progress, command subscription."""
        status = self._status.model_copy(update={"state": "online", "phase": self.hub.phase})
        await _publish(client, self._topic("status"), status.model_dump_json(), retain=True)
        if self._progress is not None:
            await _publish(client, self._topic("progress"), self._progress.model_dump_json())
        await client.subscribe(self._topic("cmd"), qos=1)

    async def _publish_out(self, client: aiomqtt.Client) -> None:
        while True:
            name, payload, retain = await self._out.get()
            try:
                await _publish(client, name, payload, retain=retain)
            except aiomqtt.MqttError:
                self._enqueue(name, payload, retain=retain)  # send it after the reconnect
                raise

    async def _commands(self, client: aiomqtt.Client) -> None:
        async for message in client.messages:
            raw = message.payload if isinstance(message.payload, bytes | str) else b""
            reply = self.hub.submit_raw(raw)
            await _publish(client, self._topic("cmd/reply"), reply.model_dump_json())

    async def _telemetry(self, client: aiomqtt.Client) -> None:
        while True:
            snap = self.snapshot() if self.snapshot else None
            if snap is not None:
                payload = Telemetry(
                    latitude_deg=_finite(snap.latitude_deg),
                    longitude_deg=_finite(snap.longitude_deg),
                    relative_altitude_m=_finite(snap.relative_altitude_m),
                    heading_deg=_finite(snap.heading_deg),
                    battery=_finite(snap.battery_remaining),
                    mode=snap.mode.value,
                    armed=snap.armed,
                    in_air=snap.in_air,
                    link_alive=snap.link_alive(),
                    gimbal_pitch_deg=_finite(snap.gimbal_pitch_deg),
                    mission_item=snap.mission_current,
                )
                await _publish(client, self._topic("telemetry"), payload.model_dump_json(), qos=0)
            await asyncio.sleep(self.telemetry_period_s)

    async def _until_stop(self, client: aiomqtt.Client) -> None:
        """Flush what is queued, then say ``offline``: each under its own deadline.

        A clean disconnect suppresses the last will, so the retained status would say
        ``online`` for good if a slow flush used up the time the offline status needed.
        """
        await self._stop.wait()
        with contextlib.suppress(aiomqtt.MqttError, TimeoutError):
            async with asyncio.timeout(self.flush_s):
                while not self._out.empty():
                    name, payload, retain = self._out.get_nowait()
                    await _publish(client, name, payload, retain=retain)
        if not self._out.empty():
            log.warning("MQTT: %d queued messages not sent before going offline", self._out.qsize())
        with contextlib.suppress(aiomqtt.MqttError, TimeoutError):
            async with asyncio.timeout(_OFFLINE_S):
                # the time of going offline, not of the last status (a hand-over is dated by it)
                offline = self._status.model_copy(
                    update={"state": "offline", "phase": self.hub.phase, "utc": utc_now()}
                )
                await _publish(client, self._topic("status"), offline.model_dump_json(), retain=True)
        raise _Stopped
