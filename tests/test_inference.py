import json

import numpy as np
import pytest
import torch
from PIL import Image

from egodepth.checkpoint import load_models, save_checkpoint
from egodepth.cli import main
from egodepth.config import Config
from egodepth.errors import InputError
from egodepth.geometry import pose_vec_to_mat, se3_inverse
from egodepth.inference import (
    PNG16_SCALE,
    chain_snippet_poses,
    infer,
    load_image,
    predict,
    predict_depth,
    predict_snippet_poses,
    read_png16,
    write_png16,
)
from egodepth.models import PoseOutput, build_disp_net, build_pose_net

NET_H, NET_W = 32, 64
IMG_H, IMG_W = 40, 88  # deliberately not the network size: inputs get resized


def make_checkpoint(path, variant="bf_attention", snippet_length=3, pose_passes=1):
    cfg = Config(variant=variant)
    cfg.model.pose_passes = pose_passes
    cfg.model.width = 0.25
    cfg.data.height, cfg.data.width = NET_H, NET_W
    cfg.data.snippet_length = snippet_length
    torch.manual_seed(0)
    disp_net, pose_net = build_disp_net(cfg), build_pose_net(cfg)
    save_checkpoint(path, {"config": cfg.to_dict(), "disp_net": disp_net.state_dict(),
                           "pose_net": pose_net.state_dict()})
    return path


def write_frames(folder, n=5, size=(IMG_W, IMG_H)):
    """n textured frames that shift right by 2 px per frame (a camera panning)."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, (size[1], size[0] + 2 * n, 3), dtype=np.uint8)
    paths = []
    for i in range(n):
        p = folder / f"frame_{i}.png"  # frame_10 must sort after frame_9: natural order
        Image.fromarray(base[:, 2 * i : 2 * i + size[0]]).save(p)
        paths.append(p)
    return paths


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    return make_checkpoint(tmp_path_factory.mktemp("ckpt") / "model.pt")


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    folder = tmp_path_factory.mktemp("frames")
    write_frames(folder)
    return folder


@pytest.fixture(scope="module")
def inferred(ckpt, frames, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    return infer(ckpt, frames, out, batch_size=2, progress=False, device="cpu")


def test_png16_round_trip_within_one_step(tmp_path):
    depth = np.random.default_rng(1).uniform(0.5, 200.0, (7, 9)).astype(np.float32)
    depth[0, 0], depth[0, 1], depth[0, 2] = np.nan, -1.0, 1000.0
    back = read_png16(write_png16(tmp_path / "d.png", depth))
    with Image.open(tmp_path / "d.png") as img:
        assert np.asarray(img).dtype == np.uint16
    ok = np.ones_like(depth, bool)
    ok[0, :3] = False
    assert np.abs(back[ok] - depth[ok]).max() <= 0.5 / PNG16_SCALE + 1e-6
    assert back[0, 0] == 0 and back[0, 1] == 0  # invalid -> 0, KITTI's "no depth"
    assert back[0, 2] == pytest.approx(65535 / PNG16_SCALE)  # saturates, never wraps


def test_infer_writes_depth_readable_back(ckpt, frames, inferred):
    disp_net, _, _ = load_models(ckpt, "cpu")
    paths = sorted(frames.iterdir())
    images = torch.stack([load_image(p, NET_H, NET_W)[0] for p in paths])
    expected = predict_depth(disp_net, images)[:, 0].numpy()
    assert inferred.names == [f"frame_{i}" for i in range(5)]
    meta = json.loads((inferred.out_dir / "frames.json").read_text())
    # no scale given: the folders and frames.json say the depth is not in metres
    assert inferred.depth_unit == "scale-free" and meta["depth"]["unit"].startswith("scale-free")
    factor = meta["depth"]["png16"]["factor"]
    assert meta["depth"]["png16"]["folder"] == "depth_png16_scale_free" and factor == 512
    assert not (inferred.out_dir / "depth_png16").exists()
    for i, name in enumerate(inferred.names):
        npy = np.load(inferred.out_dir / "depth_npy_scale_free" / f"{name}.npy")
        assert npy.dtype == np.float32 and npy.shape == (NET_H, NET_W)
        np.testing.assert_allclose(npy, expected[i], rtol=1e-5, atol=1e-6)
        png = read_png16(inferred.out_dir / "depth_png16_scale_free" / f"{name}.png", factor)
        assert np.abs(png - npy).max() <= 1.0 / factor
        with Image.open(inferred.out_dir / "depth_color" / f"{name}.png") as img:
            assert img.mode == "RGB" and img.size == (NET_W, NET_H)
    assert [f["size"] for f in meta["frames"]] == [[IMG_W, IMG_H]] * 5
    assert meta["timestamps"].startswith("frame index")


def test_infer_writes_attention_maps(ckpt, frames, inferred):
    disp_net, _, _ = load_models(ckpt, "cpu")
    image = load_image(frames / "frame_3.png", NET_H, NET_W)[0][None]
    _, alphas = predict(disp_net, image)
    # six gates at 1/2 .. 1/64 of 32x64: those of 8 px a side or more, at the depth's size
    wide = [k for k, a in enumerate(alphas) if min(a.shape[-2:]) >= 8]
    assert wide == inferred.attention_gates == [0, 1]
    assert len(inferred.attention) == 5 and len(inferred.attention[3]) == len(wide)
    for path, k in zip(inferred.attention[3], wide, strict=True):
        assert path.name == f"frame_3_a{k}.png"
        with Image.open(path) as img:
            gray = np.asarray(img).astype(np.float64) / 255.0  # white = high alpha
        up = torch.nn.functional.interpolate(alphas[k], size=(NET_H, NET_W), mode="bilinear",
                                             align_corners=False)[0, 0].numpy()
        assert gray.shape == (NET_H, NET_W)
        assert np.abs(gray - up).max() <= 0.5 / 255 + 1e-6
    meta = json.loads((inferred.out_dir / "frames.json").read_text())
    assert meta["attention"]["gates"]["1"]["native_size"] == [16, 8]


def test_trajectory_files_parse_back_with_evo(inferred):
    from evo.tools import file_interface

    assert inferred.poses.shape == (5, 4, 4)
    np.testing.assert_allclose(inferred.poses[0], np.eye(4))
    kitti = file_interface.read_kitti_poses_file(str(inferred.trajectory_kitti))
    np.testing.assert_allclose(np.stack(kitti.poses_se3), inferred.poses, atol=1e-9)
    tum = file_interface.read_tum_trajectory_file(str(inferred.trajectory_tum))
    np.testing.assert_allclose(tum.timestamps, np.arange(5.0))
    np.testing.assert_allclose(np.stack(tum.poses_se3), inferred.poses, atol=1e-9)


def test_batch_size_does_not_change_results(ckpt, frames, inferred, tmp_path):
    # Snippets span batch boundaries: `inferred` ran with batch 2 (snippets formed partly
    # after the last batch), batch 1 forms every snippet inside the loop; same poses.
    res = infer(ckpt, frames, tmp_path, batch_size=1, progress=False, save_png16=False,
                save_color=False, save_attention=False, device="cpu")
    np.testing.assert_allclose(res.poses, inferred.poses, atol=1e-6)
    for name, path in zip(res.names, res.depth_npy, strict=True):
        np.testing.assert_allclose(
            np.load(path), np.load(inferred.out_dir / "depth_npy_scale_free" / f"{name}.npy"),
            rtol=1e-5)


def test_full_resolution_depth_matches_input_size(ckpt, frames, tmp_path):
    res = infer(ckpt, [frames / "frame_0.png", frames / "frame_1.png"], tmp_path,
                full_resolution=True, depth_scale=2.0, save_png16=False, progress=False)
    npy = np.load(res.depth_npy[0])
    assert npy.shape == (IMG_H, IMG_W) and res.depth_npy[0].parent.name == "depth_npy"
    assert res.trajectory_kitti is None  # a list of images is not a sequence by default
    for path in res.attention[0]:  # every map at the input's size
        with Image.open(path) as img:
            assert img.size == (IMG_W, IMG_H)
    net = np.load(infer(ckpt, [frames / "frame_0.png"], tmp_path / "net", save_png16=False,
                        progress=False).depth_npy[0])
    assert npy.mean() == pytest.approx(2.0 * net.mean(), rel=0.05)  # --scale applies


def _se3(rng):
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(0, 0.2, 3)).as_matrix()
    T[:3, 3] = rng.normal(0, 1.0, 3)
    return T


@pytest.mark.parametrize("length", [3, 5])
def test_chain_snippet_poses_recovers_known_trajectory(length):
    rng = np.random.default_rng(length)
    n = 7
    world = np.stack([_se3(rng) for _ in range(n)])  # T_world_from_cam
    c = length // 2
    rel = []
    for s in range(n - length + 1):
        g = s + c
        rel.append([np.linalg.inv(world[k]) @ world[g] for k in range(s, s + length) if k != g])
    got = chain_snippet_poses(np.array(rel), n)
    expected = np.linalg.inv(world[0]) @ world
    np.testing.assert_allclose(got, expected, atol=1e-9)


@pytest.mark.parametrize("length", [3, 5])
def test_chaining_agrees_with_eval_pose(length):
    # eval-pose chains the same network outputs through its 5-frame snippets. Every pair
    # is the same prediction, except that a 3-frame model's pair (1, 2) comes from middle 2
    # there (T_{1 from 2}): middle 1's T_{2 from 1} is in no 5-frame snippet.
    from egodepth.evaluation.pose import snippets_from_middle_poses, trajectory_from_snippets

    rng = np.random.default_rng(10 + length)
    n, c = 8, length // 2
    rel = np.array([[_se3(rng) for _ in range(length - 1)] for _ in range(n - length + 1)])
    offsets = [k - c for k in range(length) if k != c]
    middle = {s + c: dict(zip(offsets, rel[s], strict=True)) for s in range(n - length + 1)}
    ours = chain_snippet_poses(rel, n)
    theirs = trajectory_from_snippets(snippets_from_middle_poses(middle, n), n)
    step = [np.linalg.inv(T[:-1]) @ T[1:] for T in (ours, theirs)]
    same = [t for t in range(n - 1) if np.allclose(step[0][t], step[1][t], atol=1e-9)]
    assert same == [t for t in range(n - 1) if not (length == 3 and t == 1)]
    np.testing.assert_allclose(step[1][1], middle[2][-1], atol=1e-9)


class _BrightnessPoseNet(torch.nn.Module):
    """Stand-in PoseNet with a known answer: tx of T_src_from_tgt = mean(src) - mean(tgt)."""

    def forward(self, tgt, srcs, *, with_masks=True):
        b, s = srcs.shape[:2]
        vec = torch.zeros(b, s, 6)
        vec[..., 0] = srcs.mean((2, 3, 4)) - tgt.mean((1, 2, 3))[:, None]
        return PoseOutput(pose_vec=vec, exp_masks=None)


@pytest.mark.parametrize("length", [3, 5])
def test_snippet_layout_and_chaining_on_known_motion(length):
    # Frame k has brightness k/10, so T_{k+1 from k} translates by +0.1 in x and the
    # chained camera k sits at x = -0.1 k. Sources in the wrong order flip signs.
    n = 6
    frames = torch.stack([torch.full((3, 4, 4), k / 10) for k in range(n)])
    snippets = torch.stack([frames[s : s + length] for s in range(n - length + 1)])
    rel = predict_snippet_poses(_BrightnessPoseNet(), snippets, "euler")
    c = length // 2
    expected_tx = torch.tensor([(k - c) / 10 for k in range(length) if k != c])
    torch.testing.assert_close(rel[:, :, 0, 3], expected_tx.expand(n - length + 1, -1))
    poses = chain_snippet_poses(rel, n)
    np.testing.assert_allclose(poses[:, 0, 3], -0.1 * np.arange(n), atol=1e-6)


def test_predict_snippet_poses_is_posenet_plus_pose_vec_to_mat(ckpt):
    _, pose_net, cfg = load_models(ckpt, "cpu")
    snippets = torch.rand(2, 3, 3, NET_H, NET_W)
    T = predict_snippet_poses(pose_net, snippets, cfg.model.rotation)
    with torch.no_grad():
        vec = pose_net(snippets[:, 1], snippets[:, [0, 2]]).pose_vec
    torch.testing.assert_close(T, pose_vec_to_mat(vec, cfg.model.rotation))
    torch.testing.assert_close(T @ se3_inverse(T), torch.eye(4).expand_as(T), atol=1e-5,
                               rtol=0)


def test_gif_is_a_sequence_with_timestamps(ckpt, tmp_path):
    rng = np.random.default_rng(2)
    gif_frames = [Image.fromarray(rng.integers(0, 256, (IMG_H, IMG_W, 3), dtype=np.uint8))
                  for _ in range(4)]
    gif = tmp_path / "clip.gif"
    gif_frames[0].save(gif, save_all=True, append_images=gif_frames[1:], duration=100, loop=0)
    res = infer(ckpt, gif, tmp_path / "out", save_color=False, progress=False)
    assert res.names == ["000000", "000001", "000002", "000003"]
    np.testing.assert_allclose(res.timestamps, [0.0, 0.1, 0.2, 0.3])
    assert res.trajectory_tum.is_file()


def test_predict_depth_rejects_bad_images():
    net = build_disp_net(_tiny())
    with pytest.raises(ValueError, match="images"):
        predict_depth(net, torch.rand(1, 1, 8, 8))
    with pytest.raises(ValueError, match=r"\[0,1\]"):
        predict_depth(net, torch.rand(1, 3, 8, 8) * 255)


def _tiny():
    cfg = Config(variant="baseline")
    cfg.model.width = 0.25
    return cfg


def test_bad_inputs_raise_input_error_naming_the_file(ckpt, frames, tmp_path):
    with pytest.raises(InputError, match="nope.pt"):
        infer(tmp_path / "nope.pt", frames, tmp_path / "o1", progress=False)
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("no images here")
    with pytest.raises(InputError, match="empty: no images"):
        infer(ckpt, empty, tmp_path / "o2", progress=False)
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"not a png at all")
    with pytest.raises(InputError, match="broken.png"):
        infer(ckpt, [frames / "frame_0.png", bad], tmp_path / "o3", progress=False)
    with pytest.raises(InputError, match="missing.png"):
        infer(ckpt, tmp_path / "missing.png", tmp_path / "o4", progress=False)
    with pytest.raises(InputError, match="at least 3 frames"):
        infer(ckpt, [frames / "frame_0.png"], tmp_path / "o5", trajectory=True, progress=False)


def test_video_without_imageio_says_what_to_install(ckpt, tmp_path):
    try:
        import imageio  # noqa: F401
    except ImportError:
        video = tmp_path / "drive.mp4"
        video.write_bytes(b"\x00" * 64)
        with pytest.raises(InputError, match="drive.mp4.*imageio"):
            infer(ckpt, video, tmp_path / "out", progress=False)
    else:
        pytest.skip("imageio is installed; the missing-dependency message cannot be shown")


def test_cli_infer_and_one_line_errors(ckpt, frames, tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["infer", "--checkpoint", str(ckpt), str(frames), "--out", str(out),
                 "--no-npy", "--no-progress", "--batch-size", "4"]) == 0
    assert len(list((out / "depth_png16_scale_free").glob("*.png"))) == 5
    assert not (out / "depth_npy_scale_free").exists()
    assert (out / "trajectory_kitti.txt").is_file()
    capsys.readouterr()
    assert main(["infer", "--checkpoint", str(tmp_path / "missing.pt"), str(frames),
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.pt" in err[0]


def test_predict_snippet_poses_in_passes_is_the_derotated_reading(ckpt):
    from egodepth.evaluation.derotate import derotated_poses

    _, pose_net, cfg = load_models(ckpt, "cpu")
    snippets = torch.rand(2, 3, 3, NET_H, NET_W)
    K = torch.tensor([[0.58 * NET_W, 0, NET_W / 2 - 0.5], [0, 1.92 * NET_H, NET_H / 2 - 0.5],
                      [0, 0, 1]])
    T = predict_snippet_poses(pose_net, snippets, cfg.model.rotation, passes=2, K=K)
    with torch.no_grad():
        tgt, srcs = snippets[:, 1], snippets[:, [0, 2]]
        first = pose_net(tgt, srcs).pose_vec
        vec = derotated_poses(pose_net, tgt, srcs, K.expand(2, 3, 3), first, passes=2)
    torch.testing.assert_close(T, pose_vec_to_mat(vec, cfg.model.rotation))
    assert not torch.allclose(T, predict_snippet_poses(pose_net, snippets, cfg.model.rotation))
    with pytest.raises(ValueError, match="needs K"):
        predict_snippet_poses(pose_net, snippets, cfg.model.rotation, passes=2)


def test_infer_reads_in_the_checkpoints_passes_only_with_intrinsics(frames, tmp_path, capsys):
    path = make_checkpoint(tmp_path / "model.pt", pose_passes=2)
    warned = []
    once = infer(path, frames, tmp_path / "once", save_color=False, progress=False,
                 warn=warned.append)
    assert len(warned) == 1 and "2 passes" in warned[0] and "3.43 deg" in warned[0]
    camera = ["--intrinsics", "51,77,43.5,19.5"]  # before the folder: it is given back
    assert main(["infer", "--checkpoint", str(path), *camera, str(frames), "--out",
                 str(tmp_path / "two"), "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "checkpoint's" not in captured.out and "warning" not in captured.err
    two = json.loads((tmp_path / "two" / "frames.json").read_text())
    assert (once.pose_passes, once.model_pose_passes, two["pose_passes"]) == (1, 2, 2)
    assert json.loads((tmp_path / "once" / "frames.json").read_text())["pose_passes"] == 1
    assert not np.allclose(np.loadtxt(tmp_path / "two" / "trajectory_kitti.txt"),
                           np.loadtxt(once.trajectory_kitti))
    assert main(["infer", "--checkpoint", str(path), str(frames), "--out", str(tmp_path / "o2"),
                 "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "give --intrinsics" in captured.out
    assert "warning: no camera" in captured.err and "2.46 deg" in captured.err
    # the old form still reads, with a warning, and gives the same trajectory
    assert main(["infer", "--checkpoint", str(path), str(frames), "--out", str(tmp_path / "old"),
                 "--no-progress", "--intrinsics", "51", "77", "43.5", "19.5"]) == 0
    assert "deprecated; write --intrinsics 51,77,43.5,19.5" in capsys.readouterr().err
    np.testing.assert_allclose(np.loadtxt(tmp_path / "old" / "trajectory_kitti.txt"),
                               np.loadtxt(tmp_path / "two" / "trajectory_kitti.txt"))
    assert main(["infer", "--checkpoint", str(path), str(frames), "--out", str(tmp_path / "x"),
                 "--intrinsics", "0,77,43.5,19.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--intrinsics '0,77,43.5,19.5'" in err[0] and "fx=0" in err[0]


def test_a_16_bit_frame_reads_by_its_bit_depth(tmp_path):
    """infer clipped 99.6 % of a 16-bit greyscale frame to 1.0 (Pillow's convert clips)."""
    from egodepth.inference import load_image

    Image.fromarray(np.full((8, 16), 30000, dtype=np.uint16)).save(tmp_path / "g.png")
    image, size = load_image(tmp_path / "g.png", 8, 16)
    assert size == (16, 8) and torch.allclose(image, torch.full_like(image, 117 / 255))


def test_infer_into_a_reused_out_leaves_no_frame_of_the_previous_input(ckpt, tmp_path):
    from egodepth.paths import OUTPUTS_RECORD

    many, few, out = tmp_path / "many", tmp_path / "few", tmp_path / "out"
    write_frames(many, n=5)
    write_frames(few, n=3)
    for f in few.iterdir():
        f.rename(few / f"other_{f.name}")
    infer(ckpt, many, out, progress=False, device="cpu")
    (out / "mine.txt").write_text("mine\n")
    infer(ckpt, few, out, progress=False, device="cpu")
    names = sorted(p.stem for p in (out / "depth_npy_scale_free").iterdir())
    assert names == [f"other_frame_{i}" for i in range(3)]
    assert (out / "mine.txt").exists()
    record = json.loads((out / OUTPUTS_RECORD).read_text())
    assert record["command"] == "infer" and "frames.json" in record["files"]


def test_intrinsics_are_scaled_to_the_network_input():
    """A point seen at pixel (u, v) of the input is seen at (u + .5) s - .5 of the network's
    image (pixel centres at integers): K is scaled per axis, its principal point too."""
    from egodepth.inference import camera_matrix, network_camera

    K_in = camera_matrix([721.5377, 721.5377, 609.5593, 172.854])  # KITTI P_rect_02
    K = network_camera(K_in, (1242, 375), 416, 128).double().numpy()
    sx, sy = 416 / 1242, 128 / 375
    X = np.array([[2.0, 1.5, 10.0], [-4.0, 0.3, 25.0]]).T
    u_in, u_net = K_in @ X, K @ X
    u_in, u_net = u_in[:2] / u_in[2], u_net[:2] / u_net[2]
    np.testing.assert_allclose(u_net[0], (u_in[0] + 0.5) * sx - 0.5, atol=1e-4)
    np.testing.assert_allclose(u_net[1], (u_in[1] + 0.5) * sy - 0.5, atol=1e-4)
    np.testing.assert_allclose(K[[0, 1], [0, 1]], [721.5377 * sx, 721.5377 * sy], rtol=1e-6)


def test_calib_reads_kitti_calib_and_a_prepared_cam_txt(ckpt, frames, tmp_path):
    calib = tmp_path / "calib_cam_to_cam.txt"
    calib.write_text("calib_time: 09-Jan-2012 13:57:47\nP_rect_02: 51 0 43.5 44.8 0 77 19.5 "
                     "0.2 0 0 1 0.003\n")
    cam = tmp_path / "cam.txt"
    cam.write_text("51 0 43.5\n0 77 19.5\n0 0 1\n")
    for name, source in (("kitti", ["--calib", str(calib)]), ("cam", ["--calib", str(cam)]),
                         ("spec", ["--intrinsics", "51,77,43.5,19.5"])):
        assert main(["infer", "--checkpoint", str(ckpt), str(frames), "--out",
                     str(tmp_path / name), "--no-progress", "--no-color", *source]) == 0
        meta = json.loads((tmp_path / name / "frames.json").read_text())
        np.testing.assert_allclose(meta["intrinsics"], [[51, 0, 43.5], [0, 77, 19.5], [0, 0, 1]])


def test_folder_times_become_the_tum_timestamps(ckpt, tmp_path):
    # KITTI odometry: sequences/NN/times.txt beside image_2/
    seq = tmp_path / "sequences" / "09"
    write_frames(seq / "image_2", n=4)
    (seq / "times.txt").write_text("".join(f"{0.1036 * i:e}\n" for i in range(4)))
    res = infer(ckpt, seq / "image_2", tmp_path / "odo", progress=False, save_color=False)
    np.testing.assert_allclose(res.timestamps, 0.1036 * np.arange(4))
    meta = json.loads((tmp_path / "odo" / "frames.json").read_text())
    assert meta["timestamps"] == f"seconds from {seq / 'times.txt'}"
    # KITTI raw: image_02/timestamps.txt beside data/
    cam = tmp_path / "drive" / "image_02"
    write_frames(cam / "data", n=4)
    (cam / "timestamps.txt").write_text("".join(
        f"2011-09-26 13:02:25.{100000000 * i + 64389445:09d}\n" for i in range(4)))
    res = infer(ckpt, cam / "data", tmp_path / "raw", progress=False, save_color=False)
    np.testing.assert_allclose(np.diff(res.timestamps), 0.1, atol=1e-6)
    # a times file of another length is not these frames': indices, and a warning
    (cam / "timestamps.txt").write_text("2011-09-26 13:02:25.964389445\n")
    warned = []
    res = infer(ckpt, cam / "data", tmp_path / "raw2", progress=False, save_color=False,
                warn=warned.append)
    np.testing.assert_allclose(res.timestamps, np.arange(4.0))
    assert len(warned) == 1 and "1 finite times for 4 frames" in warned[0]


def test_mixed_frame_sizes_are_refused_before_anything_is_written(ckpt, tmp_path):
    folder = tmp_path / "frames"
    write_frames(folder, n=4)
    Image.new("RGB", (IMG_W + 10, IMG_H)).save(folder / "frame_2.png")
    with pytest.raises(InputError, match=rf"frame_2.png: {IMG_W + 10}x{IMG_H} among "
                       rf"{IMG_W}x{IMG_H} frames"):
        infer(ckpt, folder, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    files = sorted(folder.iterdir())  # separate images of two sizes: depth only, fine
    assert len(infer(ckpt, files, tmp_path / "ok", progress=False).names) == 4
    with pytest.raises(InputError, match="a trajectory needs frames of one size"):
        infer(ckpt, files, tmp_path / "traj", trajectory=True, progress=False)


def test_camera_height_makes_depth_and_trajectory_metric(ckpt, frames, tmp_path, monkeypatch):
    """A network that sees a flat road 1.5 m below at 0.3 of the true scale: --camera-height
    1.5 gives the road back in metres, and the trajectory by the same factor."""
    import egodepth.inference as inference_module
    from egodepth.inference import network_camera

    K_in = np.array([[60.0, 0, IMG_W / 2 - 0.5], [0, 60.0, IMG_H / 2 - 0.5], [0, 0, 1]])
    K = network_camera(K_in, (IMG_W, IMG_H), NET_W, NET_H).double().numpy()
    v, u = np.mgrid[0:NET_H, 0:NET_W].astype(np.float64)
    down = (np.linalg.inv(K) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)]))[1]
    road = np.where(down > 1e-3, 1.5 / np.maximum(down, 1e-3), 40.0).reshape(NET_H, NET_W)
    road = np.minimum(road, 40.0)
    real = inference_module.predict

    def network_on_a_road(disp_net, images):
        _, attention = real(disp_net, images)
        depth = torch.from_numpy(0.3 * road).float().expand(len(images), 1, NET_H, NET_W)
        return depth, attention

    monkeypatch.setattr(inference_module, "predict", network_on_a_road)
    free = infer(ckpt, frames, tmp_path / "free", progress=False, save_color=False)
    res = infer(ckpt, frames, tmp_path / "metric", progress=False, save_color=False,
                intrinsics=K_in, camera_height=1.5)
    assert res.depth_unit == "metre" and res.depth_scale == pytest.approx(1 / 0.3, rel=0.01)
    np.testing.assert_allclose(np.load(res.depth_npy[0]), road, rtol=0.011)
    np.testing.assert_allclose(res.poses[:, :3, 3], free.poses[:, :3, 3] * res.depth_scale,
                               rtol=1e-4, atol=1e-6)
    meta = json.loads((tmp_path / "metric" / "frames.json").read_text())
    assert meta["depth"]["unit"] == "metre" and meta["depth"]["png16"]["factor"] == PNG16_SCALE
    assert "--camera-height 1.5 m" in meta["depth"]["scale_from"]
    with pytest.raises(ValueError, match="camera_height: needs intrinsics"):
        infer(ckpt, frames, tmp_path / "x", progress=False, camera_height=1.5)


def test_a_run_folder_infers_with_its_last_pt_and_frames_json_names_it(ckpt, frames, tmp_path):
    import shutil

    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(ckpt, run / "last.pt")
    shutil.copy(ckpt, run / "best.pt")
    infer(run, [frames / "frame_0.png"], tmp_path / "o", save_png16=False, progress=False)
    assert json.loads((tmp_path / "o" / "frames.json").read_text())["checkpoint"] == \
        str(run / "last.pt")


def test_mp4_frame_times_become_the_tum_timestamps(ckpt, tmp_path):
    iio = pytest.importorskip("imageio.v3")
    pytest.importorskip("imageio_ffmpeg")
    rng = np.random.default_rng(3)
    video = tmp_path / "drive.mp4"
    frames = rng.integers(0, 256, (4, 48, 96, 3), dtype=np.uint8)
    iio.imwrite(video, frames, fps=10, codec="libx264")
    res = infer(ckpt, video, tmp_path / "out", progress=False, save_color=False)
    assert res.names == ["000000", "000001", "000002", "000003"]
    np.testing.assert_allclose(res.timestamps, [0.0, 0.1, 0.2, 0.3])
    meta = json.loads((tmp_path / "out" / "frames.json").read_text())
    assert meta["timestamps"] == "seconds at the video's 10 fps"
