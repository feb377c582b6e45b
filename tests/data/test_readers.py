import numpy as np
import pytest
from kitti_fixtures import SAMPLE_DATE, enu_to_latlon, make_drive, make_odometry, oxts_line

from egodepth.data import kitti_odometry as odo
from egodepth.data import kitti_raw as raw
from egodepth.errors import InputError

DRIVE = SAMPLE_DATE / "2011_09_26_drive_0001_sync"


def test_real_sample_calibration_parses():
    calib = raw.read_raw_calib(SAMPLE_DATE)
    assert calib.P_rect_02.shape == (3, 4) and calib.P_rect_03.shape == (3, 4)
    assert calib.P_rect_02[0, 0] == pytest.approx(721.5377)
    assert calib.S_rect_02 == (1242, 375)
    assert calib.R_rect_00_4x4.shape == (4, 4)
    np.testing.assert_allclose(calib.R_rect_00 @ calib.R_rect_00.T, np.eye(3), atol=1e-5)
    assert calib.T_cam0_from_velo[:3, 3] == pytest.approx([-4.069766e-03, -7.631618e-02,
                                                           -2.717806e-01])
    assert calib.T_velo_from_imu[:3, 3] == pytest.approx([-8.086759e-01, 3.195559e-01,
                                                          -7.997231e-01])
    # Camera 2 sits ~6 cm left of camera 0 (its origin at x = -0.06 in camera 0 coords),
    # camera 3 ~0.48 m right: the well-known KITTI rig.
    assert np.linalg.inv(calib.T_cam_from_rect0(2))[0, 3] == pytest.approx(-0.0598, abs=1e-3)
    assert np.linalg.inv(calib.T_cam_from_rect0(3))[0, 3] == pytest.approx(0.4733, abs=1e-3)
    # The velodyne's forward axis (x) looks along the camera's optical axis (z).
    assert calib.T_cam_from_velo(2)[:3, :3] @ [1, 0, 0] == pytest.approx([0, 0, 1], abs=0.02)
    # A velodyne point 10 m ahead projects near the image centre row.
    uvw = calib.P_velo_to_image(2) @ [10.0, 0.0, 0.0, 1.0]
    assert 0 < uvw[0] / uvw[2] < 1242 and 0 < uvw[1] / uvw[2] < 375


def test_real_sample_oxts_and_timestamps_parse():
    p = raw.read_oxts(DRIVE / "oxts" / "data" / "0000000000.txt")
    assert p.lat == pytest.approx(49.015003823272) and p.yaw == pytest.approx(-2.6087069803847)
    assert (p.navstat, p.numsats, p.orimode) == (4, 11, 6) and isinstance(p.numsats, int)
    t = raw.read_timestamps(DRIVE / "image_02" / "timestamps.txt")
    assert t.shape == (108,)
    assert np.diff(t) == pytest.approx(np.full(107, 0.1036), abs=0.003)  # ~10 Hz
    for sub in ("oxts", "velodyne_points"):
        assert raw.read_timestamps(DRIVE / sub / "timestamps.txt").shape == (108,)


def test_timestamp_value(tmp_path):
    from datetime import datetime, timezone

    path = tmp_path / "stamps.txt"
    path.write_text("2011-09-26 13:02:25.961661696\n")
    t = raw.read_timestamps(path)
    ref = datetime(2011, 9, 26, 13, 2, 25, tzinfo=timezone.utc).timestamp()
    assert t[0] - ref == pytest.approx(0.961661696, abs=1e-6)


def test_velodyne_round_trip_and_wrong_size(tmp_path):
    scan = np.arange(40, dtype=np.float32).reshape(10, 4)
    scan.tofile(tmp_path / "a.bin")
    out = raw.read_velodyne(tmp_path / "a.bin")
    assert out.dtype == np.float32 and out.shape == (10, 4)
    np.testing.assert_array_equal(out, scan)
    (tmp_path / "b.bin").write_bytes(scan.tobytes()[:-4])
    with pytest.raises(InputError, match=r"b\.bin.*multiple of 16"):
        raw.read_velodyne(tmp_path / "b.bin")
    with pytest.raises(InputError, match="not found"):
        raw.read_velodyne(tmp_path / "missing.bin")


def test_bad_oxts_record(tmp_path):
    (tmp_path / "o.txt").write_text("1 2 3\n")
    with pytest.raises(InputError, match=r"o\.txt.*30 numbers"):
        raw.read_oxts(tmp_path / "o.txt")


def test_missing_calibration_names_the_file(tmp_path):
    make_drive(tmp_path, "2011_09_26", 1, frames=5)
    (tmp_path / "2011_09_26" / "calib_imu_to_velo.txt").unlink()
    with pytest.raises(InputError, match="calib_imu_to_velo.txt"):
        raw.read_raw_calib(tmp_path / "2011_09_26")


@pytest.mark.parametrize("key, index, value, message", [
    ("P_rect_02", 0, "nan", "P_rect_02 holds nan or inf"),
    ("P_rect_03", 5, "0", "P_rect_03 has focal lengths fx=721.538, fy=0"),
    ("P_rect_02", 0, "-721.5", "P_rect_02 has focal lengths fx=-721.5"),
    ("R_rect_00", 4, "inf", "R_rect_00 holds nan or inf"),
])
def test_calibration_with_impossible_numbers_is_refused(tmp_path, key, index, value, message):
    make_drive(tmp_path, "2011_09_26", 1, frames=5)
    path = tmp_path / "2011_09_26" / "calib_cam_to_cam.txt"
    lines = path.read_text().splitlines()
    for i, line in enumerate(lines):
        if line.startswith(key + ":"):
            numbers = line.split()[1:]
            numbers[index] = value
            lines[i] = f"{key}: {' '.join(numbers)}"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=f"calib_cam_to_cam.txt: {message}"):
        raw.read_raw_calib(tmp_path / "2011_09_26")


def _packets(tmp_path, positions, yaw):
    lat0, lon0 = 49.0, 8.4
    paths = []
    for i, (x, y) in enumerate(positions):
        lat, lon = enu_to_latlon(x, y, lat0, lon0)
        paths.append(tmp_path / f"{i}.txt")
        paths[-1].write_text(oxts_line(lat, lon, 100.0, 0.0, 0.0, yaw))
    return [raw.read_oxts(p) for p in paths]


@pytest.mark.parametrize("yaw", [0.0, np.pi / 2, -2.6])
def test_oxts_driving_forward_moves_camera_along_z(tmp_path, yaw):
    """A car driving 1 m a frame along its heading: the camera moves ~1 m along its +z."""
    positions = [(i * np.cos(yaw), i * np.sin(yaw)) for i in range(4)]
    packets = _packets(tmp_path, positions, yaw)
    imu = raw.oxts_to_imu_poses(packets)
    np.testing.assert_allclose(imu[3, :3, 3], [3 * np.cos(yaw), 3 * np.sin(yaw), 0], atol=1e-6)
    calib = raw.read_raw_calib(SAMPLE_DATE)
    poses = raw.oxts_to_poses(packets, calib)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
    for i in range(4):
        np.testing.assert_allclose(poses[i, :3, :3], np.eye(3), atol=1e-9)
        t = poses[i, :3, 3]
        assert np.linalg.norm(t) == pytest.approx(i, abs=1e-6)
        assert t[2] == pytest.approx(i, abs=0.02 * i + 1e-9)  # forward = +z (OpenCV)


def test_oxts_turning_left_is_a_camera_yaw(tmp_path):
    """A heading increase (counter-clockwise seen from above) turns the camera to its left."""
    packets = _packets(tmp_path, [(0, 0), (0, 0)], 0.0)
    packets[1].yaw = 0.1
    poses = raw.oxts_to_poses(packets, raw.read_raw_calib(SAMPLE_DATE))
    forward = poses[1, :3, :3] @ [0, 0, 1.0]
    assert forward[0] == pytest.approx(-np.sin(0.1), abs=0.01)  # towards -x = left


def test_list_drives(tmp_path):
    make_drive(tmp_path, "2011_09_26", 3, frames=5)
    make_drive(tmp_path, "2011_09_26", 1, frames=5)
    (tmp_path / "2011_09_26" / "not_a_drive").mkdir()
    assert [d.name for d in raw.list_drives(tmp_path)] == [
        "2011_09_26_drive_0001_sync", "2011_09_26_drive_0003_sync"
    ]
    with pytest.raises(InputError):
        raw.list_drives(tmp_path / "nope")


def test_odometry_calib_times_poses(tmp_path):
    seq = make_odometry(tmp_path, "04", frames=5)
    calib = odo.read_odometry_calib(seq / "calib.txt")
    assert set(calib) == {"P0", "P1", "P2", "P3", "Tr"}
    assert calib["P2"].shape == (3, 4) and calib["Tr"].shape == (4, 4)
    np.testing.assert_allclose(calib["Tr"], np.eye(4))
    assert odo.read_times(seq / "times.txt") == pytest.approx([0, 0.1, 0.2, 0.3, 0.4])
    poses = odo.read_poses(tmp_path / "poses" / "04.txt")
    assert poses.shape == (5, 4, 4) and poses[3, 2, 3] == 3.0
    assert (poses[:, 3] == [0, 0, 0, 1]).all()
    (tmp_path / "bad.txt").write_text("1 2 3\n")
    with pytest.raises(InputError, match=r"bad\.txt:1"):
        odo.read_poses(tmp_path / "bad.txt")
    (seq / "calib.txt").write_text("P0: 1 2 3\n")
    with pytest.raises(InputError, match="P0"):
        odo.read_odometry_calib(seq / "calib.txt")


def test_write_read_poses_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    poses = np.tile(np.eye(4), (6, 1, 1))
    poses[:, :3, :3] = Rotation.random(6, random_state=1).as_matrix()
    poses[:, :3, 3] = rng.normal(size=(6, 3)) * 100
    odo.write_poses(tmp_path / "p.txt", poses)
    lines = (tmp_path / "p.txt").read_text().splitlines()
    assert len(lines) == 6 and all(len(line.split()) == 12 for line in lines)
    np.testing.assert_allclose(odo.read_poses(tmp_path / "p.txt"), poses, rtol=1e-8, atol=1e-9)
    with pytest.raises(ValueError, match="poses"):
        odo.write_poses(tmp_path / "q.txt", np.eye(4))


def test_parse_sequences():
    assert odo.parse_sequences("00-03") == ["00", "01", "02", "03"]
    assert odo.parse_sequences("09,10") == ["09", "10"]
    assert odo.parse_sequences("0-1,5") == ["00", "01", "05"]
    for bad in ("", "a-b", "5-2"):
        with pytest.raises(InputError, match="--sequences"):
            odo.parse_sequences(bad)
