# One machine: the MLflow tracking server (PostgreSQL backend store, MinIO as the S3 artifact store) and a trainer.
# Secrets come from the environment or an untracked docker/.env (see .env.example); compose refuses to start
# without them. The server lets in only its users (MLflow's basic-auth app: users and permissions in PostgreSQL);
# the trainer logs in as MLFLOW_TRACKING_USERNAME, a user the admin creates once (docs/deployment.md:
# "A server that lets in only its users", "Compose").
#
#   cp docker/.env.example docker/.env && $EDITOR docker/.env          # passwords; never committed
#   docker compose -f docker/compose.yaml up -d --build mlflow         # UI: http://127.0.0.1:5000 (log in)
#   docker compose -f docker/compose.yaml run --rm trainer train --config configs/demo.yaml data.root=/data/demo
#   docker compose -f docker/compose.yaml run --rm trainer sweep --smoke --tracking-uri http://mlflow:5000
#   GPUs: add -f docker/compose.gpu.yaml to the `run` commands.
name: pico

x-hardening: &hardening
  security_opt: ["no-new-privileges:true"]
  restart: unless-stopped

services:
  postgres:
    <<: *hardening
    image: postgres:17.5-bookworm
    environment:
      POSTGRES_DB: mlflow
      POSTGRES_USER: mlflow
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in docker/.env or the environment}
    volumes:
      - postgres:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U mlflow -d mlflow"]
      interval: 5s
      timeout: 3s
      retries: 30

  minio:
    <<: *hardening
    image: minio/minio:RELEASE.2025-04-22T22-12-26Z
    command: ["server", "/data", "--console-address", ":9001"]
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER:?set MINIO_ROOT_USER in docker/.env or the environment}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:?set MINIO_ROOT_PASSWORD in docker/.env or the environment}
    volumes:
      - minio:/data
    ports:
      - "127.0.0.1:9001:9001"  # the MinIO console, on this machine only
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 5s
      timeout: 3s
      retries: 30

  minio-bucket:  # creates the artifact bucket once, then exits
    image: minio/mc:RELEASE.2025-04-16T18-13-26Z
    security_opt: ["no-new-privileges:true"]
    depends_on:
      minio:
        condition: service_healthy
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER:?set MINIO_ROOT_USER in docker/.env or the environment}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:?set MINIO_ROOT_PASSWORD in docker/.env or the environment}
    entrypoint: ["/bin/sh", "-c"]
    command:
      - mc alias set pico http://minio:9000 "$$MINIO_ROOT_USER" "$$MINIO_ROOT_PASSWORD" && mc mb --ignore-existing pico/mlflow

  mlflow:
    <<: *hardening
    build:
      context: ..
      dockerfile: docker/mlflow.Dockerfile
    image: pico-mlflow:3.18.0
    depends_on:
      postgres:
        condition: service_healthy
      minio-bucket:
        condition: service_completed_successfully
    environment:
      PGPASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in docker/.env or the environment}  # read by libpq
      MLFLOW_S3_ENDPOINT_URL: http://minio:9000
      AWS_ACCESS_KEY_ID: ${MINIO_ROOT_USER:?set MINIO_ROOT_USER in docker/.env or the environment}
      AWS_SECRET_ACCESS_KEY: ${MINIO_ROOT_PASSWORD:?set MINIO_ROOT_PASSWORD in docker/.env or the environment}
      MLFLOW_SERVER_ALLOWED_HOSTS: "mlflow,mlflow:5000,localhost,localhost:5000,127.0.0.1,127.0.0.1:5000"
      # basic auth (docker/mlflow-entrypoint.sh writes MLflow's auth config from these; it refuses an empty or
      # default admin password). Users and permissions live beside the runs, in PostgreSQL.
      MLFLOW_AUTH_ADMIN_USERNAME: ${MLFLOW_AUTH_ADMIN_USERNAME:?set MLFLOW_AUTH_ADMIN_USERNAME in docker/.env or the environment}
      MLFLOW_AUTH_ADMIN_PASSWORD: ${MLFLOW_AUTH_ADMIN_PASSWORD:?set MLFLOW_AUTH_ADMIN_PASSWORD in docker/.env or the environment}
      MLFLOW_FLASK_SERVER_SECRET_KEY: ${MLFLOW_FLASK_SERVER_SECRET_KEY:?set MLFLOW_FLASK_SERVER_SECRET_KEY in docker/.env or the environment}
      MLFLOW_AUTH_DATABASE_URI: postgresql://mlflow@postgres:5432/mlflow
    command:
      - --host=0.0.0.0
      - --port=5000
      - --app-name=basic-auth  # only its users: every request but /health needs a login
      - --backend-store-uri=postgresql://mlflow@postgres:5432/mlflow
      - --artifacts-destination=s3://mlflow
      - --serve-artifacts  # clients upload through the server: they need no S3 credentials
    ports:
      - "127.0.0.1:5000:5000"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:5000/health')"]
      interval: 10s
      timeout: 5s
      retries: 30

  trainer:  # not started by `up`: `docker compose run --rm trainer train|sweep|pico-dist ...`
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: pico-dist:0.1.0-cuda12.8
    profiles: ["train"]
    security_opt: ["no-new-privileges:true"]
    depends_on:
      mlflow:
        condition: service_healthy
    environment:
      MLFLOW_TRACKING_URI: http://mlflow:5000
      MLFLOW_TRACKING_USERNAME: ${MLFLOW_TRACKING_USERNAME:?set MLFLOW_TRACKING_USERNAME in docker/.env or the environment}
      MLFLOW_TRACKING_PASSWORD: ${MLFLOW_TRACKING_PASSWORD:?set MLFLOW_TRACKING_PASSWORD in docker/.env or the environment}
      PICO_CACHE_DIR: /cache  # pseudo-depth and the frame cache, shared by every run and sweep trial
    volumes:
      - ${PICO_DATA:-../data}:/data:ro
      - ${PICO_RUNS:-../runs}:/app/runs
      - cache:/cache
    shm_size: 8gb  # DataLoader workers hand batches over through /dev/shm

volumes:
  postgres:
  minio:
  cache:
