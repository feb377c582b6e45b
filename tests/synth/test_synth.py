"""The synthetic world: formats as real KITTI, exact geometry, photometric consistency."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from egodepth.cli import build_parser, main
from egodepth.data.kitti_raw import read_calib_file
from egodepth.errors import InputError
from egodepth.geometry import inverse_warp
from egodepth.synth import render as R
from egodepth.synth import synthesize
from egodepth.synth import trajectory as tr
from egodepth.synth import world as W
from egodepth.synth.calib import kitti_rig, resize_matrix
from egodepth.synth.generate import static_frame_ids

SAMPLES = Path(__file__).resolve().parents[3] / "shared" / "kitti_format_samples" / "2011_09_26"
POSES_09 = Path(__file__).resolve().parents[3] / "shared" / "kitti_odometry_poses" / "09.txt"
SIZE = (208, 64)
FRAMES = 8
DRIVE = "2011_09_26_drive_0001_sync"


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "w"
    return synthesize(out, layout="both", drives=2, frames=FRAMES, size=SIZE, seed=3,
                      velo_azimuth_step=0.4)


def _drive(s):
    return s.raw_root / "2011_09_26" / DRIVE


def _poses(path):
    rows = np.loadtxt(path, ndmin=2)
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3] = rows.reshape(-1, 3, 4)
    return T


def _rt(R_, T_):
    M = np.eye(4)
    M[:3, :3] = np.asarray(R_).reshape(3, 3)
    M[:3, 3] = T_
    return M


def test_calib_parses_like_the_real_samples_and_round_trips(world):
    date = world.raw_root / "2011_09_26"
    for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"):
        ours = read_calib_file(date / name)
        if SAMPLES.is_dir():
            real = read_calib_file(SAMPLES / name)
            assert list(ours) == list(real), name
            for key in ("R_rect_00", "R", "T", "D_02", "T_03"):
                if key in real:
                    np.testing.assert_array_equal(ours[key], real[key])
            if name == "calib_cam_to_cam.txt":
                S = resize_matrix(SIZE)
                for i in range(4):
                    P_real = S @ real[f"P_rect_0{i}"].reshape(3, 4)
                    np.testing.assert_allclose(ours[f"P_rect_0{i}"].reshape(3, 4), P_real,
                                               rtol=1e-6, atol=1e-6)
                np.testing.assert_array_equal(ours["S_rect_02"], SIZE)
    cam = read_calib_file(date / "calib_cam_to_cam.txt")
    rig = kitti_rig(SIZE)
    np.testing.assert_allclose(cam["P_rect_02"].reshape(3, 4), rig.P_rect[2], rtol=1e-6)
    # the style of the real file: `KEY: %e %e ...`, six decimals
    line = next(x for x in (date / "calib_cam_to_cam.txt").read_text().splitlines()
                if x.startswith("P_rect_02"))
    assert re.fullmatch(r"P_rect_02:( -?\d\.\d{6}e[+-]\d\d){12}", line)


def test_odometry_calib_and_poses(world):
    seq = world.odometry_root / "sequences" / "00"
    calib = read_calib_file(seq / "calib.txt")
    assert set(calib) == {"P0", "P1", "P2", "P3", "Tr"}
    rig = kitti_rig(SIZE)
    P2 = calib["P2"].reshape(3, 4)
    # camera 2 sits ~6 cm right of camera 0, P2[0,3] = fx * tx as in real KITTI
    tx = np.linalg.solve(P2[:, :3], P2[:, 3])[0]
    assert tx == pytest.approx(0.0599, abs=1e-3)
    np.testing.assert_allclose(P2, rig.P_rect[2], rtol=1e-9)
    poses = _poses(world.odometry_root / "poses" / "00.txt")
    assert len(poses) == FRAMES
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
    # cam-0 and cam-2 trajectories differ only by the fixed rig offset
    p2 = _poses(seq / "egodepth_gt" / "poses_2.txt")
    T20 = rig.T_cam_from_cam0rect(2)
    np.testing.assert_allclose(p2, T20 @ poses @ np.linalg.inv(T20), atol=2e-5)
    assert len((seq / "times.txt").read_text().splitlines()) == FRAMES


def test_text_formats_match_kitti(world):
    d = _drive(world)
    stamps = (d / "image_02" / "timestamps.txt").read_text().splitlines()
    assert len(stamps) == FRAMES
    assert all(re.fullmatch(r"2011-09-26 \d\d:\d\d:\d\d\.\d{9}", s) for s in stamps)
    assert stamps[0] == "2011-09-26 13:02:25.964389801"
    oxts = (d / "oxts" / "data" / "0000000003.txt").read_text()
    assert oxts.endswith("\n") and len(oxts.split()) == 30
    assert oxts.split()[-5:] == ["4", "11", "6", "6", "6"]
    if SAMPLES.is_dir():
        real = (SAMPLES / DRIVE / "oxts" / "dataformat.txt").read_text()
        assert (d / "oxts" / "dataformat.txt").read_text() == real
    files = (world.raw_root / "test_files_eigen.txt").read_text().splitlines()
    assert len(files) == FRAMES
    for line in files:
        assert re.fullmatch(r"2011_09_26/2011_09_26_drive_\d{4}_sync/image_02/data/\d{10}\.png",
                            line)
        assert (world.raw_root / line).is_file()
    scenes = (world.raw_root / "test_scenes_eigen.txt").read_text().splitlines()
    assert scenes == ["2011_09_26_drive_0002"] == world.test_drives


def _pykitti_pose(packet, scale):
    """pykitti.utils.pose_from_oxts_packet, written out independently of our code."""
    lat, lon, alt, roll, pitch, yaw = packet[:6]
    er = 6378137.0
    t = np.array([scale * lon * np.pi * er / 180.0,
                  scale * er * np.log(np.tan((90.0 + lat) * np.pi / 360.0)), alt])

    def rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    return _rt(rz(yaw) @ ry(pitch) @ rx(roll), t)


def test_oxts_with_devkit_conversion_recovers_camera_poses(world):
    d = _drive(world)
    packets = [np.array([float(x) for x in (d / "oxts" / "data" / f"{i:010d}.txt")
                         .read_text().split()]) for i in range(FRAMES)]
    scale = np.cos(packets[0][0] * np.pi / 180.0)
    T_w_imu = np.stack([_pykitti_pose(p, scale) for p in packets])
    date = world.raw_root / "2011_09_26"
    cam = read_calib_file(date / "calib_cam_to_cam.txt")
    v2c = read_calib_file(date / "calib_velo_to_cam.txt")
    i2v = read_calib_file(date / "calib_imu_to_velo.txt")
    P2 = cam["P_rect_02"].reshape(3, 4)
    T2 = np.eye(4)
    T2[:3, 3] = np.linalg.solve(P2[:, :3], P2[:, 3])
    R0 = np.eye(4)
    R0[:3, :3] = cam["R_rect_00"].reshape(3, 3)
    T_cam2_imu = T2 @ R0 @ _rt(v2c["R"], v2c["T"]) @ _rt(i2v["R"], i2v["T"])
    T_w_cam2 = T_w_imu @ np.linalg.inv(T_cam2_imu)
    rel = np.linalg.inv(T_w_cam2[0]) @ T_w_cam2
    gt = _poses(d / "egodepth_gt" / "poses_02.txt")
    np.testing.assert_allclose(rel[:, :3, :3], gt[:, :3, :3], atol=1e-5)
    np.testing.assert_allclose(rel[:, :3, 3], gt[:, :3, 3], atol=1e-4)
    assert np.linalg.norm(gt[-1, :3, 3]) > 0.0  # it moved (or a stop: still consistent)


def test_velodyne_projects_onto_matching_dense_depth(world):
    d = _drive(world)
    date = world.raw_root / "2011_09_26"
    cam = read_calib_file(date / "calib_cam_to_cam.txt")
    v2c = read_calib_file(date / "calib_velo_to_cam.txt")
    P = cam["P_rect_02"].reshape(3, 4)
    R0 = np.eye(4)
    R0[:3, :3] = cam["R_rect_00"].reshape(3, 3)
    M = P @ R0 @ _rt(v2c["R"], v2c["T"])
    checked = 0
    for f in (0, FRAMES - 1):
        pts = np.fromfile(d / "velodyne_points" / "data" / f"{f:010d}.bin", dtype=np.float32)
        pts = pts.reshape(-1, 4)
        assert np.linalg.norm(pts[:, :3], axis=1).max() <= 120.0 + 1e-3
        # nothing below the road (velodyne 1.73 m up; the car pitches by < 1.5 degrees)
        r = np.linalg.norm(pts[:, :2], axis=1)
        assert (pts[:, 2] > -1.73 - 0.03 * r - 0.05).all()
        xyz1 = np.concatenate([pts[:, :3], np.ones((len(pts), 1))], 1).astype(np.float64)
        p = xyz1 @ M.T
        z = p[:, 2]
        front = z > 1.0
        u, v = p[front, 0] / z[front], p[front, 1] / z[front]
        # inverse depth is linear in (u, v) on a plane: interpolate it bilinearly
        u0, v0 = np.floor(u).astype(int), np.floor(v).astype(int)
        inside = (u0 >= 0) & (u0 < SIZE[0] - 1) & (v0 >= 0) & (v0 < SIZE[1] - 1)
        depth = np.load(d / "egodepth_gt" / "depth_02" / f"{f:010d}.npy")
        assert depth.shape == (SIZE[1], SIZE[0]) and depth.dtype == np.float32
        u0, v0, au, av = u0[inside], v0[inside], (u - u0)[inside], (v - v0)[inside]
        quad = np.stack([depth[v0, u0], depth[v0, u0 + 1], depth[v0 + 1, u0],
                         depth[v0 + 1, u0 + 1]], -1).astype(np.float64)
        wts = np.stack([(1 - au) * (1 - av), au * (1 - av), (1 - au) * av, au * av], -1)
        has = (quad > 0).all(-1)
        inv = (wts * np.where(quad > 0, 1.0 / np.maximum(quad, 1e-9), 0)).sum(-1)
        dz = 1.0 / inv[has]
        zz = z[front][inside][has]
        rel = np.abs(dz - zz) / zz
        assert len(zz) > 200
        assert np.median(rel) < 1e-4
        # away from depth edges (the 2x2 neighbourhood on one surface, within 40 m where a
        # pixel of this tiny image does not straddle several objects) all agree within 1 %
        smooth = ((quad[has].max(-1) / quad[has].min(-1)) < 1.15) & (zz < 40)
        assert smooth.mean() > 0.5
        # (the rest straddle small steps: curbs, box corners, which 1.15 does not catch)
        assert np.mean(rel[smooth] < 0.01) > 0.95, np.mean(rel[smooth] < 0.01)
        assert np.mean(rel < 0.01) > 0.8
        checked += 1
    assert checked == 2


def _img(path):
    return torch.from_numpy(np.asarray(Image.open(path), dtype=np.float32) / 255.0)


def test_exact_warp_reproduces_static_pixels_not_moving_ones(world):
    d = _drive(world)
    gt = d / "egodepth_gt"
    poses = _poses(gt / "poses_02.txt")
    K = read_calib_file(world.raw_root / "2011_09_26" / "calib_cam_to_cam.txt")["P_rect_02"]
    K = torch.from_numpy(K.reshape(3, 4)[:, :3].copy()).float()[None]
    static_err, moving_err, n_moving = [], [], 0
    for t in range(FRAMES - 1):
        tgt = _img(d / "image_02" / "data" / f"{t:010d}.png").permute(2, 0, 1)[None]
        src = _img(d / "image_02" / "data" / f"{t + 1:010d}.png").permute(2, 0, 1)[None]
        depth = torch.from_numpy(np.load(gt / "depth_02" / f"{t:010d}.npy"))
        motion = np.asarray(Image.open(gt / "motion_02" / f"{t:010d}.png"))
        assert set(np.unique(motion)) <= {0, 255}
        T = torch.from_numpy(np.linalg.inv(poses[t + 1]) @ poses[t]).float()[None]
        warped, valid = inverse_warp(src, depth[None, None], T, K)
        err = (warped - tgt).abs().mean(1)[0]
        # the next frame's moving pixels, warped back, also break the static assumption
        ok = (valid[0, 0] > 0) & (depth > 0)
        mov = torch.from_numpy(motion > 0)
        static_err.append(err[ok & ~mov].numpy())
        moving_err.append(err[ok & mov].numpy())
        n_moving += int((ok & mov).sum())
    static_err = np.concatenate(static_err)
    moving_err = np.concatenate(moving_err)
    # static pixels: exact up to bilinear resampling of aliased edges (windows, markings)
    assert np.median(static_err) < 0.01, np.median(static_err)
    assert np.mean(static_err) < 0.04, np.mean(static_err)
    assert n_moving > 30, "the test world needs traffic in view"
    # moving pixels: the static-world warp lands elsewhere on the (textured) car or behind it
    assert np.median(moving_err) > 4 * np.median(static_err)
    assert np.mean(moving_err > 0.02) > 2 * np.mean(static_err > 0.02)


def test_road_depth_is_exact_for_a_level_camera():
    """Empty straight street: a level camera h metres up sees the road at
    depth = h * fy / (v - cy) on every row below the horizon."""
    n = 3
    T = tr.make_poses(np.arange(n) * 1.0, np.zeros(n), np.full(n, tr.IMU_HEIGHT),
                      np.zeros(n), np.zeros(n), np.zeros(n))
    road = W._build_road(T)
    empty = W.Primitives(np.zeros((0, 8)), np.zeros(0, int), np.zeros((0, 3)), np.zeros(0, bool),
                         np.zeros((0, 6)), np.zeros(0, int), np.zeros((0, 3)),
                         np.zeros((0, 5)), np.zeros(0, int), np.zeros((0, 3)))
    world = W.World(road=road, static=empty, vehicles=[],
                    lighting=W.random_lighting(np.random.default_rng(0)), texture_seed=1)
    K = np.array([[100.0, 0, 31.5], [0, 100.0, 15.5], [0, 0, 1]])
    T_wc = np.eye(4)
    T_wc[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]])  # x fwd: cam z -> world x
    T_wc[:3, 3] = [0.0, 0.0, 1.5]
    out = R.render_camera(world, 0, T_wc, K, (64, 32))
    v = np.arange(32)
    below = v > 15.5 + 0.5
    expect = 1.5 * 100.0 / (v[below] - 15.5)
    np.testing.assert_allclose(out.depth[below], np.repeat(expect[:, None], 64, 1), rtol=1e-5)
    assert (out.depth[v < 15.5] == 0).all()  # sky: 0 = no depth
    assert not out.motion.any()


def test_box_depth_is_exact():
    """One box whose face is 10 m ahead: its pixels have depth exactly 10."""
    n = 3
    T = tr.make_poses(np.arange(n) * 1.0, np.zeros(n), np.full(n, tr.IMU_HEIGHT),
                      np.zeros(n), np.zeros(n), np.zeros(n))
    prims = W.Primitives(np.array([[12.0, 0.0, 1.5, 0.0, 2.0, 1.0, 1.0, 0.0]]),
                         np.array([W.M_CAR]), np.array([[0.5, 0.5, 0.5]]), np.array([True]),
                         np.zeros((0, 6)), np.zeros(0, int), np.zeros((0, 3)),
                         np.zeros((0, 5)), np.zeros(0, int), np.zeros((0, 3)))
    world = W.World(road=W._build_road(T), static=prims, vehicles=[],
                    lighting=W.random_lighting(np.random.default_rng(0)), texture_seed=1)
    K = np.array([[100.0, 0, 31.5], [0, 100.0, 15.5], [0, 0, 1]])
    T_wc = np.eye(4)
    T_wc[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]])
    T_wc[:3, 3] = [0.0, 0.0, 1.5]
    out = R.render_camera(world, 0, T_wc, K, (64, 32))
    # the face spans y in [-1, 1] and z in [0.5, 2.5] at x = 10: +-10 px around the centre
    np.testing.assert_allclose(out.depth[10:21, 24:40], 10.0, rtol=1e-6)
    assert out.motion[10:21, 24:40].all() and not out.motion[:, :20].any()


def test_oxts_encoding_round_trips():
    T = tr.procedural_trajectory(30, np.random.default_rng(5))
    back = tr.oxts_to_poses(tr.poses_to_oxts(T))
    rel = np.linalg.inv(T[0]) @ T
    rel_b = np.linalg.inv(back[0]) @ back
    np.testing.assert_allclose(rel_b, rel, atol=1e-6)


@pytest.mark.skipif(not POSES_09.is_file(), reason="shared KITTI poses not present")
def test_trajectory_follows_a_kitti_poses_file():
    rig = kitti_rig(SIZE)
    cam0 = tr.read_kitti_poses(POSES_09)
    T = tr.trajectory_from_kitti_poses(cam0, rig.T_cam_from_imu(0), 100, 20)
    # same distance travelled as the file's camera (flat world: compare in the ground plane)
    step_file = np.linalg.norm(np.diff(cam0[100:120, [0, 2], 3], axis=0), axis=1)
    step_ours = np.linalg.norm(np.diff(T[:, :2, 3], axis=0), axis=1)
    np.testing.assert_allclose(step_ours, step_file, rtol=0.02, atol=0.02)
    np.testing.assert_allclose(T[:, 2, 3], tr.IMU_HEIGHT)


def test_same_seed_same_bytes_and_refuses_non_empty(tmp_path):
    kw = dict(layout="both", drives=1, frames=3, size=(48, 16), seed=7, velo_azimuth_step=2.0)
    a, b = tmp_path / "a", tmp_path / "b"
    synthesize(a, **kw)
    synthesize(b, **kw)
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert files_a == files_b and len(files_a) > 20
    assert not [p for p in files_a if p.name.endswith(".tmp")]
    for rel in files_a:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    with pytest.raises(InputError, match="not empty"):
        synthesize(a, **kw)
    synthesize(a, **{**kw, "seed": 8}, force=True)
    assert (a / "raw").is_dir()
    c = tmp_path / "c"
    synthesize(c, **{**kw, "seed": 8})
    assert ((a / "odometry/sequences/00/image_2/000001.png").read_bytes()
            == (c / "odometry/sequences/00/image_2/000001.png").read_bytes())
    assert ((a / "odometry/sequences/00/image_2/000001.png").read_bytes()
            != (b / "odometry/sequences/00/image_2/000001.png").read_bytes())


def test_cli_refuses_non_empty_folder(tmp_path, capsys):
    (tmp_path / "x.txt").write_text("keep me")
    rc = main(["synth", "--out", str(tmp_path), "--frames", "2", "--drives", "1"])
    assert rc == 2
    assert "not empty" in capsys.readouterr().err
    assert (tmp_path / "x.txt").read_text() == "keep me"
    assert main(["synth", "--out", str(tmp_path / "n"), "--size", "4x4"]) == 2
    assert main(["synth", "--out", str(tmp_path / "t"), "--threads", "0"]) == 2
    assert "--threads" in capsys.readouterr().err


def test_cli_writes_a_world_with_preview(tmp_path):
    out = tmp_path / "o"
    rc = main(["synth", "--out", str(out), "--layout", "odometry", "--drives", "1",
               "--frames", "3", "--size", "48x16", "--preview"])
    assert rc == 0
    seq = out / "sequences" / "00"
    assert len(list((seq / "image_3").glob("*.png"))) == 3
    assert (out / "synth_preview.png").is_file()
    img = np.asarray(Image.open(seq / "image_2" / "000000.png"))
    assert img.shape == (16, 48, 3) and img.dtype == np.uint8


def _constant_velocity_snippet_ate(G):
    """Snippet ATE (SfMLearner protocol) of 'straight ahead along the camera's z at
    constant speed, best scale per snippet' on poses G [N,4,4] T_world_from_cam."""
    from egodepth.evaluation import pose as P

    snip = np.repeat(np.eye(4)[None], 5, 0)
    snip[:, 2, 3] = np.arange(5)
    return P.evaluate_snippets(G, {s: snip for s in P.snippet_starts(len(G))}).ate_mean


def _clearance(world, xy):
    """Distance [N] from ground points xy [N,2] to the footprints of static boxes and
    cylinders (0 = inside one)."""
    b = world.static.boxes
    c, s = np.cos(b[:, 3]), np.sin(b[:, 3])
    q = xy[:, None, :] - b[None, :, :2]
    lx, ly = c * q[..., 0] + s * q[..., 1], -s * q[..., 0] + c * q[..., 1]
    d_box = np.hypot(np.maximum(np.abs(lx) - b[:, 4], 0), np.maximum(np.abs(ly) - b[:, 5], 0))
    cy = world.static.cyls
    d_cyl = np.linalg.norm(xy[:, None] - cy[None, :, :2], axis=-1) - cy[None, :, 2]
    return np.minimum(d_box.min(1), d_cyl.min(1))


@pytest.mark.skipif(not POSES_09.is_file(), reason="shared KITTI poses not present")
def test_constant_velocity_baseline_on_kitti_09():
    assert _constant_velocity_snippet_ate(tr.read_kitti_poses(POSES_09)) == pytest.approx(
        0.042, abs=0.001)


def test_procedural_drives_are_as_hard_as_kitti_and_stay_on_the_road():
    """A straight-ahead constant-velocity predictor scores 0.042 m (09) and 0.030 m (10)
    on real KITTI; on drives too smooth to need a pose network it scores ~0.013."""
    rig = kitti_rig(SIZE)
    ates = []
    for seed in range(4):
        rng = np.random.default_rng([seed, 0])
        T = tr.procedural_trajectory(200, rng)
        G = T @ np.linalg.inv(rig.T_cam_from_imu(2))
        ates.append(_constant_velocity_snippet_ate(G))
        v = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1) / tr.DT
        assert v.max() <= 15.0 + 1e-6
        roll, pitch, _ = tr.rpy_from_rot(T[:, :3, :3])
        assert np.abs(roll).max() < np.deg2rad(1.5) and np.abs(pitch).max() < np.deg2rad(1.5)
        # the ego car (1.8 m wide) never touches a facade, sidewalk, parked car or pole
        world = W.build_world(T, rng)
        assert _clearance(world, T[:, :2, 3]).min() > 1.2
    assert 0.022 < np.mean(ates) < 0.06, ates


def test_value_noise_matches_the_64_bit_lattice_hash():
    """The int32 / masked-hash evaluation gives exactly the definition's values:
    table[(i*73856093 ^ j*19349663 ^ k*83492791) mod 2^16], trilinearly smoothed."""
    rng = np.random.default_rng(5)
    p = torch.from_numpy(np.concatenate([rng.uniform(-3000, 3000, (500, 3)),
                                         rng.uniform(-2, 2, (500, 3))]).astype(np.float32))
    table = R._hash_table(11)
    f0 = torch.floor(p)
    f = p - f0
    w = f * f * (3 - 2 * f)
    i = f0.to(torch.int64)
    ref = torch.zeros(len(p))
    for cx in (0, 1):
        for cy in (0, 1):
            for cz in (0, 1):
                h = (((i[:, 0] + cx) * 73856093) ^ ((i[:, 1] + cy) * 19349663)
                     ^ ((i[:, 2] + cz) * 83492791)) & 0xFFFF
                wt = ((w[:, 0] if cx else 1 - w[:, 0]) * (w[:, 1] if cy else 1 - w[:, 1])
                      * (w[:, 2] if cz else 1 - w[:, 2]))
                ref += wt * table[h]
    assert torch.equal(R.value_noise(p, table), ref)
    # a lattice point takes its table value
    q = torch.tensor([[3.0, -7.0, 12.0]])
    h = (3 * 73856093 ^ -7 * 19349663 ^ 12 * 83492791) & 0xFFFF
    assert R.value_noise(q, table).item() == table[h].item()


def test_fbm_skips_only_octaves_that_are_faded_out():
    """fbm evaluates an octave only where its fade is > 0; the result must equal evaluating
    every octave everywhere, bit for bit."""
    torch.manual_seed(0)
    p = torch.rand(500, 3) * 40
    footprint = torch.rand(500) * 0.5  # spans all-on, partly-faded and fully-faded rows
    table = R._hash_table(3)
    freqs = (0.7, 2.3, 7.0)
    ref = torch.zeros(500)
    for k, fr in enumerate(freqs):
        fade = (1.6 - 2.0 * footprint * fr).clamp(0, 1)
        ref += 0.5**k * (0.5 + fade * (R.value_noise(p * fr + 17.3 * k, table) - 0.5))
    ref /= sum(0.5**k for k in range(3))
    assert torch.equal(R.fbm(p, footprint, table, freqs), ref)


def test_culled_cast_equals_brute_force():
    """Screen-box + frustum culling and tile grouping never drop a primitive a ray hits:
    the tiled caster gives the same nearest hit as testing every box on every ray."""
    rng = np.random.default_rng(0)
    T = tr.procedural_trajectory(6, rng)
    wd = W.build_world(T, rng)
    rig = kitti_rig(SIZE)
    T_wc = (T @ np.linalg.inv(rig.T_cam_from_imu(2)))[3]
    prims = wd.primitives(3)
    w_, h_ = SIZE
    idx, _, _ = R._tile_pixels(w_, h_, 16)
    K = rig.K
    xn = ((idx % w_) - K[0, 2]) / K[0, 0]
    yn = ((idx // w_) - K[1, 2]) / K[1, 1]
    tile_uv = np.stack([xn.min(1), xn.max(1), yn.min(1), yn.max(1)], -1)
    Rwc = T_wc[:3, :3]
    dirs = torch.from_numpy((np.stack([xn, yn, np.ones_like(xn)], -1) @ Rwc.T)
                            .astype(np.float32))
    origin = T_wc[:3, 3]
    hits = R.cast(prims, origin, dirs, tile_uv, Rwc.T)
    box_p = R._params(prims, origin)[0]
    t_all = R._hit_boxes(dirs.reshape(1, -1, 1, 3), box_p[None, None])[0]  # [N,M]
    t_box, i_box = t_all.min(-1)
    is_box = hits.kind == R.KIND_BOX
    assert is_box.sum() > 0.2 * len(is_box)
    assert torch.equal(hits.index[is_box], i_box[is_box])
    assert torch.equal(hits.t[is_box], t_box[is_box])
    # where no box was reported, no box is nearer than the reported hit
    assert (t_box[~is_box] >= hits.t[~is_box]).all()


CALIB_KEYS = {
    "calib_cam_to_cam.txt": {"calib_time", "corner_dist"} | {
        f"{k}_0{i}" for i in range(4)
        for k in ("S", "K", "D", "R", "T", "S_rect", "R_rect", "P_rect")},
    "calib_velo_to_cam.txt": {"calib_time", "R", "T", "delta_f", "delta_c"},
    "calib_imu_to_velo.txt": {"calib_time", "R", "T"},
}


def _sfmlearner_cameras(drive: Path) -> list[str]:
    """The cameras SfmLearner-Pytorch's data/kitti_raw_loader.py collect_scenes keeps for a
    drive: it walks oxts/data and, for 02 then 03, gives up on the whole drive when that
    camera's first frame image_0X/data/0000000000.png is missing."""
    kept = []
    for cam in ("02", "03"):
        if not sorted((drive / "oxts" / "data").glob("*.txt")):
            return []
        if not (drive / f"image_{cam}" / "data" / "0000000000.png").is_file():
            return []
        kept.append(cam)
    return kept


def test_raw_layout_is_what_kitti_raw_loaders_open(world):
    """The KITTI raw devkit layout, as SfmLearner-Pytorch (kitti_raw_loader.py), monodepth2
    (KITTIRAWDataset: image_0{2,3}/data/%010d.png, velodyne_points/data/%010d.bin, the date's
    calib_cam_to_cam / calib_velo_to_cam) and pykitti.raw (per-sensor globs, oxts/timestamps)
    open it. The grey cameras image_00 / image_01 are not rendered: none of them reads them."""
    date = world.raw_root / "2011_09_26"
    assert sorted(p.name for p in date.iterdir() if p.is_file()) == sorted(CALIB_KEYS)
    for name, keys in CALIB_KEYS.items():
        assert set(read_calib_file(date / name)) == keys, name
    cam = read_calib_file(date / "calib_cam_to_cam.txt")
    for i in (2, 3):
        np.testing.assert_array_equal(cam[f"S_rect_0{i}"], SIZE)
        assert cam[f"P_rect_0{i}"].size == 12
    assert sorted(p.name for p in date.iterdir() if p.is_dir()) == world.drives
    ids = [f"{i:010d}" for i in range(FRAMES)]
    for name in world.drives:
        d = date / name
        assert re.fullmatch(r"2011_09_26_drive_\d{4}_sync", name)
        assert {p.name for p in d.iterdir()} == {
            "image_02", "image_03", "oxts", "velodyne_points", "egodepth_gt"}
        for c in ("02", "03"):
            assert sorted(p.stem for p in (d / f"image_{c}" / "data").glob("*.png")) == ids
            with Image.open(d / f"image_{c}" / "data" / f"{ids[-1]}.png") as img:
                assert img.mode == "RGB" and img.size == SIZE  # the colour cameras
        assert sorted(p.stem for p in (d / "oxts" / "data").glob("*.txt")) == ids
        bins = sorted((d / "velodyne_points" / "data").glob("*.bin"))
        assert [p.stem for p in bins] == ids and all(p.stat().st_size % 16 == 0 for p in bins)
        for sub in ("image_02", "image_03", "oxts", "velodyne_points"):
            assert len((d / sub / "timestamps.txt").read_text().splitlines()) == FRAMES, sub
        assert _sfmlearner_cameras(d) == ["02", "03"]
    if SAMPLES.is_dir():  # every file of the real sample drive has its counterpart here
        real = SAMPLES / DRIVE
        for f in (p for p in real.rglob("*") if p.is_file()):
            assert (_drive(world) / f.relative_to(real)).is_file(), f.relative_to(real)
    seq = world.odometry_root / "sequences" / "00"
    assert len(list((seq / "image_3").glob("*.png"))) == FRAMES


def test_mono_world_has_camera_2_only(tmp_path):
    s = synthesize(tmp_path / "m", layout="raw", drives=1, frames=2, size=(32, 8),
                   velodyne=False, stereo=False)
    d = s.raw_root / "2011_09_26" / s.drives[0]
    assert len(list((d / "image_02" / "data").glob("*.png"))) == 2
    assert not (d / "image_03").exists() and not s.stereo
    assert _sfmlearner_cameras(d) == []  # why both cameras are the default
    parser = build_parser()
    assert parser.parse_args(["synth", "--out", "x"]).stereo is True
    assert parser.parse_args(["synth", "--out", "x", "--mono"]).stereo is False
    assert parser.parse_args(["synth", "--out", "x", "--stereo"]).stereo is True
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(["synth", "--out", "x", "--mono", "--stereo"])
    assert exc.value.code == 2


def test_world_lists_its_own_static_frames():
    T = np.tile(np.eye(4), (8, 1, 1))
    T[:, 2, 3] = [0.0, 1.0, 2.0, 2.02, 2.04, 2.06, 3.0, 4.0]  # stands still over frames 3-4
    assert static_frame_ids(T) == [3, 4]
    T[:, 2, 3] = 0.0  # never moves: every frame, both ends included
    assert static_frame_ids(T) == list(range(8))
    assert static_frame_ids(T[:1]) == []


def test_static_frames_file_lists_the_stops(world):
    lines = (world.raw_root / "static_frames.txt").read_text().splitlines()
    assert len(lines) == world.static_count
    for name in world.drives:
        poses = _poses(world.raw_root / "2011_09_26" / name / "egodepth_gt" / "poses_02.txt")
        mine = [int(x.split()[2]) for x in lines if x.split()[1] == name]
        assert mine == static_frame_ids(poses)
    assert all(re.fullmatch(r"2011_09_26 2011_09_26_drive_\d{4}_sync \d{10}", x) for x in lines)


def test_size_is_width_by_height_and_the_other_order_is_named(tmp_path, capsys):
    assert main(["synth", "--out", str(tmp_path / "p"), "--size", "128x416"]) == 2
    err = capsys.readouterr().err
    assert "expected WIDTHxHEIGHT" in err and "Did you mean 416x128?" in err
    assert not (tmp_path / "p").exists()


def test_chosen_test_drives_keep_each_drive_as_it_is(tmp_path):
    """--test-drives picks the held-out drives; drive d renders the same in a larger world,
    so a world of more drives can test on a smaller world's test drive."""
    kw = dict(layout="both", frames=2, size=(32, 8), seed=5, velodyne=False, stereo=False)
    small = synthesize(tmp_path / "s", drives=2, **kw)
    big = synthesize(tmp_path / "b", drives=4, test_drives=[1], **kw)
    assert small.test_sequences == ["01"] and big.test_sequences == ["01"]
    assert big.test_drives == ["2011_09_26_drive_0002"]
    scenes = (big.raw_root / "test_scenes_eigen.txt").read_text().split()
    assert scenes == ["2011_09_26_drive_0002"]
    img = "odometry/sequences/01/image_2/000001.png"
    assert (tmp_path / "s" / img).read_bytes() == (tmp_path / "b" / img).read_bytes()
    for bad in ([4], [0, 1, 2, 3], []):
        with pytest.raises(InputError, match="--test-drives"):
            synthesize(tmp_path / f"x{len(bad)}", drives=4, test_drives=bad, **kw)
        assert not (tmp_path / f"x{len(bad)}").exists()
    assert build_parser().parse_args(["synth", "--out", "x", "--test-drives", "3,5"]
                                     ).test_drives == [3, 5]
    with pytest.raises(SystemExit) as exc:
        main(["synth", "--out", str(tmp_path / "y"), "--test-drives", "a"])
    assert exc.value.code == 2


def test_force_removes_only_what_synth_wrote(tmp_path, capsys):
    """--force cleared by folder name: a KITTI raw root's other drives went with it."""
    from egodepth.cli import main

    kitti = tmp_path / "kitti"
    mine = kitti / "2011_09_26" / "2011_09_26_drive_0093_sync" / "image_02" / "data"
    mine.mkdir(parents=True)
    (mine / "0000000000.png").write_bytes(b"a user's frame")
    (kitti / "README").write_text("my KITTI copy\n")
    argv = ["synth", "--layout", "raw", "--drives", "1", "--frames", "10", "--size", "64x32",
            "--no-velodyne", "--mono", "--force"]
    assert main([*argv, "--out", str(kitti)]) == 2  # no world synth wrote: refused
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds no world synth wrote" in err[0]
    assert (mine / "0000000000.png").read_bytes() == b"a user's frame"

    world = tmp_path / "world"
    assert main([*argv, "--out", str(world)]) == 0
    theirs = world / "2011_09_26" / "2011_09_26_drive_0093_sync"
    theirs.mkdir()
    (theirs / "notes.txt").write_text("kept\n")
    (world / "README").write_text("kept too\n")
    before = sorted(p.relative_to(world) for p in world.rglob("*"))
    assert main([*argv, "--out", str(world), "--seed", "3"]) == 0
    assert (theirs / "notes.txt").read_text() == "kept\n"
    assert (world / "README").read_text() == "kept too\n"
    assert sorted(p.relative_to(world) for p in world.rglob("*")) == before  # same files


def test_scans_for_the_held_out_drives_only_leave_every_other_file_alone(tmp_path):
    """velodyne_drives="test": the demo's world without the training drives' scans, which
    nothing reads (217 MB a drive); everything else byte for byte the full world's."""
    kw = dict(layout="raw", drives=3, frames=10, size=(64, 32), seed=2, stereo=False,
              velo_azimuth_step=2.0, test_drives=[1])
    full, lean = tmp_path / "full", tmp_path / "lean"
    synthesize(full, **kw)
    synthesize(lean, **kw, velodyne_drives="test")
    files = {p.relative_to(full) for p in full.rglob("*") if p.is_file()}
    kept = {p.relative_to(lean) for p in lean.rglob("*") if p.is_file()}
    scans = {p for p in files if "velodyne_points" in p.parts}
    assert scans and {p.parts[1] for p in scans & kept} == {"2011_09_26_drive_0002_sync"}
    assert kept == files - {p for p in scans if p.parts[1] != "2011_09_26_drive_0002_sync"}
    for rel in kept - {Path("synth_summary.json")}:
        assert (full / rel).read_bytes() == (lean / rel).read_bytes(), rel
    summary = json.loads((lean / "synth_summary.json").read_text())
    assert summary["velodyne_drives"] == "test" and "in_progress" not in summary
