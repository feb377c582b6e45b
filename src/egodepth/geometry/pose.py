"""SE(3) poses and the four rotation parametrizations of pose vectors.

A pose vector is [tx, ty, tz, r...]. Every parametrization maps the zero vector to the
identity, so a freshly initialised PoseNet (outputs near 0) predicts "no motion":

- euler (3): SfMLearner's angles (rx, ry, rz), R = Rx(rx) @ Ry(ry) @ Rz(rz).
- quat (3): the imaginary part (qx, qy, qz) of a quaternion with qw = 1, normalised
  (SfmLearner-Pytorch's choice); mat_to_pose_vec returns q_xyz / q_w.
- axis_angle (3): rotation vector, angle = norm (kornia's conversions).
- 6d (6): Zhou et al. (CVPR 2019) continuous representation, the first two columns of R
  as offsets from the identity's (a1 = e1 + r[0:3], a2 = e2 + r[3:6]), Gram-Schmidt.
"""

from __future__ import annotations

import torch
from kornia.geometry import conversions as kc
from torch import Tensor

POSE_DIMS = {"euler": 6, "quat": 6, "axis_angle": 6, "6d": 9}

# The pose vector of the same motion seen in the mirror image (the image flipped left-right,
# x -> -x): T' = M T M with M = diag(-1, 1, 1). A translation loses the sign of its x; a
# rotation is an axial vector, so its x part keeps its sign and y, z lose theirs (euler,
# quat and axis_angle alike); 6d's first column (M R M e1 = -M R e1) keeps x, its second
# (M R e2) loses it. Tested against M T M.
MIRROR_SIGNS = {
    "euler": (-1, 1, 1, 1, -1, -1),
    "quat": (-1, 1, 1, 1, -1, -1),
    "axis_angle": (-1, 1, 1, 1, -1, -1),
    "6d": (-1, 1, 1, 1, -1, -1, -1, 1, 1),
}


def _check_rotation(rotation: str) -> None:
    if rotation not in POSE_DIMS:
        raise ValueError(f"rotation: expected one of {sorted(POSE_DIMS)}, got {rotation!r}")


def euler_to_matrix(angles: Tensor) -> Tensor:
    """angles [...,3] = (rx, ry, rz) -> R = Rx @ Ry @ Rz, [...,3,3] (SfMLearner's euler2mat)."""
    rx, ry, rz = angles.unbind(-1)
    one, zero = torch.ones_like(rx), torch.zeros_like(rx)

    def mat(rows):
        return torch.stack([torch.stack(r, -1) for r in rows], -2)

    cx, sx, cy, sy, cz, sz = rx.cos(), rx.sin(), ry.cos(), ry.sin(), rz.cos(), rz.sin()
    rot_x = mat([[one, zero, zero], [zero, cx, -sx], [zero, sx, cx]])
    rot_y = mat([[cy, zero, sy], [zero, one, zero], [-sy, zero, cy]])
    rot_z = mat([[cz, -sz, zero], [sz, cz, zero], [zero, zero, one]])
    return rot_x @ rot_y @ rot_z


def matrix_to_euler(R: Tensor) -> Tensor:
    """Inverse of `euler_to_matrix` for |ry| < pi/2. R: [...,3,3] -> [...,3]."""
    ry = torch.asin(R[..., 0, 2].clamp(-1.0, 1.0))
    rz = torch.atan2(-R[..., 0, 1], R[..., 0, 0])
    rx = torch.atan2(-R[..., 1, 2], R[..., 2, 2])
    return torch.stack([rx, ry, rz], -1)


def sixd_to_matrix(r: Tensor) -> Tensor:
    """r [...,6] (offsets from the identity's first two columns) -> R [...,3,3]."""
    e = torch.eye(3, dtype=r.dtype, device=r.device)
    a1 = r[..., 0:3] + e[:, 0]
    a2 = r[..., 3:6] + e[:, 1]
    b1 = torch.nn.functional.normalize(a1, dim=-1)
    b2 = torch.nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], -1)


def _flat(fn, x: Tensor, in_dims: int) -> Tensor:
    """Apply a kornia conversion that wants [N, ...] to any leading batch shape."""
    lead = x.shape[: x.dim() - in_dims]
    y = fn(x.reshape(-1, *x.shape[x.dim() - in_dims :]))
    return y.reshape(*lead, *y.shape[1:])


def rotation_to_matrix(r: Tensor, rotation: str) -> Tensor:
    """Rotation part of a pose vector [...,k] -> [...,3,3]."""
    _check_rotation(rotation)
    if rotation == "euler":
        return euler_to_matrix(r)
    if rotation == "axis_angle":
        return _flat(kc.axis_angle_to_rotation_matrix, r, 1)
    if rotation == "quat":
        q = torch.cat([torch.ones_like(r[..., :1]), r], -1)  # kornia order: w, x, y, z
        q = torch.nn.functional.normalize(q, dim=-1)
        return _flat(kc.quaternion_to_rotation_matrix, q, 1)
    return sixd_to_matrix(r)


def matrix_to_rotation(R: Tensor, rotation: str) -> Tensor:
    """[...,3,3] -> the rotation part of a pose vector, inverse of `rotation_to_matrix`."""
    _check_rotation(rotation)
    if rotation == "euler":
        return matrix_to_euler(R)
    if rotation == "axis_angle":
        return _flat(kc.rotation_matrix_to_axis_angle, R, 2)
    if rotation == "quat":
        q = _flat(kc.rotation_matrix_to_quaternion, R.contiguous(), 2)  # w, x, y, z
        return q[..., 1:] / q[..., :1]
    e = torch.eye(3, dtype=R.dtype, device=R.device)
    return torch.cat([R[..., :, 0] - e[:, 0], R[..., :, 1] - e[:, 1]], -1)


def pose_vec_to_mat(vec: Tensor, rotation: str = "euler") -> Tensor:
    """Pose vector [..., POSE_DIMS[rotation]] = [t, r] -> T [...,4,4]."""
    _check_rotation(rotation)
    if vec.shape[-1] != POSE_DIMS[rotation]:
        raise ValueError(
            f"vec: expected [...,{POSE_DIMS[rotation]}] for rotation={rotation!r}, "
            f"got {list(vec.shape)}"
        )
    R = rotation_to_matrix(vec[..., 3:], rotation)
    T = torch.zeros(*vec.shape[:-1], 4, 4, dtype=vec.dtype, device=vec.device)
    T[..., :3, :3] = R
    T[..., :3, 3] = vec[..., :3]
    T[..., 3, 3] = 1.0
    return T


def circular_sideways(vec: Tensor, rotation: str = "euler") -> Tensor:
    """Pose vectors with tx = tz tan(ry/2), ry = atan2(R[0,2], R[2,2]) the turn of the optical
    axis about the camera's y axis: a camera moving along its heading on an arc (the torch
    twin of evaluation.motion_prior.circular_steps, for PoseNet and test-time refinement)."""
    R = pose_vec_to_mat(vec.float(), rotation)[..., :3, :3]
    ry = torch.atan2(R[..., 0, 2], R[..., 2, 2])
    tx = (vec[..., 2].float() * torch.tan(ry / 2)).to(vec.dtype)
    return torch.cat([tx[..., None], vec[..., 1:]], -1)


def mat_to_pose_vec(T: Tensor, rotation: str = "euler") -> Tensor:
    """T [...,4,4] -> pose vector [..., POSE_DIMS[rotation]]."""
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"T: expected [...,4,4], got {list(T.shape)}")
    return torch.cat([T[..., :3, 3], matrix_to_rotation(T[..., :3, :3], rotation)], -1)


def se3_inverse(T: Tensor) -> Tensor:
    """Closed-form inverse of rigid transforms: [R t]^-1 = [R^T, -R^T t]. T: [...,4,4]."""
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"T: expected [...,4,4], got {list(T.shape)}")
    R_t = T[..., :3, :3].transpose(-1, -2)
    inv = torch.zeros_like(T)
    inv[..., :3, :3] = R_t
    inv[..., :3, 3] = -(R_t @ T[..., :3, 3:4]).squeeze(-1)
    inv[..., 3, 3] = 1.0
    return inv


def compose(T_a_from_b: Tensor, T_b_from_c: Tensor) -> Tensor:
    """T_a_from_c = T_a_from_b @ T_b_from_c. Both [...,4,4]."""
    return T_a_from_b @ T_b_from_c
