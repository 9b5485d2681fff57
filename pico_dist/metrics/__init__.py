"""Official pose metrics (docs/design/metrics.md): per-frame errors, strict thresholds, the `pose_metrics` summary.

Layer: losses/metrics. May import: geometry.
"""

from pico_dist.metrics.pose import (
    PER_FRAME_KEYS,
    PoseMetrics,
    add_distance_mm,
    add_pass,
    adds_distance_mm,
    cmd_pass,
    pose_metrics,
    proj2d_distance_px,
    proj2d_pass,
    rot_error_deg,
    rot_error_sym_deg,
    spearman,
    trans_error_mm,
    xy_error_mm,
    z_error_mm,
)

__all__ = [
    "PER_FRAME_KEYS",
    "PoseMetrics",
    "add_distance_mm",
    "add_pass",
    "adds_distance_mm",
    "cmd_pass",
    "pose_metrics",
    "proj2d_distance_px",
    "proj2d_pass",
    "rot_error_deg",
    "rot_error_sym_deg",
    "spearman",
    "trans_error_mm",
    "xy_error_mm",
    "z_error_mm",
]
