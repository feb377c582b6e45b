import numpy as np
import pytest
from PIL import Image

from egodepth import visualize as vz


def test_colorize_range_and_endpoints():
    x = np.linspace(0.0, 1.0, 100).reshape(10, 10)
    rgb = vz.colorize(x, cmap="gray", vmin=0.0, vmax=1.0)
    assert rgb.dtype == np.uint8 and rgb.shape == (10, 10, 3)
    assert rgb[0, 0].tolist() == [0, 0, 0]
    assert rgb[-1, -1].tolist() == [255, 255, 255]
    # default percentile range: values beyond the 95th percentile saturate
    rgb = vz.colorize(x, cmap="gray")
    assert rgb[-1, -1].tolist() == [255, 255, 255] and rgb[0, 0].tolist() == [0, 0, 0]
    with pytest.raises(ValueError, match="x"):
        vz.colorize(np.zeros((2, 2, 2)))


def test_attention_image_white_is_high_alpha_as_infer_writes_it():
    a = np.array([[0.0, 1.0]])
    img = vz.attention_image(a)
    assert img[0, 0].tolist() == [0, 0, 0] and img[0, 1].tolist() == [255, 255, 255]


def test_figures_written(tmp_path):
    img = np.random.default_rng(0).random((16, 48, 3)).astype(np.float32)
    p = vz.attention_figure(tmp_path / "att.png", [img, img], [img[..., 0], img[..., 1]],
                            disps=[img[..., 2], img[..., 0]])
    assert Image.open(p).size[0] > 0
    n = 20
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 2, 3] = np.arange(n)
    vz.six_dof_figure(tmp_path / "dof.png", poses, poses)
    vz.trajectory_figure(tmp_path / "traj.png", {"gt": poses, "pred": poses[:, :3, 3] * 0.9})
    vz.save_png(tmp_path / "c.png", vz.colorize(img[..., 0]))
    assert all((tmp_path / f).is_file() for f in ("att.png", "dof.png", "traj.png", "c.png"))


def test_six_dof_angles_follow_camera_axes():
    """OpenCV camera: a turn of the car is a rotation about y (yaw), nodding about x (pitch),
    banking about z (roll)."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)[None].repeat(4, 0)
    T[1, :3, :3] = Rotation.from_rotvec([0, np.radians(20), 0]).as_matrix()  # about y
    T[2, :3, :3] = Rotation.from_rotvec([np.radians(5), 0, 0]).as_matrix()  # about x
    T[3, :3, :3] = Rotation.from_rotvec([0, 0, np.radians(3)]).as_matrix()  # about z
    T[1, :3, 3] = [1, 2, 3]
    d = vz._six_dof(T)
    np.testing.assert_allclose(d[1], [1, 2, 3, 0, 0, 20], atol=1e-9)
    np.testing.assert_allclose(d[2, 3:], [0, 5, 0], atol=1e-9)
    np.testing.assert_allclose(d[3, 3:], [3, 0, 0], atol=1e-9)
