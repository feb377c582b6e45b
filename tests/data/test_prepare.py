import json
import os

import numpy as np
import pytest
import torch
from kitti_fixtures import SAMPLE_DATE, make_drive, make_odometry, write_image
from PIL import Image

from egodepth.cli import main
from egodepth.data import kitti_odometry as odo
from egodepth.data import kitti_raw as raw
from egodepth.data.prepare import (
    prepare_images,
    prepare_kitti_odometry,
    prepare_kitti_raw,
    read_intrinsics,
    resize_intrinsics,
)
from egodepth.errors import InputError
from egodepth.geometry import scale_intrinsics
from egodepth.sizes import parse_size

SIZE = (12, 39)


def _lines(path):
    return [tuple(line.split()) for line in path.read_text().splitlines()]


def test_raw_sequences_frames_intrinsics_poses(raw_root, tmp_path):
    out = tmp_path / "out"
    s = prepare_kitti_raw(raw_root, out, size=SIZE, static_frames=None)
    names = sorted(r.name for r in s.prepared)
    assert names == [f"2011_09_26_drive_000{d}_sync_0{c}" for d in (1, 5) for c in (2, 3)]
    assert s.excluded == [{"name": "2011_09_26_drive_0002_sync", "reason": "test scene"}]
    assert not (out / "2011_09_26_drive_0002_sync_02").exists()
    seq = out / "2011_09_26_drive_0001_sync_02"
    frames = sorted(seq.glob("*.png"))
    assert [f.name for f in frames] == [f"{i:06d}.png" for i in range(8)]
    assert Image.open(frames[0]).size == (SIZE[1], SIZE[0]) and (seq / ".done").exists()
    # cam.txt = P_rect_02 scaled from the 78x24 source frames to 39x12.
    K = np.loadtxt(seq / "cam.txt")
    calib = raw.read_raw_calib(raw_root / "2011_09_26")
    np.testing.assert_allclose(K, resize_intrinsics(calib.K(2), (78, 24), (39, 12)), rtol=1e-7)
    assert K[0, 0] == pytest.approx(721.5377 / 2)
    np.testing.assert_allclose(np.loadtxt(out / "2011_09_26_drive_0001_sync_03" / "cam.txt"),
                               resize_intrinsics(calib.K(3), (78, 24), (39, 12)), rtol=1e-7)
    # Poses: the car drives 1 m a frame forward -> camera moves +1 m along z a frame.
    poses = odo.read_poses(seq / "poses.txt")
    assert poses.shape == (8, 4, 4)
    assert np.diff(poses[:, 2, 3]) == pytest.approx(np.ones(7), abs=0.02)
    # Targets: frames 2..N-3 (5-frame snippets), each in exactly one of train / val.
    targets = _lines(out / "train.txt") + _lines(out / "val.txt")
    assert sorted(targets) == sorted(
        (n, str(t)) for n, k in [(names[0], 8), (names[1], 8), (names[2], 7), (names[3], 7)]
        for t in range(2, k - 2)
    )
    assert s.train + s.val == len(targets) == 4 + 4 + 3 + 3
    summary = json.loads((out / "summary.json").read_text())
    assert summary["excluded"][0]["reason"] == "test scene"


def test_static_frames_and_custom_test_scenes(raw_root, tmp_path):
    static = tmp_path / "static.txt"
    static.write_text("2011_09_26 2011_09_26_drive_0001_sync 0000000003\n"
                      "2011_09_26 2011_09_26_drive_0001_sync 0000000004\n")
    scenes = tmp_path / "scenes.txt"
    scenes.write_text("2011_09_26_drive_0005\n")
    out = tmp_path / "out"
    s = prepare_kitti_raw(raw_root, out, size=SIZE, static_frames=static, test_scenes=scenes,
                          val_fraction=0.0)
    assert {e["name"] for e in s.excluded} == {"2011_09_26_drive_0005_sync"}
    train = _lines(out / "train.txt")
    for cam in ("02", "03"):
        ts = {int(t) for n, t in train if n == f"2011_09_26_drive_0001_sync_{cam}"}
        assert ts == {2, 5}  # 3 and 4 are static, for both cameras
    assert (out / "2011_09_26_drive_0002_sync_02" / ".done").exists()  # not a test scene now
    assert s.static_targets_excluded == 4
    # static frames stay on disk as neighbours
    assert (out / "2011_09_26_drive_0001_sync_02" / "000003.png").exists()


def test_val_split_is_seeded_and_can_hold_out_sequences(raw_root, tmp_path):
    a = prepare_kitti_raw(raw_root, tmp_path / "a", size=SIZE, val_fraction=0.5)
    b = prepare_kitti_raw(raw_root, tmp_path / "b", size=SIZE, val_fraction=0.5)
    assert (tmp_path / "a" / "val.txt").read_text() == (tmp_path / "b" / "val.txt").read_text()
    assert 0 < a.val < a.val + a.train and a.val == b.val
    c = prepare_kitti_raw(raw_root, tmp_path / "c", size=SIZE, val_fraction=0.0,
                          val_sequences=["2011_09_26_drive_0005_sync"])
    assert {n for n, _ in _lines(tmp_path / "c" / "val.txt")} == {
        "2011_09_26_drive_0005_sync_02", "2011_09_26_drive_0005_sync_03"
    }
    assert c.val == 6 and c.train == 8
    with pytest.raises(InputError, match="--val-sequences drive_9: no such sequence"):
        prepare_kitti_raw(raw_root, tmp_path / "d", size=SIZE, val_sequences=["drive_9"])
    with pytest.raises(InputError, match="is a test scene"):
        prepare_kitti_raw(raw_root, tmp_path / "d", size=SIZE,
                          val_sequences=["2011_09_26_drive_0002"])
    assert not (tmp_path / "d").exists()


def test_resume_keeps_finished_and_redoes_half_written(raw_root, tmp_path):
    out = tmp_path / "out"
    prepare_kitti_raw(raw_root, out, size=SIZE)
    done = out / "2011_09_26_drive_0001_sync_02"
    stamp = (done / "000000.png").stat().st_mtime_ns
    half = out / "2011_09_26_drive_0005_sync_03"
    (half / ".done").unlink()
    (half / "000004.png").write_bytes(b"half written")
    s = prepare_kitti_raw(raw_root, out, size=SIZE, jobs=2)
    status = {r.name: r.status for r in s.sequences}
    assert status[done.name] == "already prepared" and status[half.name] == "prepared"
    assert (done / "000000.png").stat().st_mtime_ns == stamp
    assert Image.open(half / "000004.png").size == (SIZE[1], SIZE[0])


def test_corrupt_frame_skips_that_sequence_only(raw_root, tmp_path):
    bad = raw_root / "2011_09_26" / "2011_09_26_drive_0001_sync" / "image_02" / "data"
    (bad / "0000000003.png").write_bytes(b"\x89PNG not really")
    s = prepare_kitti_raw(raw_root, tmp_path / "out", size=SIZE)
    (skipped,) = s.skipped
    assert skipped.name == "2011_09_26_drive_0001_sync_02"
    assert "0000000003.png" in skipped.reason and "not a readable image" in skipped.reason
    assert not (tmp_path / "out" / skipped.name / ".done").exists()
    assert len(s.prepared) == 3
    assert skipped.name not in (tmp_path / "out" / "train.txt").read_text()


def test_mismatched_sizes_and_missing_frame_are_skipped(raw_root, tmp_path):
    d1 = raw_root / "2011_09_26" / "2011_09_26_drive_0001_sync"
    write_image(d1 / "image_03" / "data" / "0000000005.png", np.zeros((20, 60, 3), np.uint8))
    (raw_root / "2011_09_26" / "2011_09_26_drive_0005_sync" / "image_02" / "data" /
     "0000000003.png").unlink()
    s = prepare_kitti_raw(raw_root, tmp_path / "out", size=SIZE)
    reasons = {r.name: r.reason for r in s.skipped}
    assert "60x20, expected 78x24" in reasons["2011_09_26_drive_0001_sync_03"]
    assert "frame 3 missing" in reasons["2011_09_26_drive_0005_sync_02"]
    assert len(s.prepared) == 2


def test_missing_oxts_warns_and_prepares_without_poses(raw_root, tmp_path):
    d1 = raw_root / "2011_09_26" / "2011_09_26_drive_0001_sync"
    (d1 / "oxts" / "data" / "0000000002.txt").unlink()
    s = prepare_kitti_raw(raw_root, tmp_path / "out", size=SIZE)
    r = {r.name: r for r in s.sequences}["2011_09_26_drive_0001_sync_02"]
    assert r.status == "prepared" and not r.poses
    assert any("0000000002.txt" in w for w in s.warnings)
    assert not (tmp_path / "out" / r.name / "poses.txt").exists()


def test_a_nan_in_oxts_leaves_the_poses_out_with_a_warning(raw_root, tmp_path):
    d1 = raw_root / "2011_09_26" / "2011_09_26_drive_0001_sync"
    record = d1 / "oxts" / "data" / "0000000004.txt"
    values = record.read_text().split()
    record.write_text(" ".join(["nan", *values[1:]]) + "\n")  # the latitude
    s = prepare_kitti_raw(raw_root, tmp_path / "out", size=SIZE)
    r = {r.name: r for r in s.sequences}["2011_09_26_drive_0001_sync_02"]
    assert r.status == "prepared" and not r.poses
    assert any("0000000004.txt: lat is nan" in w and "poses left out" in w for w in s.warnings)
    assert not (tmp_path / "out" / r.name / "poses.txt").exists()


def test_errors_before_anything_is_written(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no KITTI raw drives"):
        prepare_kitti_raw(tmp_path / "empty", tmp_path / "out", size=SIZE)
    root = tmp_path / "raw"
    make_drive(root, "2011_09_26", 1, frames=5)
    (root / "2011_09_26" / "calib_cam_to_cam.txt").unlink()
    with pytest.raises(InputError, match="calib_cam_to_cam.txt"):
        prepare_kitti_raw(root, tmp_path / "out", size=SIZE)
    assert not (tmp_path / "out").exists()
    with pytest.raises(InputError, match="--size"):
        parse_size("416by128")
    assert parse_size("416x128") == (416, 128)  # (width, height)


def test_cli_exit_codes(raw_root, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["prepare", "kitti-raw", "--root", str(raw_root), "--out", str(out),
                 "--size", "39x12", "--jobs", "2"]) == 0
    assert "4 sequences prepared" in capsys.readouterr().out
    (tmp_path / "empty").mkdir()
    assert main(["prepare", "kitti-raw", "--root", str(tmp_path / "empty"), "--out",
                 str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no KITTI raw drives" in err
    assert main(["prepare", "images", "--folder", str(tmp_path), "--out", str(tmp_path / "o3"),
                 "--intrinsics", "1,2,3"]) == 2
    with pytest.raises(SystemExit) as exc:
        main(["prepare", "kitti-raw", "--help"])
    assert exc.value.code == 0
    help_text = capsys.readouterr().out
    assert "exit status 2" in help_text and "skipped" in help_text


def test_synthetic_ground_truth_is_carried_and_resized_nearest(tmp_path):
    root = tmp_path / "raw"
    drive = make_drive(root, "2011_09_26", 1, frames=5)
    gt = drive / "egodepth_gt"
    (gt / "depth_02").mkdir(parents=True)
    (gt / "motion_02").mkdir()
    for i in range(5):
        d = np.full((24, 78), 5.0, np.float32)
        d[:, 39:] = 20.0 + i  # a depth edge: nearest keeps only 5 and 20+i, no blends
        d[0, 0] = 0.0
        np.save(gt / "depth_02" / f"{i:010d}.npy", d)
        m = np.zeros((24, 78), np.uint8)
        m[12:, :] = 255
        Image.fromarray(m).save(gt / "motion_02" / f"{i:010d}.png")
    poses = np.tile(np.eye(4), (5, 1, 1))
    poses[:, 0, 3] = np.arange(5) * 0.5  # sideways, unlike the oxts (forward)
    odo.write_poses(gt / "poses_02.txt", poses)
    out = tmp_path / "out"
    s = prepare_kitti_raw(root, out, size=SIZE, cameras=(2,))
    (r,) = s.prepared
    assert r.depth and r.motion and r.poses
    seq = out / r.name
    d = np.load(seq / "depth" / "000003.npy")
    assert d.shape == SIZE and d.dtype == np.float32
    assert set(np.unique(d)) <= {0.0, 5.0, 23.0}
    assert (d[:, :19] == 5.0).all() and (d[:, 20:] == 23.0).all()
    m = np.asarray(Image.open(seq / "motion" / "000003.png"))
    assert set(np.unique(m)) == {0, 255} and (m[6:] == 255).all() and (m[:6] == 0).all()
    np.testing.assert_allclose(odo.read_poses(seq / "poses.txt"), poses, atol=1e-9)


def test_odometry_poses_move_to_camera_2(tmp_path):
    root = tmp_path / "odo"
    make_odometry(root, "00", frames=6)
    make_odometry(root, "01", frames=6, seed=1)
    s = prepare_kitti_odometry(root, tmp_path / "out", sequences="00-02", size=SIZE)
    assert sorted(r.name for r in s.prepared) == ["00_2", "01_2"]
    assert any("02" in w and "not found" in w for w in s.warnings)
    p2 = odo.read_odometry_calib(root / "sequences" / "00" / "calib.txt")["P2"]
    poses = odo.read_poses(tmp_path / "out" / "00_2" / "poses.txt")
    # camera 0 at (0, 0, i); camera 2 sits K^-1 P2[:,3] away: x = -0.0598 m (left of camera 0)
    assert poses[:, 0, 3] == pytest.approx(np.full(6, -np.linalg.solve(p2[:, :3], p2[:, 3])[0]))
    assert poses[:, 0, 3] == pytest.approx(np.full(6, -0.0598), abs=1e-3)
    assert poses[:, 2, 3] == pytest.approx(np.arange(6) - 0.0027, abs=1e-3)
    np.testing.assert_allclose(np.loadtxt(tmp_path / "out" / "00_2" / "cam.txt"),
                               resize_intrinsics(p2[:, :3], (78, 24), (39, 12)))
    with pytest.raises(InputError, match="none of the sequences"):
        prepare_kitti_odometry(root, tmp_path / "o2", sequences="05", size=SIZE)


def test_images_folder_with_intrinsics_and_calib(tmp_path):
    folder = tmp_path / "video"
    for i in range(6):
        write_image(folder / f"frame_{i:03d}.jpg", np.full((30, 40, 3), i * 40, np.uint8))
    K = read_intrinsics("100,110,19.5,14.5")
    s = prepare_images(folder, tmp_path / "out", intrinsics=K, size=(15, 20))
    assert [r.name for r in s.prepared] == ["video"] and s.prepared[0].frames == 6
    np.testing.assert_allclose(np.loadtxt(tmp_path / "out" / "video" / "cam.txt"),
                               [[50, 0, 9.5], [0, 55, 7], [0, 0, 1]])
    (tmp_path / "K.txt").write_text("100 0 19.5\n0 110 14.5\n0 0 1\n")
    np.testing.assert_allclose(read_intrinsics(calib=tmp_path / "K.txt"), K)
    np.testing.assert_allclose(read_intrinsics(calib=SAMPLE_DATE / "calib_cam_to_cam.txt"),
                               raw.read_raw_calib(SAMPLE_DATE).K(2))
    for bad in ("1,2,3", "a,b,c,d", "0,1,1,1", "nan,1,1,1", "1,1,inf,1"):
        with pytest.raises(InputError, match="--intrinsics"):
            read_intrinsics(bad)
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no images"):
        prepare_images(tmp_path / "empty", tmp_path / "o", intrinsics=K)
    with pytest.raises(InputError, match="not found"):
        prepare_images(tmp_path / "nothing", tmp_path / "o", intrinsics=K)


def test_resize_intrinsics_matches_geometry():
    K = np.array([[721.5, 0, 609.6], [0, 721.5, 172.9], [0, 0, 1]])
    ref = scale_intrinsics(torch.from_numpy(K), 416 / 1242, 128 / 375).numpy()
    np.testing.assert_allclose(resize_intrinsics(K, (1242, 375), (416, 128)), ref)
    # pixel-centre convention: the image centre stays the centre
    Kc = np.array([[100.0, 0, 620.5], [0, 100, 187.0], [0, 0, 1]])
    out = resize_intrinsics(Kc, (1242, 375), (416, 128))
    assert out[0, 2] == pytest.approx((416 - 1) / 2) and out[1, 2] == pytest.approx(63.5)


def test_never_writes_into_a_file(tmp_path, raw_root):
    (tmp_path / "afile").write_text("keep me")
    with pytest.raises(InputError, match="not a folder"):
        prepare_kitti_raw(raw_root, tmp_path / "afile", size=SIZE)
    assert (tmp_path / "afile").read_text() == "keep me"
    assert os.path.isfile(tmp_path / "afile")


def test_cli_odometry_and_images(tmp_path, capsys):
    make_odometry(tmp_path / "odo", "00", frames=6)
    assert main(["prepare", "kitti-odometry", "--root", str(tmp_path / "odo"), "--out",
                 str(tmp_path / "o1"), "--sequences", "00", "--size", "39x12"]) == 0
    assert (tmp_path / "o1" / "00_2" / ".done").exists()
    for i in range(5):
        write_image(tmp_path / "vid" / f"{i}.png", np.zeros((10, 20, 3), np.uint8))
    (tmp_path / "K.txt").write_text("10 0 9.5 0 10 4.5 0 0 1\n")
    assert main(["prepare", "images", "--folder", str(tmp_path / "vid"), "--out",
                 str(tmp_path / "o2"), "--calib", str(tmp_path / "K.txt"), "--size", "10x5"]) == 0
    np.testing.assert_allclose(np.loadtxt(tmp_path / "o2" / "vid" / "cam.txt"),
                               [[5, 0, 4.5], [0, 5, 2], [0, 0, 1]])
    make_drive(tmp_path / "raw", "2011_09_26", 1, frames=5)
    capsys.readouterr()
    assert main(["prepare", "kitti-raw", "--root", str(tmp_path / "raw"), "--out",
                 str(tmp_path / "o3"), "--static-frames", str(tmp_path / "nope.txt")]) == 2
    assert main(["prepare", "kitti-raw", "--root", str(tmp_path / "raw"), "--out",
                 str(tmp_path / "o3"), "--size", "12"]) == 2
    errs = capsys.readouterr().err.splitlines()
    assert len(errs) == 2 and "nope.txt: split list not found" in errs[0]
    assert "--size" in errs[1] and not (tmp_path / "o3").exists()


def test_other_size_into_a_prepared_folder_is_refused(raw_root, tmp_path):
    out = tmp_path / "out"
    prepare_kitti_raw(raw_root, out, size=SIZE)
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    with pytest.raises(InputError, match=r"already prepared at 39x12 .* asked for 40x12"):
        prepare_kitti_raw(raw_root, out, size=(12, 40))
    (out / "summary.json").unlink()  # an interrupted run: only the sequences' .done say it
    del before[out / "summary.json"]
    with pytest.raises(InputError, match=r"39x12 \(2011_09_26_drive_000\d_sync_0\d/.done\)"):
        prepare_kitti_raw(raw_root, out, size=(12, 40))
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == before
    assert prepare_kitti_raw(raw_root, out, size=SIZE).train > 0  # the same size resumes


def test_size_order_follows_the_source_orientation(tmp_path):
    for i in range(5):  # a phone held upright: portrait frames, portrait size is fine
        write_image(tmp_path / "up" / f"{i}.png", np.zeros((40, 20, 3), np.uint8))
    K = read_intrinsics("20,20,9.5,19.5")
    assert prepare_images(tmp_path / "up", tmp_path / "o", intrinsics=K, size=(20, 10),
                          val_fraction=0.0).train == 1
    with pytest.raises(InputError, match="expected WIDTHxHEIGHT; that is landscape"):
        prepare_images(tmp_path / "up", tmp_path / "o2", intrinsics=K, size=(10, 20))
    assert not (tmp_path / "o2").exists()


def test_a_16_bit_frame_is_read_by_its_bit_depth_not_clipped_white(raw_root, tmp_path):
    """Pillow's convert("RGB") clips 16-bit greyscale at 255: such a frame came out white."""
    from egodepth.data.images import rgb8

    frame = raw_root / "2011_09_26" / "2011_09_26_drive_0001_sync" / "image_02" / "data" / (
        "0000000003.png")
    w, h = Image.open(frame).size
    grey = np.full((h, w), 30000, dtype=np.uint16)  # 30000 / 65535 of white: 117 of 255
    Image.fromarray(grey).save(frame)
    assert Image.open(frame).mode.startswith("I")
    prepare_kitti_raw(raw_root, tmp_path / "out", size=SIZE)
    out = np.asarray(Image.open(tmp_path / "out" / "2011_09_26_drive_0001_sync_02" /
                                "000003.png"))
    assert out.shape[-1] == 3 and np.all(out == 117)
    with pytest.raises(InputError, match=r"^x.tif: a floating-point image"):
        rgb8(Image.fromarray(np.zeros((2, 2), np.float32)), "x.tif")
    assert rgb8(Image.new("L", (2, 2), 9), "x").getpixel((0, 0)) == (9, 9, 9)


def test_a_camera_without_png_frames_is_named_in_a_warning(raw_root, tmp_path):
    """image_02 holding .jpg frames: the camera was left out without a word."""
    frames = raw_root / "2011_09_26" / "2011_09_26_drive_0001_sync" / "image_02" / "data"
    for p in frames.glob("*.png"):
        p.rename(p.with_suffix(".jpg"))
    s = prepare_kitti_raw(raw_root, tmp_path / "out", size=SIZE)
    names = [r.name for r in s.prepared]
    assert "2011_09_26_drive_0001_sync_02" not in names
    assert "2011_09_26_drive_0001_sync_03" in names
    (warning,) = [w for w in s.warnings if str(frames) in w]
    assert "holds .jpg files but no .png frames" in warning and "camera 2" in warning
