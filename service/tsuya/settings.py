"""The service's settings: one pydantic-settings object, from the environment and a file.

Precedence (highest first): keyword arguments (the CLI's flags), `TSUYA_*` environment
variables, the TOML file named by `TSUYA_CONFIG` (or `--config`), the defaults below.
Bad values fail fast, at start-up, naming the setting.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict, TomlConfigSettingsSource


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="TSUYA_", extra="forbid", validate_default=True)

    # ------------------------------------------------------------ where things live
    # shared storage (every host): assets/, jobs/ (inputs, outputs), previews/, and with
    # SQLite the job table tsuya.sqlite and the queue queue.sqlite
    storage: Path = Path("tsuya-data")
    # this host's own scratch folder for chunks being rendered (default STORAGE/work);
    # only finished frames are moved into the shared storage
    work_dir: Path | None = None
    # None: the job table is SQLite in the storage folder (one machine); else a
    # postgresql://user@host:port/db URL (the job table on a database server)
    database_url: str | None = None
    redis_url: str | None = None  # None: SqliteHuey in storage; else RedisHuey
    queue_name: str = "tsuya"

    # ------------------------------------------------------------ the HTTP server
    host: str = "127.0.0.1"
    port: Annotated[int, Field(ge=0, le=65535)] = 8600
    workers: Annotated[int, Field(ge=0, le=64)] = 1  # embedded `tsuya worker` processes of `serve`
    tokens: Annotated[list[str], NoDecode] = Field(
        default_factory=list
    )  # bearer tokens; with none, auth is off (allowed on a loopback address only)
    # "auto": tokens are required when bound to a non-loopback address; "off": allow no
    # tokens there anyway (logged loudly at start)
    auth: Literal["auto", "off"] = "auto"
    metrics_token: str | None = None  # when set, GET /metrics needs it as a bearer token
    header_timeout: Annotated[float, Field(gt=0, le=600)] = 10.0  # request line + headers
    body_timeout: Annotated[float, Field(gt=0, le=3600)] = 60.0  # the whole request body
    idle_timeout: Annotated[float, Field(gt=0, le=600)] = 5.0  # keep-alive between requests
    max_connections: Annotated[int, Field(ge=1)] = 1000  # open connections; past it: 503
    # fair shares (429 past them): requests in flight per token (default a quarter of
    # max_connections) and event streams open per token (default half of that)
    max_connections_per_token: Annotated[int, Field(ge=1)] | None = None
    max_streams_per_token: Annotated[int, Field(ge=1)] | None = None

    # ------------------------------------------------------------ jobs
    chunk_size: Annotated[int, Field(ge=1, le=10_000)] = 4  # frames per task
    lease_seconds: Annotated[float, Field(gt=0.5, le=3600)] = (
        30.0  # a running chunk's lease; renewed while it runs
    )
    max_attempts: Annotated[int, Field(ge=1, le=20)] = (
        3  # tries of a chunk (lost workers, unexpected errors, full disks)
    )
    retry_base_seconds: Annotated[float, Field(ge=0, le=600)] = 2.0  # backoff: base * 2^(n-1)
    retry_max_seconds: Annotated[float, Field(ge=0, le=3600)] = 60.0  # ... capped, with jitter
    recycle_after: Annotated[int, Field(ge=1)] = (
        200  # a worker process restarts after this many jobs
    )
    poll_seconds: Annotated[float, Field(gt=0, le=10)] = 0.1  # SqliteHuey dequeue poll

    # ------------------------------------------------------------ limits
    max_upload_bytes: Annotated[int, Field(ge=1)] = 64 * 1024 * 1024
    max_unpacked_bytes: Annotated[int, Field(ge=1)] = 256 * 1024 * 1024  # a zip asset's files
    max_zip_entries: Annotated[int, Field(ge=1)] = 256
    max_spec_bytes: Annotated[int, Field(ge=1)] = 1024 * 1024  # a JSON body
    max_json_depth: Annotated[int, Field(ge=4, le=1000)] = 32
    max_image_pixels: Annotated[int, Field(ge=1)] = 4096 * 4096
    max_triangles: Annotated[int, Field(ge=1)] = 2_000_000
    max_resolution: Annotated[int, Field(ge=1, le=8192)] = 4096  # per side
    max_frames: Annotated[int, Field(ge=1)] = 2000
    max_active_jobs: Annotated[int, Field(ge=1)] = 200  # queued + running jobs; past it 429
    max_active_jobs_per_token: Annotated[int, Field(ge=1)] | None = None  # else no own bound
    max_stored_bytes_per_token: Annotated[int, Field(ge=1)] | None = None  # assets a token holds
    retry_after_seconds: Annotated[int, Field(ge=1)] = 10
    preview_max_side: Annotated[int, Field(ge=16, le=512)] = 512
    preview_cache_entries: Annotated[int, Field(ge=0)] = 2000
    preview_cache_bytes: Annotated[int, Field(ge=0)] = 256 * 1024 * 1024

    # ------------------------------------------------------------ retention
    job_ttl_days: Annotated[float, Field(gt=0)] | None = None  # finished jobs deleted after
    asset_ttl_days: Annotated[float, Field(gt=0)] | None = None  # assets unused for this long
    sweep_seconds: Annotated[float, Field(gt=0, le=86400)] = 600.0  # how often retention runs

    @field_validator("tokens", mode="before")
    @classmethod
    def _split_tokens(cls, v):
        if isinstance(v, str):
            v = v.strip()
            if v.startswith("["):
                import json

                return json.loads(v)
            return [t.strip() for t in v.split(",") if t.strip()]
        return v

    @field_validator("tokens")
    @classmethod
    def _token_length(cls, v):
        for t in v:
            if len(t) < 8:
                raise ValueError("each token must be at least 8 characters")
        return v

    @field_validator("database_url")
    @classmethod
    def _database_url(cls, v):
        if v is not None and not v.startswith(("postgresql://", "postgres://")):
            raise ValueError("must be a postgresql://USER@HOST:PORT/DB URL (or unset: SQLite)")
        return v

    @model_validator(mode="after")
    def _shares_below_the_bound(self):
        if self.connections_per_token > self.max_connections:
            raise ValueError(
                f"max_connections_per_token ({self.connections_per_token}) must not exceed "
                f"max_connections ({self.max_connections})"
            )
        if self.streams_per_token > self.connections_per_token:
            raise ValueError(
                f"max_streams_per_token ({self.streams_per_token}) must not exceed the "
                f"requests a token may have in flight ({self.connections_per_token})"
            )
        return self

    @property
    def connections_per_token(self) -> int:
        """Requests one token may have in flight."""
        if self.max_connections_per_token is not None:
            return self.max_connections_per_token
        return max(1, self.max_connections // 4)

    @property
    def streams_per_token(self) -> int:
        """Event streams one token may hold open."""
        if self.max_streams_per_token is not None:
            return self.max_streams_per_token
        return max(1, self.connections_per_token // 2)

    @classmethod
    def settings_customise_sources(
        cls, settings_cls, init_settings, env_settings, dotenv_settings, file_secret_settings
    ):
        sources = [init_settings, env_settings]
        cfg = os.environ.get("TSUYA_CONFIG")
        if cfg:
            if not Path(cfg).is_file():
                raise ValueError(f"TSUYA_CONFIG: file not found: {cfg}")
            sources.append(TomlConfigSettingsSource(settings_cls, toml_file=Path(cfg)))
        return tuple(sources)

    # ------------------------------------------------------------ derived paths
    @property
    def db_path(self) -> Path:
        return self.storage / "tsuya.sqlite"

    @property
    def work_path(self) -> Path:
        return self.work_dir if self.work_dir is not None else self.storage / "work"

    @property
    def loopback(self) -> bool:
        """Whether the server is bound to a loopback address only."""
        import ipaddress

        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return False

    @property
    def queue_path(self) -> Path:
        return self.storage / "queue.sqlite"

    def env(self) -> dict[str, str]:
        """These settings as `TSUYA_*` variables, for the worker processes `serve` starts."""
        import json

        out = {}
        for k, v in self.model_dump().items():
            if v is None:
                continue
            out[f"TSUYA_{k.upper()}"] = json.dumps(v) if isinstance(v, list) else str(v)
        return out


def load_settings(config: str | Path | None = None, **overrides) -> Settings:
    """The settings; `config` names a TOML file (else `TSUYA_CONFIG`)."""
    if config is not None:
        os.environ["TSUYA_CONFIG"] = str(config)
    s = Settings(**{k: v for k, v in overrides.items() if v is not None})
    s.storage = s.storage.resolve()
    if s.work_dir is not None:
        s.work_dir = s.work_dir.resolve()
    return s
