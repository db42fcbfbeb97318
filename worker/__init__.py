"""The Celery worker: thin tasks that load a job, call the core engine, persist the result."""
