"""Synth: writes synthetic data sets in the SurgRIPE layout (procedural instruments, pose priors, a CPU
renderer). The `pico_dist.data` package reads data sets; this one writes them, and summarises what it wrote with
the reader's own summary. Needs the ``synth`` extra (trimesh).

Layer: data. May import: constants, data, io.
"""
