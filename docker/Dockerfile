# syntax=docker/dockerfile:1
# The training and sweep image: the project and its pinned dependencies, installed as `make setup` does (torch and
# torchvision pinned first, then the project with its extras), on an NVIDIA CUDA base (the driver comes from the
# host through the NVIDIA container toolkit; torch's wheels bring their own CUDA libraries). No secrets: tracking
# and storage credentials come from the environment at run time.
#
#   docker build -f docker/Dockerfile -t pico-dist:0.1.0-cuda12.8 .
#   docker run --gpus all -v /data/SurgRIPE:/data:ro pico-dist:0.1.0-cuda12.8 train --config configs/paper.yaml data.root=/data
#   docker run pico-dist:0.1.0-cuda12.8 sweep --help          # sweeps/ablation.py; `pico-dist ...`; any command
ARG BASE_IMAGE=nvidia/cuda:12.8.1-base-ubuntu24.04

FROM ${BASE_IMAGE} AS build
ENV DEBIAN_FRONTEND=noninteractive PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
# Distribution packages follow the pinned base image's release (Ubuntu drops superseded versions, so exact apt
# pins break rebuilds).
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3.12 python3.12-venv python3.12-dev g++ \
    && rm -rf /var/lib/apt/lists/*
RUN python3.12 -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH
WORKDIR /src
# torch first, pinned, as the Makefile does (the project's own pins repeat them).
RUN pip install --no-cache-dir torch==2.14.1 torchvision==0.29.1
COPY pyproject.toml README.md ./
COPY pico_dist ./pico_dist
# The project itself (not a registry package): its dependencies are pinned by pyproject.toml.
# hadolint ignore=DL3013
RUN pip install --no-cache-dir ".[synth,deepspeed]"

FROM ${BASE_IMAGE}
ENV DEBIAN_FRONTEND=noninteractive
# g++ and the Python headers: DeepSpeed compiles its small CPU/communication ops on first use.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3.12 python3.12-dev g++ wget ca-certificates \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --uid 1000 --create-home --shell /bin/bash pico
COPY --from=build /opt/venv /opt/venv
WORKDIR /app
COPY train.py pyproject.toml README.md ./
COPY configs ./configs
COPY sweeps ./sweeps
COPY docker/entrypoint.sh ./docker/entrypoint.sh
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    HOME=/home/pico \
    PICO_CACHE_DIR=/home/pico/.cache/pico_dist \
    MPLCONFIGDIR=/tmp/matplotlib
USER 1000:1000
ENTRYPOINT ["/app/docker/entrypoint.sh"]
CMD ["--help"]
