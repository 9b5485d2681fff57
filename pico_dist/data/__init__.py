"""Data: the SurgRIPE reader and validation, the synthetic generator, pseudo-depth, crops, the Dataset."""
