"""pico_dist: training, ablation and export platform for PICO (6DoF surgical-instrument pose)."""

__version__ = "0.1.0"
