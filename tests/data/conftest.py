from pathlib import Path

import numpy as np
import pytest
from kitti_fixtures import make_drive


@pytest.fixture
def raw_root(tmp_path: Path) -> Path:
    """Two training drives and one Eigen test scene (2011_09_26_drive_0002)."""
    root = tmp_path / "raw"
    make_drive(root, "2011_09_26", 1, frames=8)
    make_drive(root, "2011_09_26", 5, frames=7, yaw=np.pi / 2)
    make_drive(root, "2011_09_26", 2, frames=6)
    return root
