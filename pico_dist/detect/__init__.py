"""The crop detector (the paper's YOLOv5 box): a small full-frame segmentation net of the joint, its training on the
TRAIN masks, candidate boxes with a confidence, and its IoU against the ground-truth box.

Layer: model. May import: data, io.
"""
