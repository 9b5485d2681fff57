# syntax=docker/dockerfile:1
# The MLflow tracking server: PostgreSQL backend store (psycopg2), S3/MinIO artifact store (boto3), non-root.
#   docker build -f docker/mlflow.Dockerfile -t pico-mlflow:3.18.0 .
FROM python:3.12.11-slim-bookworm
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PYTHONUNBUFFERED=1
RUN pip install --no-cache-dir mlflow==3.18.0 psycopg2-binary==2.9.13 boto3==1.44.23 \
    && useradd --uid 1000 --create-home mlflow
USER 1000:1000
WORKDIR /home/mlflow
EXPOSE 5000
ENTRYPOINT ["mlflow", "server"]
CMD ["--host", "0.0.0.0", "--port", "5000"]
