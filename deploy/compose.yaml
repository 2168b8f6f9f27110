# shelfscan on one host with Docker Compose: PostgreSQL, a one-shot migration, the API, two
# workers, and the nightly report (run by the workers on SHELFSCAN_NIGHTLY_CRON).
#
#   cp deploy/.env.example deploy/.env      # then edit it: at least POSTGRES_PASSWORD
#   docker compose -f deploy/compose.yaml --env-file deploy/.env up -d --build
#
# docs/deployment.md walks through it; every variable is explained in .env.example.

x-shelfscan: &shelfscan
  image: ${SHELFSCAN_IMAGE:-shelfscan:0.1.0}
  build:
    context: ..
    dockerfile: deploy/docker/Dockerfile
  restart: unless-stopped
  environment: &shelfscan-env
    SHELFSCAN_DATABASE_URL: postgresql+psycopg://shelfscan:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in deploy/.env}@db:5432/shelfscan
    SHELFSCAN_LOG_LEVEL: ${SHELFSCAN_LOG_LEVEL:-INFO}
    SHELFSCAN_AUTO_LOCALIZE_PLUGINS: ${SHELFSCAN_AUTO_LOCALIZE_PLUGINS:-["auto"]}
    SHELFSCAN_REPORT_DIR: /var/lib/shelfscan/reports
  volumes:
    - reports:/var/lib/shelfscan/reports

x-worker: &worker
  <<: *shelfscan
  command: ["worker"]
  environment:
    <<: *shelfscan-env
    # The nightly schedule: workers take the nightly job when this cron expression (UTC) comes due.
    SHELFSCAN_NIGHTLY_CRON: ${SHELFSCAN_NIGHTLY_CRON:-30 5 * * *}
    SHELFSCAN_READS_RETENTION: ${SHELFSCAN_READS_RETENTION:-30d}
  # Workers serve no HTTP; the image's health check (the API's /healthz) does not apply.
  healthcheck:
    disable: true
  depends_on:
    migrate:
      condition: service_completed_successfully

services:
  db:
    image: ${POSTGRES_IMAGE:-postgres:15-bookworm}
    restart: unless-stopped
    environment:
      POSTGRES_DB: shelfscan
      POSTGRES_USER: shelfscan
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in deploy/.env}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U shelfscan -d shelfscan"]
      interval: 5s
      timeout: 5s
      retries: 20

  migrate:
    <<: *shelfscan
    command: ["migrate"]
    restart: "no"
    healthcheck:
      disable: true
    depends_on:
      db:
        condition: service_healthy

  api:
    <<: *shelfscan
    command: ["serve", "--host", "0.0.0.0", "--port", "8000"]
    ports:
      - "${SHELFSCAN_HTTP_BIND:-127.0.0.1}:${SHELFSCAN_HTTP_PORT:-8000}:8000"
    environment:
      <<: *shelfscan-env
      SHELFSCAN_UPLOAD_MAX_BYTES: ${SHELFSCAN_UPLOAD_MAX_BYTES:-2147483648}
      # The API never runs jobs itself against PostgreSQL; the workers do.
      SHELFSCAN_SERVE_WORKER: "false"
    depends_on:
      migrate:
        condition: service_completed_successfully

  worker-1:
    <<: *worker

  worker-2:
    <<: *worker

volumes:
  pgdata:
  reports:
