"""Training (Accelerate loop, early stopping, checkpoints, MLflow) and evaluation. Imported by entry points only."""
