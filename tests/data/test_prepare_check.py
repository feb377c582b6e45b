"""prepare kitti-raw / kitti-odometry --check: the dry run reports what a KITTI root holds
and lacks for training and evaluation, exits 0 / 2, and writes nothing."""

import hashlib
from pathlib import Path

import pytest
from eval_trees import build_kitti_odometry, build_kitti_raw
from kitti_fixtures import make_drive, make_odometry

from egodepth.cli import main

TEST_DRIVE = "2011_09_26/2011_09_26_drive_0002_sync"  # an Eigen test scene


def _snapshot(top: Path) -> dict[str, str]:
    """Every file's sha256 and every folder under `top`, to prove nothing was written."""
    out = {}
    for p in sorted(top.rglob("*")):
        rel = str(p.relative_to(top))
        out[rel] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
    return out


def _check(capsys, tmp_path: Path, *argv: str) -> tuple[int, list[str]]:
    before = _snapshot(tmp_path)
    rc = main(["prepare", *argv, "--check"])
    assert _snapshot(tmp_path) == before  # read only
    return rc, capsys.readouterr().out.splitlines()


def _raw_world(tmp_path: Path) -> Path:
    """A training drive and the test scene 0002, with the root's own Eigen list of its 6
    frames (eval-depth and --check read the root's list first, as for a synthetic world)."""
    root = tmp_path / "raw"
    make_drive(root, "2011_09_26", 1, frames=8)
    make_drive(root, "2011_09_26", 2, frames=6)
    (root / "test_files_eigen.txt").write_text(
        "".join(f"{TEST_DRIVE}/image_02/data/{i:010d}.png\n" for i in range(6))
    )
    return root


def test_complete_raw_root_is_ready(tmp_path, capsys):
    root = _raw_world(tmp_path)
    rc, lines = _check(capsys, tmp_path, "kitti-raw", "--root", str(root))
    assert rc == 0
    assert not [line for line in lines if line.startswith(("missing", "warning"))]
    assert "present: 2011_09_26/2011_09_26_drive_0001_sync: image_02 8 frames, image_03 8 " \
        "frames, oxts 8, velodyne 8" in lines
    assert f"present: {TEST_DRIVE}: Eigen test scene (eval-depth only)" in lines
    assert lines[-1].endswith("training ready, 1 drive, 2 sequences; eval-depth ready, "
                              "6 of 6 test frames; 0 warnings")
    assert not (tmp_path / "prepared").exists()


def test_raw_root_with_parts_removed(tmp_path, capsys):
    root = _raw_world(tmp_path)
    drive = root / "2011_09_26" / "2011_09_26_drive_0001_sync"
    for p in (drive / "image_03" / "data").iterdir():
        p.unlink()
    (drive / "image_03" / "data").rmdir()
    (drive / "image_02" / "timestamps.txt").unlink()
    for p in (drive / "oxts" / "data").iterdir():
        p.unlink()
    (root / TEST_DRIVE / "velodyne_points" / "data" / "0000000004.bin").unlink()
    (root / TEST_DRIVE / "image_02" / "data" / "0000000005.png").unlink()
    rc, lines = _check(capsys, tmp_path, "kitti-raw", "--root", str(root))
    assert rc == 2
    missing = [line for line in lines if line.startswith("missing")]
    assert missing == [
        f"missing for training: {drive}/image_03/data: not found",
        f"missing for eval-depth: Eigen test images: 5 of 6 present ({root}/test_files_eigen.txt"
        f" (the root's own list)); first missing: {TEST_DRIVE}/image_02/data/0000000005.png",
        f"missing for eval-depth: Eigen test velodyne scans: 5 of 6 present ({root}/"
        f"test_files_eigen.txt (the root's own list)); first missing: "
        f"{TEST_DRIVE}/velodyne_points/data/0000000004.bin",
    ]
    warnings = [line for line in lines if line.startswith("warning")]
    assert len(warnings) == 2
    assert f"{drive}/image_02/timestamps.txt: not found" in warnings[0]
    assert f"{drive}/oxts/data: no oxts records" in warnings[1]
    assert lines[-1].endswith("training NOT ready (1 problem), 1 drive, 1 sequence; eval-depth "
                              "NOT ready (2 problems), 4 of 6 test frames; 2 warnings")


def test_raw_calibration_missing(tmp_path, capsys):
    root = _raw_world(tmp_path)
    (root / "2011_09_26" / "calib_velo_to_cam.txt").unlink()
    rc, lines = _check(capsys, tmp_path, "kitti-raw", "--root", str(root), "--cameras", "2")
    assert rc == 2
    assert f"missing for training: {root}/2011_09_26/calib_velo_to_cam.txt: calibration " \
        "file not found" in lines


def test_tiny_eval_tree_counts_the_shipped_eigen_list(tmp_path, capsys):
    root, _, _ = build_kitti_raw(tmp_path)  # 3 frames of drive 0001 (image_02 only)
    rc, lines = _check(capsys, tmp_path, "kitti-raw", "--root", str(root))
    assert rc == 2
    assert any("image_02/data: 3 frames, expected at least 5" in line for line in lines)
    eigen = [line for line in lines if "Eigen test images" in line]
    assert eigen == [
        "missing for eval-depth: Eigen test images: 0 of 697 present (the shipped Eigen list);"
        " first missing: 2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png, "
        "2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000054.png, "
        "2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000042.png"
    ]


def test_missing_root(tmp_path, capsys):
    rc, lines = _check(capsys, tmp_path, "kitti-raw", "--root", str(tmp_path / "nope"))
    assert rc == 2
    assert f"missing for training: {tmp_path}/nope: KITTI raw root folder not found" in lines


def test_tiny_odometry_tree(tmp_path, capsys):
    root, _ = build_kitti_odometry(tmp_path)  # sequence 09 only
    rc, lines = _check(capsys, tmp_path, "kitti-odometry", "--root", str(root))
    assert rc == 2
    assert "present: sequences/09 (eval-pose): image_2 30 frames, calib.txt, times.txt, " \
        "poses/09.txt" in lines
    assert f"missing for eval-pose: {root}/sequences/10: sequence not found" in lines
    assert sum(line.startswith("missing for training") for line in lines) == 9  # 00-08
    assert "eval-pose NOT ready (1 problem), 1 of 2 sequences (09, 10)" in lines[-1]


def test_odometry_ready_and_with_parts_removed(tmp_path, capsys):
    root = tmp_path / "odom"
    for s in ("00", "09", "10"):
        make_odometry(root, s)
    argv = ("kitti-odometry", "--root", str(root), "--sequences", "00")
    rc, lines = _check(capsys, tmp_path, *argv)
    assert rc == 0, lines
    assert lines[-1].endswith("training ready, 1 of 1 sequences (00); eval-pose ready, 2 of 2 "
                              "sequences (09, 10); 0 warnings")
    (root / "poses" / "10.txt").unlink()
    (root / "poses" / "00.txt").unlink()
    (root / "sequences" / "09" / "times.txt").write_text("0.0\n0.1\n")
    rc, lines = _check(capsys, tmp_path, *argv)
    assert rc == 2
    missing = [line for line in lines if line.startswith("missing")]
    assert missing == [
        f"missing for eval-pose: {root}/poses/00.txt: not found (KITTI's ground truth for "
        "00-10; eval-pose --sequences 00 needs it, prepare leaves the poses out)",
        "missing for eval-pose: sequences/09: 6 frames, 6 poses (09.txt), 2 times (expected "
        "one each a frame)",
        f"missing for eval-pose: {root}/poses/10.txt: pose file not found",
    ]
    assert "training ready" in lines[-1]


def test_prepare_without_out_or_check_is_refused(tmp_path, capsys):
    root = _raw_world(tmp_path)
    assert main(["prepare", "kitti-raw", "--root", str(root)]) == 2
    assert "--out: required (or --check" in capsys.readouterr().err


@pytest.mark.parametrize("source", ["kitti-raw", "kitti-odometry"])
def test_check_in_help(source, capsys):
    with pytest.raises(SystemExit):
        main(["prepare", source, "--help"])
    assert "--check" in capsys.readouterr().out
