#!/bin/sh
# The image's entry point: `train ...` (train.py), `sweep ...` (sweeps/ablation.py), `loss-weights ...`
# (sweeps/loss_weights.py), `pico-dist ...`, or any other command as given (KubeRay and the Jobs set their own).
set -e
case "${1:-}" in
  train) shift; exec python /app/train.py "$@" ;;
  sweep) shift; exec python /app/sweeps/ablation.py "$@" ;;
  loss-weights) shift; exec python /app/sweeps/loss_weights.py "$@" ;;
  pico-dist) shift; exec pico-dist "$@" ;;
  ""|-h|--help|help)
    echo "usage: train [train.py args] | sweep [sweeps/ablation.py args] | loss-weights [...] | pico-dist [...] | COMMAND"
    exit 0 ;;
  *) exec "$@" ;;
esac
