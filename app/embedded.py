"""Embedded mode: API and worker on one machine, no servers to install.

SQLite (WAL) and Celery's filesystem broker live under one data directory. The job table plus
the reaper make up for what the filesystem broker cannot do (redeliver a killed worker's job).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path


def prepare_environment(data_dir: str | Path) -> Path:
    data = Path(data_dir).resolve()
    data.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("FOURDEFORM_DATA_DIR", str(data))
    from .settings import get_settings
    get_settings.cache_clear()
    return data


def migrate() -> None:
    from alembic import command
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(Path(__file__).resolve().parents[1] / "migrations"))
    command.upgrade(cfg, "head")


def start_worker(concurrency: int = 1) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "celery", "-A", "worker.celery_app", "worker",
           "--loglevel", "WARNING", "--queues", "train", "--concurrency", str(concurrency),
           "--pool", "prefork"]
    return subprocess.Popen(cmd, env=dict(os.environ))


def serve(host: str = "127.0.0.1", port: int = 8000, data_dir: str = "./fourdeform-data") -> int:
    import uvicorn

    data = prepare_environment(data_dir)
    migrate()
    worker = start_worker()
    print(f"fourdeform: data in {data}; API on http://{host}:{port}/ (docs at /docs)",
          flush=True)
    try:
        from .main import create_app
        uvicorn.run(create_app(), host=host, port=port, log_level="warning")
    finally:
        worker.send_signal(signal.SIGTERM)
        try:
            worker.wait(timeout=20)
        except subprocess.TimeoutExpired:
            worker.kill()
    return 0
