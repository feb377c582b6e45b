"""Evaluation by the field's published protocols.

- `depth`: KITTI Eigen split (paper Table 1), SfMLearner / monodepth2 protocol, plus dense
  and static/moving metrics on synthetic worlds.
- `pose`: KITTI odometry snippet ATE (paper Table 2, SfMLearner protocol) with the true
  RMSE, and full trajectories (evo Sim(3) ATE/RPE, KITTI t_err/r_err).
- `attention`: ROC AUC of 1 - alpha against moving-object masks (the attention claim).
- `report`: markdown tables in the layout of Tables 1 and 2.
"""

from egodepth.evaluation.attention import attention_motion_auc, roc_auc
from egodepth.evaluation.depth import (
    compute_depth_metrics,
    evaluate_depth_image,
    evaluate_eigen,
    garg_crop,
    velodyne_depth_map,
)
from egodepth.evaluation.pose import (
    compute_snippet_ate,
    evaluate_snippets,
    evaluate_trajectory,
    kitti_odometry_errors,
    snippets_from_middle_poses,
)
from egodepth.evaluation.report import depth_table, pose_table, trajectory_table

__all__ = [
    "attention_motion_auc",
    "compute_depth_metrics",
    "compute_snippet_ate",
    "depth_table",
    "evaluate_depth_image",
    "evaluate_eigen",
    "evaluate_snippets",
    "evaluate_trajectory",
    "garg_crop",
    "kitti_odometry_errors",
    "pose_table",
    "roc_auc",
    "snippets_from_middle_poses",
    "trajectory_table",
    "velodyne_depth_map",
]
