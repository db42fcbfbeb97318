# Production shape: PostgreSQL, Redis (append-only), migrations, API, worker.
#   docker compose up --build   then   curl localhost:8000/readyz
x-env: &env
  FOURDEFORM_DATABASE_URL: postgresql+psycopg://fourdeform:fourdeform@postgres:5432/fourdeform
  FOURDEFORM_BROKER_URL: redis://redis:6379/0
  FOURDEFORM_API_KEY: ${FOURDEFORM_API_KEY:-}
  # Webhooks are refused until a signing secret is set; the worker's reaper sends them.
  FOURDEFORM_WEBHOOK_SECRET: ${FOURDEFORM_WEBHOOK_SECRET:-}
  FOURDEFORM_WEBHOOK_HOSTS: ${FOURDEFORM_WEBHOOK_HOSTS:-}

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: fourdeform
      POSTGRES_PASSWORD: fourdeform
      POSTGRES_DB: fourdeform
    volumes: [pgdata:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U fourdeform -d fourdeform"]
      interval: 5s
      timeout: 3s
      retries: 20

  redis:
    image: redis:7
    # Append-only persistence: a restart keeps every queued job.
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec"]
    volumes: [redisdata:/data]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20

  migrate:
    build: .
    environment: *env
    command: ["alembic", "upgrade", "head"]
    depends_on:
      postgres: {condition: service_healthy}

  api:
    build: .
    environment: *env
    restart: unless-stopped
    ports: ["8000:8000"]
    depends_on:
      migrate: {condition: service_completed_successfully}
      redis: {condition: service_healthy}
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz')"]
      interval: 10s
      timeout: 3s
      retries: 10

  worker:
    build: .
    environment: *env
    # Its reaper stops a worker whose pool cannot start a job (FOURDEFORM_JOB_START_TIMEOUT_S);
    # the restart policy brings up a fresh one, and the job row sends the job again.
    restart: unless-stopped
    command: ["celery", "-A", "worker.celery_app", "worker", "--queues", "train",
              "--concurrency", "1", "--pool", "prefork", "--loglevel", "INFO"]
    depends_on:
      migrate: {condition: service_completed_successfully}
      redis: {condition: service_healthy}
    healthcheck:
      test: ["CMD-SHELL", "celery -A worker.celery_app inspect ping -d celery@$$HOSTNAME -t 5"]
      interval: 30s
      timeout: 10s
      retries: 5

volumes:
  pgdata:
  redisdata:
