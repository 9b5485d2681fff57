# GPUs for the trainer (needs the NVIDIA container toolkit):
#   docker compose -f docker/compose.yaml -f docker/compose.gpu.yaml run --rm trainer train --config configs/paper.yaml ...
services:
  trainer:
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: all
              capabilities: [gpu]
