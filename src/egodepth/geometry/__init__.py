"""Pure tensor geometry: cameras, SE(3) poses, inverse warping. No state, no globals.

Conventions, pinned by tests/geometry/test_conventions.py:

- Cameras use OpenCV axes: x right, y down, z forward. Pixel (u, v) = (column, row), and
  the centre of the top-left pixel is at (0, 0), as in KITTI's P_rect matrices.
- `T_a_from_b` is a 4x4 matrix mapping homogeneous points in frame b to frame a:
  X_a = T_a_from_b @ X_b. Composition reads right to left:
  T_a_from_c = T_a_from_b @ T_b_from_c.
- PoseNet predicts `T_src_from_tgt` for every source frame: the pose that inverse warping
  needs to find where a target pixel lands in the source (paper eq. 1).
- KITTI pose files hold `T_world_from_cam` (camera-to-world), 12 floats a row.
- Pose vectors are [tx, ty, tz, rotation...]; see `pose.POSE_DIMS` for the four rotation
  parametrizations.
"""

from egodepth.geometry.camera import (
    backproject,
    crop_intrinsics,
    pixel_grid,
    project,
    scale_intrinsics,
)
from egodepth.geometry.pose import (
    POSE_DIMS,
    circular_sideways,
    compose,
    mat_to_pose_vec,
    pose_vec_to_mat,
    se3_inverse,
)
from egodepth.geometry.warp import inverse_warp, rotate_views

__all__ = [
    "POSE_DIMS",
    "backproject",
    "circular_sideways",
    "compose",
    "crop_intrinsics",
    "inverse_warp",
    "mat_to_pose_vec",
    "pixel_grid",
    "pose_vec_to_mat",
    "project",
    "rotate_views",
    "scale_intrinsics",
    "se3_inverse",
]
