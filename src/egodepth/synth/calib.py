# ruff: noqa: E501  (calibration lines are copied verbatim from the KITTI files)
"""The real calibration of KITTI raw 2011_09_26, scaled to the render size.

Values copied from the date's calib_cam_to_cam.txt / calib_velo_to_cam.txt /
calib_imu_to_velo.txt (the files in the shared kitti_format_samples), so a synthetic drive
has KITTI's camera geometry, baseline and sensor mounting.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

KITTI_SIZE = (1242, 375)  # S_rect_0x: (W, H)

_CAM_TO_CAM = """\
calib_time: 09-Jan-2012 13:57:47
corner_dist: 9.950000e-02
S_00: 1.392000e+03 5.120000e+02
K_00: 9.842439e+02 0.000000e+00 6.900000e+02 0.000000e+00 9.808141e+02 2.331966e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_00: -3.728755e-01 2.037299e-01 2.219027e-03 1.383707e-03 -7.233722e-02
R_00: 1.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00
T_00: 2.573699e-16 -1.059758e-16 1.614870e-16
S_rect_00: 1.242000e+03 3.750000e+02
R_rect_00: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
P_rect_00: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
S_01: 1.392000e+03 5.120000e+02
K_01: 9.895267e+02 0.000000e+00 7.020000e+02 0.000000e+00 9.878386e+02 2.455590e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_01: -3.644661e-01 1.790019e-01 1.148107e-03 -6.298563e-04 -5.314062e-02
R_01: 9.993513e-01 1.860866e-02 -3.083487e-02 -1.887662e-02 9.997863e-01 -8.421873e-03 3.067156e-02 8.998467e-03 9.994890e-01
T_01: -5.370000e-01 4.822061e-03 -1.252488e-02
S_rect_01: 1.242000e+03 3.750000e+02
R_rect_01: 9.996878e-01 -8.976826e-03 2.331651e-02 8.876121e-03 9.999508e-01 4.418952e-03 -2.335503e-02 -4.210612e-03 9.997184e-01
P_rect_01: 7.215377e+02 0.000000e+00 6.095593e+02 -3.875744e+02 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
S_02: 1.392000e+03 5.120000e+02
K_02: 9.597910e+02 0.000000e+00 6.960217e+02 0.000000e+00 9.569251e+02 2.241806e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_02: -3.691481e-01 1.968681e-01 1.353473e-03 5.677587e-04 -6.770705e-02
R_02: 9.999758e-01 -5.267463e-03 -4.552439e-03 5.251945e-03 9.999804e-01 -3.413835e-03 4.570332e-03 3.389843e-03 9.999838e-01
T_02: 5.956621e-02 2.900141e-04 2.577209e-03
S_rect_02: 1.242000e+03 3.750000e+02
R_rect_02: 9.998817e-01 1.511453e-02 -2.841595e-03 -1.511724e-02 9.998853e-01 -9.338510e-04 2.827154e-03 9.766976e-04 9.999955e-01
P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
S_03: 1.392000e+03 5.120000e+02
K_03: 9.037596e+02 0.000000e+00 6.957519e+02 0.000000e+00 9.019653e+02 2.242509e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_03: -3.639558e-01 1.788651e-01 6.029694e-04 -3.922424e-04 -5.382460e-02
R_03: 9.995599e-01 1.699522e-02 -2.431313e-02 -1.704422e-02 9.998531e-01 -1.809756e-03 2.427880e-02 2.223358e-03 9.997028e-01
T_03: -4.731050e-01 5.551470e-03 -5.250882e-03
S_rect_03: 1.242000e+03 3.750000e+02
R_rect_03: 9.998321e-01 -7.193136e-03 1.685599e-02 7.232804e-03 9.999712e-01 -2.293585e-03 -1.683901e-02 2.415116e-03 9.998553e-01
P_rect_03: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
"""

_VELO_TO_CAM = """\
calib_time: 15-Mar-2012 11:37:16
R: 7.533745e-03 -9.999714e-01 -6.166020e-04 1.480249e-02 7.280733e-04 -9.998902e-01 9.998621e-01 7.523790e-03 1.480755e-02
T: -4.069766e-03 -7.631618e-02 -2.717806e-01
delta_f: 0.000000e+00 0.000000e+00
delta_c: 0.000000e+00 0.000000e+00
"""

_IMU_TO_VELO = """\
calib_time: 25-May-2012 16:47:16
R: 9.999976e-01 7.553071e-04 -2.035826e-03 -7.854027e-04 9.998898e-01 -1.482298e-02 2.024406e-03 1.482454e-02 9.998881e-01
T: -8.086759e-01 3.195559e-01 -7.997231e-01
"""


def _parse(text: str) -> dict[str, np.ndarray | str]:
    out: dict[str, np.ndarray | str] = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        try:
            out[key] = np.array([float(x) for x in value.split()])
        except ValueError:
            out[key] = value.strip()
    return out


CAM_TO_CAM = _parse(_CAM_TO_CAM)
VELO_TO_CAM = _parse(_VELO_TO_CAM)
IMU_TO_VELO = _parse(_IMU_TO_VELO)


def _rt(R: np.ndarray, T: np.ndarray) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = np.asarray(R).reshape(3, 3)
    M[:3, 3] = T
    return M


def resize_matrix(size: tuple[int, int], from_size: tuple[int, int] = KITTI_SIZE) -> np.ndarray:
    """S [3,3] with x_new = S @ x_old for pixel-centre coordinates (centres at integers):
    c' = (c + 0.5) s - 0.5, as egodepth.geometry.scale_intrinsics."""
    sx, sy = size[0] / from_size[0], size[1] / from_size[1]
    return np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Rig:
    """The sensor rig at one render size (W, H). All matrices float64.

    P_rect[i]: [3,4] rectified projection of camera i (0..3) at this size, = K [I | t_i];
    R_rect_00: [4,4]; T_cam0_from_velo: [4,4] (unrectified cam 0, KITTI's Tr_velo_to_cam);
    T_velo_from_imu: [4,4].
    """

    size: tuple[int, int]
    P_rect: tuple[np.ndarray, ...]
    R_rect_00: np.ndarray
    T_cam0_from_velo: np.ndarray
    T_velo_from_imu: np.ndarray

    @property
    def K(self) -> np.ndarray:
        """[3,3] intrinsics shared by the rectified cameras."""
        return self.P_rect[2][:, :3].copy()

    def T_cam_from_cam0rect(self, cam: int) -> np.ndarray:
        """[4,4] rectified camera `cam` from rectified camera 0: t = K^-1 P[:,3]."""
        M = np.eye(4)
        M[:3, 3] = np.linalg.solve(self.P_rect[cam][:, :3], self.P_rect[cam][:, 3])
        return M

    def T_cam_from_velo(self, cam: int) -> np.ndarray:
        """[4,4] rectified camera `cam` from velodyne; P_rect[cam] @ this = the projection
        P_rect_0x @ R_rect_00 @ Tr_velo_to_cam that KITTI tools use."""
        return self.T_cam_from_cam0rect(cam) @ self.R_rect_00 @ self.T_cam0_from_velo

    def T_cam_from_imu(self, cam: int) -> np.ndarray:
        return self.T_cam_from_velo(cam) @ self.T_velo_from_imu


def kitti_rig(size: tuple[int, int]) -> Rig:
    """The 2011_09_26 rig with its rectified cameras resized to `size` = (W, H)."""
    S = resize_matrix(size)
    P = tuple(S @ CAM_TO_CAM[f"P_rect_0{i}"].reshape(3, 4) for i in range(4))
    R_rect = np.eye(4)
    R_rect[:3, :3] = CAM_TO_CAM["R_rect_00"].reshape(3, 3)
    return Rig(
        size=tuple(size),
        P_rect=P,
        R_rect_00=R_rect,
        T_cam0_from_velo=_rt(VELO_TO_CAM["R"], VELO_TO_CAM["T"]),
        T_velo_from_imu=_rt(IMU_TO_VELO["R"], IMU_TO_VELO["T"]),
    )


def camera_height(cam: int = 2) -> float:
    """Metres from rectified camera `cam` to the world's road (the plane z = 0) with the
    vehicle level: the IMU at trajectory.IMU_HEIGHT plus the rig's offset (1.659 m for
    camera 2; KITTI's setup page gives 1.65 m). Pitch and roll (at most 3 degrees) move it by
    up to a few centimetres a frame."""
    from egodepth.synth.trajectory import IMU_HEIGHT

    T_imu_from_cam = np.linalg.inv(kitti_rig(KITTI_SIZE).T_cam_from_imu(cam))
    return float(IMU_HEIGHT + T_imu_from_cam[2, 3])
