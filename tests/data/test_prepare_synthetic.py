"""Prepare a tiny world from `egodepth synth` in both KITTI layouts and check the result."""

import numpy as np
import pytest

from egodepth.data import kitti_odometry as odo
from egodepth.data import kitti_raw as raw
from egodepth.data.dataset import SnippetDataset
from egodepth.data.prepare import prepare_kitti_odometry, prepare_kitti_raw, resize_intrinsics

try:
    from egodepth.synth import synthesize
except ImportError:  # pragma: no cover - only while egodepth.synth is being written
    synthesize = None

pytestmark = pytest.mark.skipif(synthesize is None, reason="egodepth.synth not available")

SRC_WH = (48, 16)
SIZE = (8, 24)
FRAMES = 6


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "world"
    summary = synthesize(out, layout="both", drives=2, frames=FRAMES, size=SRC_WH, seed=0,
                         stereo=True, velodyne=False)
    return summary


def _rel(P):
    return np.linalg.inv(P[:-1]) @ P[1:]


def test_raw_world(world, tmp_path):
    root = world.raw_root
    (test_drive,) = world.test_drives
    (train_drive,) = [d for d in world.drives if not d.startswith(test_drive)]
    static = tmp_path / "static.txt"
    static.write_text(f"2011_09_26 {train_drive} 0000000003\n")
    out = tmp_path / "out"
    s = prepare_kitti_raw(root, out, size=SIZE, test_scenes=world.test_scenes,
                          static_frames=static, val_fraction=0.0)
    assert sorted(r.name for r in s.prepared) == [f"{train_drive}_02", f"{train_drive}_03"]
    assert [e["name"] for e in s.excluded] == [test_drive + "_sync"]
    assert not any(test_drive in p.name for p in out.iterdir())
    targets = [tuple(line.split()) for line in (out / "train.txt").read_text().splitlines()]
    assert sorted(targets) == sorted((f"{train_drive}_{c}", "2") for c in ("02", "03"))
    calib = raw.read_raw_calib(root / "2011_09_26")
    drive_dir = root / "2011_09_26" / train_drive
    packets = [raw.read_oxts(p) for p in raw.oxts_paths(drive_dir)]
    for cam in (2, 3):
        seq = out / f"{train_drive}_{cam:02d}"
        assert len(list(seq.glob("*.png"))) == FRAMES
        np.testing.assert_allclose(np.loadtxt(seq / "cam.txt"),
                                   resize_intrinsics(calib.K(cam), SRC_WH, SIZE[::-1]),
                                   rtol=1e-7)
        gt = odo.read_poses(drive_dir / "egodepth_gt" / f"poses_{cam:02d}.txt")
        np.testing.assert_allclose(odo.read_poses(seq / "poses.txt"), gt, atol=1e-8)
        # Independent check of the oxts -> camera conversion against the renderer's poses.
        np.testing.assert_allclose(raw.oxts_to_poses(packets, calib, camera=cam), gt,
                                   atol=1e-4)
        d = np.load(seq / "depth" / "000002.npy")
        assert d.shape == SIZE and d.dtype == np.float32 and (d >= 0).all() and d.max() > 0
    sample = SnippetDataset(out, height=SIZE[0], width=SIZE[1])[0]
    assert sample["gt_depth"].shape == (1, *SIZE) and sample["moving_mask"].shape == (1, *SIZE)
    assert sample["gt_T_src_from_tgt"].shape == (2, 4, 4)


def test_odometry_world(world, tmp_path):
    root = world.odometry_root
    out = tmp_path / "out"
    s = prepare_kitti_odometry(root, out, sequences=",".join(world.sequences), size=SIZE,
                               cameras=(2, 3))
    assert sorted(r.name for r in s.prepared) == sorted(
        f"{q}_{c}" for q in world.sequences for c in (2, 3)
    )
    for q in world.sequences:
        for cam in (2, 3):
            gt = odo.read_poses(root / "sequences" / q / "egodepth_gt" / f"poses_{cam}.txt")
            got = odo.read_poses(out / f"{q}_{cam}" / "poses.txt")
            np.testing.assert_allclose(_rel(got), _rel(gt), atol=1e-6)
        # KITTI's camera-0 poses file, moved to camera 2 through P2, gives the same motion.
        P2 = odo.read_odometry_calib(root / "sequences" / q / "calib.txt")["P2"]
        cam2 = odo.read_poses(root / "poses" / f"{q}.txt") @ np.linalg.inv(odo.T_cam_from_cam0(P2))
        gt2 = odo.read_poses(root / "sequences" / q / "egodepth_gt" / "poses_2.txt")
        np.testing.assert_allclose(_rel(cam2), _rel(gt2), atol=1e-5)
