"""Prepare a tiny world from `egodepth synth` in both KITTI layouts and check the result."""

import json
import shutil

import numpy as np
import pytest

from egodepth.cli import main
from egodepth.data import kitti_odometry as odo
from egodepth.data import kitti_raw as raw
from egodepth.data.dataset import SnippetDataset
from egodepth.data.prepare import prepare_kitti_odometry, prepare_kitti_raw, resize_intrinsics
from egodepth.errors import InputError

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
                               cameras=(2, 3), test_sequences=None)  # all, test one too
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


RENAMED = "2011_09_26_drive_0022_sync"  # real KITTI: frames 2 and 3 listed as static


@pytest.fixture(scope="module")
def world3(tmp_path_factory):
    """Three drives: the world holds out drive 0003, the shipped Eigen list names 0002.
    Drive 0001 is renamed 0022, whose target frames 2 and 3 the shipped static list drops;
    the world's own static list names frame 3 only."""
    out = tmp_path_factory.mktemp("synth3") / "world"
    s = synthesize(out, layout="raw", drives=3, frames=FRAMES, size=SRC_WH, seed=1,
                   stereo=False, velodyne=False)
    date = s.raw_root / "2011_09_26"
    (date / "2011_09_26_drive_0001_sync").rename(date / RENAMED)
    (s.raw_root / "static_frames.txt").write_text(f"2011_09_26 {RENAMED} 0000000003\n")
    return s


def _targets(out):
    text = (out / "train.txt").read_text() + (out / "val.txt").read_text()
    return sorted(tuple(x.split()) for x in text.splitlines())


def test_world_lists_win_over_the_shipped_kitti_lists(world3, tmp_path, capsys):
    from egodepth.splits import read_static_frames

    assert {(RENAMED, 2), (RENAMED, 3)} <= read_static_frames()  # else this test proves nothing
    root = world3.raw_root
    assert world3.test_drives == ["2011_09_26_drive_0003"]
    out = tmp_path / "out"
    assert main(["prepare", "kitti-raw", "--root", str(root), "--out", str(out),
                 "--size", "24x8", "--val-fraction", "0"]) == 0
    said = capsys.readouterr().out
    assert f"test scenes: {root / 'test_scenes_eigen.txt'} (the root's own list" in said
    assert f"static frames: {root / 'static_frames.txt'} (the root's own list" in said
    summary = json.loads((out / "summary.json").read_text())
    assert [e["name"] for e in summary["excluded"]] == ["2011_09_26_drive_0003_sync"]
    assert _targets(out) == [("2011_09_26_drive_0002_sync_02", "2"),
                             ("2011_09_26_drive_0002_sync_02", "3"), (f"{RENAMED}_02", "2")]
    assert summary["static_targets_excluded"] == 1 and len(summary["notes"]) == 2


def test_shipped_lists_skip_synthetic_drives_of_a_world_without_lists(world3, tmp_path):
    root = tmp_path / "raw"
    shutil.copytree(world3.raw_root, root)
    (root / "static_frames.txt").unlink()  # a world written before it carried this list
    s = prepare_kitti_raw(root, tmp_path / "a", size=SIZE, val_fraction=0.0)
    assert "not applied to the 3 synthetic drives" in s.notes[1]
    assert s.static_targets_excluded == 0 and s.train == 4  # 2 drives x targets 2, 3
    assert [e["name"] for e in s.excluded] == ["2011_09_26_drive_0003_sync"]
    (root / "test_scenes_eigen.txt").unlink()
    s = prepare_kitti_raw(root, tmp_path / "b", size=SIZE, val_fraction=0.0)
    assert s.excluded == [] and s.train == 6  # no list at all: 3 drives x targets 2, 3
    # asked for by name, the shipped lists apply to every drive: 0002 is an Eigen test scene
    s = prepare_kitti_raw(root, tmp_path / "c", size=SIZE, val_fraction=0.0,
                          test_scenes="shipped", static_frames="shipped")
    assert [e["name"] for e in s.excluded] == ["2011_09_26_drive_0002_sync"]
    assert s.static_targets_excluded == 2 and s.train == 2


def test_odometry_world_leaves_its_test_sequence_out(world, tmp_path):
    root = world.odometry_root
    assert world.test_sequences == ["01"]
    s = prepare_kitti_odometry(root, tmp_path / "out", sequences="00-01", size=SIZE,
                               val_fraction=0.0)
    assert [r.name for r in s.prepared] == ["00_2"]
    assert s.excluded == [{"name": "01", "reason": "test sequence"}]
    assert s.notes == [f"test sequences: {root / 'test_sequences.txt'} (the root's own list)"]
    with pytest.raises(InputError, match="no sequence to prepare .all 1 left out as test seq"):
        prepare_kitti_odometry(root, tmp_path / "o2", sequences="01", size=SIZE)
