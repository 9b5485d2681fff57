"""The real-time path on ONNX Runtime (detector -> crop -> pose graph -> pose), `pico-dist infer`, and the
organisers' harness ``Estimator``. Reads only what `pico_dist.export` wrote; nothing here imports `train` or
`export`.

Layer: runtime. May import: data, detect, geometry.
"""
