"""One settings object for the API and the worker, read from FOURDEFORM_* environment variables."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="FOURDEFORM_", extra="ignore")

    data_dir: Path = Field(Path("./fourdeform-data"), description="embedded mode: all state")
    database_url: str = Field("", description="SQLAlchemy URL; empty means SQLite in data_dir")
    broker_url: str = Field("", description="Celery broker; empty means a filesystem broker "
                                            "in data_dir (embedded mode)")
    api_key: str | None = Field(None, description="if set, required as X-API-Key")
    max_upload_bytes: int = 256 * 1024 * 1024
    client_upload_bytes_per_hour: int = Field(
        4 * 1024**3, description="bytes one client address may upload per sliding hour "
                                 "(0: no limit); over it, 429 with Retry-After")
    max_keyframe_bytes: int = 128 * 1024 * 1024
    max_deform_points: int = 2_000_000
    max_resolution: int = 256
    max_point_steps: int = Field(
        20_000_000, description="points × integration steps one frame or deform request may "
                                "cost (about 10 s on two cores); over it, 422")
    max_animation_frames: int = Field(
        240, description="frames one animation may hold (carried kinds; the same point-step "
                         "bound applies to all of them together)")
    max_animation_meshes: int = Field(
        48, description="frames one implicit-mesh animation may hold (each is a marching "
                        "cubes, about 0.3–1 s)")
    extrapolation_window: float = Field(
        0.5, description="frames may be asked up to this share of the keyframe span beyond "
                         "either end")
    lease_s: float = 60.0            # a training job's lease; renewed by its heartbeat
    heartbeat_s: float = 5.0
    checkpoint_every_s: float = 10.0  # a killed job loses at most this much training
    max_attempts: int = 3
    db_retry_s: float = 120.0        # a worker keeps retrying a finished job's write this long
    reaper_interval_s: float = 10.0
    requeue_after_s: float = 120.0   # a queued job untouched this long is sent again
    job_start_timeout_s: float = Field(
        120.0, description="a job handed to a worker must be claimed within this; otherwise "
                           "the worker is marked stalled and its pool processes replaced")
    pool_start_timeout_s: float = Field(
        120.0, description="a new pool process must be ready for work within this, or Celery "
                           "kills it and forks another (Redis broker). It imports torch and the "
                           "training code at the training's lower priority: about 4 s on an "
                           "idle machine; torch alone took 24 s beside two busy processes, "
                           "where Celery's 4 s default killed each one")
    train_time_limit_s: float = 4200.0  # the largest budget_s (3600) + set-up and matching
    frame_cache_bytes: int = Field(256 * 1024**2, description="rendered frames kept in memory "
                                                           "per API process, in bytes")
    model_cache_entries: int = 8
    ready_row_ttl_s: float = Field(
        2.0, description="a ready sequence's row is reused this long by frame requests (a "
                         "delete through another API process is seen within it; 0: never)")
    worker_threads: int | None = Field(
        None, description="torch threads per worker; by default the CPUs the worker may run on")
    worker_cpus: str = Field(
        "", description="embedded mode: the CPUs the worker runs on (e.g. '1' or '2-3'); the "
                        "API gets the others, so frames never wait behind training. Empty: "
                        "both share every CPU")
    worker_nice: int = Field(
        10, ge=0, le=19,
        description="niceness of the processes that train (0: the API's priority; 19: the "
                    "lowest): where the API shares CPUs with training (embedded mode, one "
                    "node), frames are answered first and training takes what is left")
    stop_with_pid: int | None = Field(
        None, description="embedded mode, set by fourdeform serve for its worker: the worker "
                          "stops when this process is gone, even one killed with SIGKILL")
    webhook_secret: str | None = Field(
        None, description="signs every webhook (Standard Webhooks: HMAC-SHA256); a `whsec_` "
                          "prefix means base64 after it. Without it, webhooks are refused")
    webhook_hosts: str = Field(
        "", description="comma-separated hosts webhooks may reach, whatever their addresses; "
                        "empty: any host whose addresses are all public (never loopback, "
                        "private, link-local such as the 169.254.169.254 metadata service)")
    webhook_timeout_s: float = 5.0     # one delivery attempt: connect and answer
    webhook_retry_for_s: float = 3600.0  # an event is retried this long, then marked failed
    webhook_backoff_s: float = 1.0     # the first retry's delay; doubled each attempt
    webhook_max_backoff_s: float = 300.0
    webhook_poll_s: float = 1.0        # how often the sender looks for due deliveries

    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'fourdeform.db').resolve()}"

    def resolved_broker_url(self) -> str:
        return self.broker_url or "filesystem://"

    @property
    def allowed_webhook_hosts(self) -> frozenset[str]:
        return frozenset(h.strip().lower() for h in self.webhook_hosts.split(",") if h.strip())

    @property
    def broker_folder(self) -> Path:
        return (self.data_dir / "broker").resolve()


@lru_cache
def get_settings() -> Settings:
    return Settings()
