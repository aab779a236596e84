"""Executor settings: defaults < config file (YAML) < ``ARCHCAPTURE_*`` environment < command line.

Why pydantic-settings: the daemon on a ground-station laptop is configured by a file and a
systemd unit's environment, the scripted runs by arguments; all three are validated the same
way and a bad value names its field.

>>> s = ExecutorSettings(mqtt="mqtts://op:secret@broker.local")
>>> m = s.mqtt_broker()
>>> (m.hostname, m.port, m.username, m.tls)
('broker.local', 8883, 'op', True)
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal
from urllib.parse import unquote, urlsplit

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator
from pydantic_settings import (
    BaseSettings,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    YamlConfigSettingsSource,
)

from missions.errors import InputError

__all__ = ["ExecutorSettings", "MqttBroker", "load_settings", "parse_mqtt_url"]


class MqttBroker(BaseModel):
    """Where and how to reach the MQTT broker."""

    model_config = ConfigDict(frozen=True)

    hostname: str
    port: int = Field(ge=1, le=65535)
    username: str | None = None
    password: str | None = None
    tls: bool = False
    ca_file: Path | None = None
    cert_file: Path | None = None
    key_file: Path | None = None
    tls_insecure: bool = False


def parse_mqtt_url(url: str) -> tuple[str, int, str | None, str | None, bool]:
    """(host, port, user, password, tls) of ``mqtt://user:pass@host:port`` (``mqtts://`` = TLS)."""
    parts = urlsplit(url)
    if parts.scheme not in ("mqtt", "mqtts") or not parts.hostname:
        raise InputError(
            "expected mqtt://[user:password@]host[:port] or mqtts://...", field="mqtt", source=url
        )
    tls = parts.scheme == "mqtts"
    try:
        port = parts.port or (8883 if tls else 1883)
    except ValueError as exc:
        raise InputError("bad port", field="mqtt", source=url) from exc
    user = unquote(parts.username) if parts.username else None
    password = unquote(parts.password) if parts.password else None
    return parts.hostname, port, user, password, tls


class ExecutorSettings(BaseSettings):
    """Everything ``fly`` and ``serve`` can be told; environment variables are ``ARCHCAPTURE_<NAME>``."""

    model_config = SettingsConfigDict(env_prefix="ARCHCAPTURE_", extra="forbid", yaml_file=None)

    connect: str = "udpin://0.0.0.0:14540"
    mqtt: str | None = None
    mqtt_username: str | None = None
    mqtt_password: str | None = None
    mqtt_ca_file: Path | None = None
    mqtt_cert_file: Path | None = None
    mqtt_key_file: Path | None = None
    mqtt_tls_insecure: bool = False
    vehicle_id: str = Field(default="drone1", pattern=r"^[A-Za-z0-9_.-]{1,64}$")
    command_token: str | None = None
    missions_dir: Path = Path("missions")
    runs_dir: Path = Path("runs")
    control_socket: Path | None = None
    camera_miss: Literal["retake", "record"] = "retake"
    # SIGTERM/Ctrl-C with the vehicle flying: leave the autopilot flying the mission ("continue"),
    # make it hold where it is, or send it home; any other failure in the air: home or hold.
    on_stop: Literal["continue", "hold", "return"] = "continue"
    on_failure: Literal["return", "hold"] = "return"
    precise_capture: bool = False  # shoot when the vehicle is at the pose (executor.precision)
    auto_continue: bool = False
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    connect_timeout_s: float = Field(default=60.0, gt=0)

    @field_validator("log_level", mode="before")
    @classmethod
    def _lower(cls, value: object) -> object:
        return value.lower() if isinstance(value, str) else value

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        yaml_file = cls.model_config.get("yaml_file")
        sources: list[PydanticBaseSettingsSource] = [init_settings, env_settings]
        if yaml_file:
            sources.append(YamlConfigSettingsSource(settings_cls, yaml_file=yaml_file))
        return tuple(sources)

    def mqtt_broker(self) -> MqttBroker | None:
        """The broker from ``mqtt`` (URL) plus the separate credential/TLS settings, or None."""
        if not self.mqtt:
            return None
        host, port, user, password, tls = parse_mqtt_url(self.mqtt)
        return MqttBroker(
            hostname=host,
            port=port,
            username=self.mqtt_username or user,
            password=self.mqtt_password or password,
            tls=tls or self.mqtt_ca_file is not None,
            ca_file=self.mqtt_ca_file,
            cert_file=self.mqtt_cert_file,
            key_file=self.mqtt_key_file,
            tls_insecure=self.mqtt_tls_insecure,
        )


def load_settings(config_file: Path | None = None, **overrides: object) -> ExecutorSettings:
    """Settings from the optional YAML file, the environment and ``overrides`` (None = not given)."""
    given = {k: v for k, v in overrides.items() if v is not None}
    if config_file is not None and not config_file.is_file():
        raise InputError("config file not found", source=str(config_file))

    class _Configured(ExecutorSettings):
        model_config = SettingsConfigDict(
            env_prefix="ARCHCAPTURE_", extra="forbid", yaml_file=str(config_file) if config_file else None
        )

    try:
        return _Configured(**given)  # type: ignore[arg-type]
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first.get("loc", ())) or None
        raise InputError(
            first.get("msg", "invalid"), source=str(config_file or "settings"), field=where
        ) from exc
