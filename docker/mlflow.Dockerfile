# syntax=docker/dockerfile:1
# The MLflow tracking server: PostgreSQL backend store (psycopg2), S3/MinIO artifact store (boto3), non-root, and
# MLflow's basic-auth app: docker/mlflow-entrypoint.sh writes its config from the environment (the admin's password
# from a Secret or docker/.env; it refuses an empty or default one) and runs `mlflow server --app-name basic-auth`.
#   docker build -f docker/mlflow.Dockerfile -t pico-mlflow:3.18.0 .
FROM python:3.12.11-slim-bookworm
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PYTHONUNBUFFERED=1 \
    MLFLOW_AUTH_CONFIG_PATH=/tmp/mlflow-auth/basic_auth.ini
RUN pip install --no-cache-dir mlflow==3.18.0 psycopg2-binary==2.9.13 boto3==1.44.23 \
    && useradd --uid 1000 --create-home mlflow
COPY docker/mlflow-entrypoint.sh /usr/local/bin/mlflow-entrypoint.sh
USER 1000:1000
WORKDIR /home/mlflow
EXPOSE 5000
ENTRYPOINT ["/usr/local/bin/mlflow-entrypoint.sh"]
CMD ["--host", "0.0.0.0", "--port", "5000", "--app-name", "basic-auth"]
