"""Synth: writes synthetic data sets in the SurgRIPE layout (procedural instruments, pose priors, a CPU
renderer). The `pico_dist.data` package reads data sets; this one writes them. Needs the ``synth`` extra
(trimesh)."""
