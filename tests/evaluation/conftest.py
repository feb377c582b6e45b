"""Fixtures for the CLI tests: tiny KITTI trees and checkpoints (built by tests/eval_trees.py)."""

import pytest
from eval_trees import build_kitti_odometry, build_kitti_raw, make_checkpoint


@pytest.fixture
def kitti_raw(tmp_path):
    """(root with 3 frames, file list path, dense proj-z depths [3,H,W])."""
    return build_kitti_raw(tmp_path)


@pytest.fixture
def kitti_odometry(tmp_path):
    """(root with sequence 09 of 30 frames, images 64x128; poses [30,4,4])."""
    return build_kitti_odometry(tmp_path)


@pytest.fixture(name="make_checkpoint")
def make_checkpoint_fixture():
    """Factory: path, snippet_length=3, variant -> a tiny untrained checkpoint."""
    return make_checkpoint
