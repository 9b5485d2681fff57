"""From a trained run to the real-time path: the decoder-free ONNX graph, parity with PyTorch, INT8, the detector's
graph, ``model.json``, and logging it all back to MLflow with a registered model and an alias.

Layer: export. May import: data, detect, geometry, infer, io, metrics, models, tracking, train.
"""
