"""The PICO network (U-Net, ResNet encoder, seg/depth heads, pose branch)."""

from pico_dist.models.pico import LENGTH_UNIT_MM, PICO, count_flops, count_parameters

__all__ = ["LENGTH_UNIT_MM", "PICO", "count_flops", "count_parameters"]
