"""Training (Accelerate loop, early stopping, checkpoints and the model they hold) and evaluation on the test splits.
Imported by the entry points, the sweeps (which run `pico_dist.train.loop.train`) and the export (which reads a
checkpoint: `pico_dist.train.model_state.load_trained_model`, and the config it holds).

Layer: train loop. May import: choices, data, detect, errors, geometry, infer, io, losses, metrics, models, reports,
tracking.
"""
