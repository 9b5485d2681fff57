"""Data: the SurgRIPE reader and validation, pseudo-depth, crops, augmentation, the Dataset (reads data sets).

Layer: data. May import: choices, constants, geometry, io.
"""
