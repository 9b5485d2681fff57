"""Pure geometry shared by every other module: rotations, pinhole camera, crop-relative pose encoding."""

from pico_dist.geometry.camera import (
    apply_affine_2d,
    back_project,
    crop_affine,
    crop_K,
    project,
    transform_points,
)
from pico_dist.geometry.pose_encoding import (
    crop_resize_ratio,
    decode_pose,
    decode_translation,
    encode_pose,
    encode_translation,
)
from pico_dist.geometry.rotations import (
    geodesic_angle,
    is_rotation,
    matrix_to_rotation_6d,
    project_to_so3,
    rotation_6d_to_matrix,
)

__all__ = [
    "apply_affine_2d",
    "back_project",
    "crop_K",
    "crop_affine",
    "crop_resize_ratio",
    "decode_pose",
    "decode_translation",
    "encode_pose",
    "encode_translation",
    "geodesic_angle",
    "is_rotation",
    "matrix_to_rotation_6d",
    "project",
    "project_to_so3",
    "rotation_6d_to_matrix",
    "transform_points",
]
