"""The PICO network (U-Net, ResNet encoder, seg/depth heads, pose branch).

Layer: model. May import: geometry.
"""

from pico_dist.models.pico import PICO, count_flops, count_parameters

__all__ = ["PICO", "count_flops", "count_parameters"]
