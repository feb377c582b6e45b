import numpy as np
import pytest
import torch
from kitti_fixtures import plane_texture, render_plane, write_image
from PIL import Image
from torch.utils.data import DataLoader

from egodepth.config import AugmentConfig, Config
from egodepth.data import transforms
from egodepth.data.batch import Batch, collate
from egodepth.data.dataset import SnippetDataset, build_dataset, load_image
from egodepth.data.kitti_odometry import write_poses
from egodepth.data.prepare import prepare_kitti_raw
from egodepth.errors import InputError
from egodepth.geometry import inverse_warp

H, W = 48, 160
K_NP = np.array([[90.0, 0, 50.0], [0, 90.0, 22.0], [0, 0, 1]])  # cx off-centre on purpose


def _poses(n):
    """Camera moving forward 0.4 m and right 0.15 m a frame, turning slightly."""
    from scipy.spatial.transform import Rotation

    out = np.tile(np.eye(4), (n, 1, 1))
    for i in range(n):
        out[i, :3, :3] = Rotation.from_euler("y", 0.02 * i).as_matrix()
        out[i, :3, 3] = [0.15 * i, 0.0, 0.4 * i]
    return out


def make_prepared(root, *, n=7, depth=True, motion=True, poses=True, values=None):
    """A prepared folder by hand: one sequence 'seq' of rendered plane frames."""
    seq = root / "seq"
    seq.mkdir(parents=True)
    T = _poses(n)
    for i in range(n):
        if values is not None:
            arr = np.full((H, W, 3), values[i], np.uint8)
            d = np.full((1, H, W), 5.0, np.float32)
        else:
            img, d = render_plane(K_NP, T[i], H, W)
            arr = np.round(img.transpose(1, 2, 0) * 255).astype(np.uint8)
        Image.fromarray(arr).save(seq / f"{i:06d}.png")
        if depth:
            (seq / "depth").mkdir(exist_ok=True)
            np.save(seq / "depth" / f"{i:06d}.npy", d[0])
        if motion:
            m = np.zeros((H, W), np.uint8)
            m[:, :10] = 255
            write_image(seq / "motion" / f"{i:06d}.png", m)
    (seq / "cam.txt").write_text("".join(" ".join(map(str, r)) + "\n" for r in K_NP))
    if poses:
        write_poses(seq / "poses.txt", T)
    (seq / ".done").write_text(f'{{"frames": {n}}}\n')
    targets = "".join(f"seq {t}\n" for t in range(2, n - 2))
    (root / "train.txt").write_text(targets)
    (root / "val.txt").write_text(targets)
    return root


def test_image_range_at_the_boundary(tmp_path):
    arr = np.zeros((2, 3, 3), np.uint8)
    arr[0, 0] = 255
    arr[0, 1] = 128
    arr[1, 2] = (1, 2, 3)
    Image.fromarray(arr).save(tmp_path / "x.png")
    x = load_image(tmp_path / "x.png")
    assert x.dtype == torch.float32 and x.shape == (3, 2, 3)
    assert x[:, 0, 0].tolist() == [1.0, 1.0, 1.0]
    assert x[:, 0, 1] == pytest.approx([128 / 255] * 3)
    assert x[:, 1, 2] == pytest.approx([1 / 255, 2 / 255, 3 / 255])
    assert x[:, 1, 0].tolist() == [0.0, 0.0, 0.0]


def test_dataset_sample_range_through_the_whole_path(tmp_path):
    """A prepared frame of value 255 / 128 reaches the batch as 1.0 / 128/255."""
    root = make_prepared(tmp_path, values=[255, 128, 255, 128, 255, 128, 255])
    ds = SnippetDataset(root, height=H, width=W)
    s = ds[0]  # target 2: neighbours 1, 3
    assert s["tgt"].unique().tolist() == [1.0]
    assert s["srcs"].unique().tolist() == pytest.approx([128 / 255])


@pytest.mark.parametrize("length", [3, 5])
def test_snippet_order_and_shapes(tmp_path, length):
    values = [10 * i for i in range(7)]
    ds = SnippetDataset(make_prepared(tmp_path, values=values), height=H, width=W,
                        snippet_length=length)
    assert len(ds) == 3  # targets 2, 3, 4
    s = ds[1]  # target 3
    S = length - 1
    assert s["tgt"].shape == (3, H, W) and s["srcs"].shape == (S, 3, H, W)
    assert round(float(s["tgt"][0, 0, 0]) * 255) == 30
    expected = [20, 40] if length == 3 else [10, 20, 40, 50]
    assert [round(float(v) * 255) for v in s["srcs"][:, 0, 0, 0]] == expected
    assert s["K"].shape == (3, 3) and s["gt_depth"].shape == (1, H, W)
    assert s["moving_mask"].shape == (1, H, W) and s["moving_mask"][0, 0, :10].eq(1).all()
    T = s["gt_T_src_from_tgt"]
    assert T.shape == (S, 4, 4)
    poses = _poses(7)
    srcs = [2, 4] if length == 3 else [1, 2, 4, 5]
    for k, j in enumerate(srcs):
        ref = np.linalg.inv(poses[j]) @ poses[3]
        np.testing.assert_allclose(T[k].numpy(), ref, atol=1e-5)


def test_dataloader_gives_batches(tmp_path):
    root = make_prepared(tmp_path)
    ds = SnippetDataset(root, height=H, width=W, augment=AugmentConfig())
    batch = next(iter(DataLoader(ds, batch_size=2, collate_fn=collate)))
    assert isinstance(batch, Batch)
    assert batch.tgt.shape == (2, 3, H, W) and batch.srcs.shape == (2, 2, 3, H, W)
    assert batch.gt_T_src_from_tgt.shape == (2, 2, 4, 4) and batch.gt_depth.shape == (2, 1, H, W)
    assert 0.0 <= batch.tgt.min() and batch.tgt.max() <= 1.0


def test_no_ground_truth_fields_when_absent(tmp_path):
    root = make_prepared(tmp_path, depth=False, motion=False, poses=False)
    s = SnippetDataset(root, height=H, width=W)[0]
    assert set(s) == {"tgt", "srcs", "K"}
    assert collate([s, s]).gt_depth is None


def test_resizes_to_the_requested_size(tmp_path):
    root = make_prepared(tmp_path)
    s = SnippetDataset(root, height=H // 2, width=W // 2)[0]
    assert s["tgt"].shape == (3, H // 2, W // 2) and s["gt_depth"].shape == (1, H // 2, W // 2)
    assert s["K"][0, 0] == pytest.approx(45.0) and s["K"][0, 2] == pytest.approx(24.75)


def test_not_a_prepared_folder(tmp_path):
    with pytest.raises(InputError, match="not a prepared folder"):
        SnippetDataset(tmp_path, height=H, width=W)
    (tmp_path / "train.txt").write_text("ghost 3\n")
    with pytest.raises(InputError, match="ghost.*not prepared"):
        SnippetDataset(tmp_path, height=H, width=W)
    with pytest.raises(ValueError, match="split"):
        SnippetDataset(tmp_path, "test", height=H, width=W)


def test_build_dataset_from_config(tmp_path):
    cfg = Config()
    cfg.data.root = str(make_prepared(tmp_path))
    cfg.data.height, cfg.data.width, cfg.data.snippet_length = H, W, 5
    train, val = build_dataset(cfg, "train"), build_dataset(cfg, "val")
    assert train.augment is cfg.data.augment and val.augment is None
    assert train[0]["srcs"].shape[0] == 4


def _warp_error(sample, flip_pose=True, columns=slice(None)):
    """Mean |tgt - warp(src)| over valid pixels, with the sample's own K, depth and pose;
    `columns` of the source image count as inside it (the rest as outside)."""
    tgt, src = sample["tgt"][None], sample["srcs"][1][None]
    T = sample["gt_T_src_from_tgt"][1][None]
    inside = torch.zeros(1, 1, H, W)
    inside[..., columns] = 1
    warped, valid = inverse_warp(torch.cat([src, inside], 1), sample["gt_depth"][None], T,
                                 sample["K"][None])
    warped, valid = warped[:, :3], valid * (warped[:, 3:] > 0.999)
    assert valid.mean() > 0.5
    return float(((warped - tgt).abs() * valid).sum() / (3 * valid.sum()))


def _sample(tmp_path):
    ds = SnippetDataset(make_prepared(tmp_path), height=H, width=W)
    return ds[1]


def test_warp_with_ground_truth_aligns(tmp_path):
    s = _sample(tmp_path)
    assert _warp_error(s) < 0.01
    wrong = dict(s, gt_T_src_from_tgt=torch.eye(4).expand(2, 4, 4))
    assert _warp_error(wrong) > 0.05  # the scene has enough parallax for the test to fail


@pytest.mark.parametrize("scale,x0,y0,flip", [(1.15, 17, 5, False), (1.0, 0, 0, True),
                                              (1.1, 9, 3, True)])
def test_augmented_geometry_still_aligns(tmp_path, scale, x0, y0, flip):
    s = _sample(tmp_path)
    images = torch.cat([s["tgt"][None], s["srcs"]])
    p = transforms.AugmentParams(scale=scale, x0=x0, y0=y0, flip=flip)
    images, K, depth, motion, poses = transforms.apply(
        p, images, s["K"], depth=s["gt_depth"], motion=s["moving_mask"],
        poses=s["gt_T_src_from_tgt"],
    )
    out = {"tgt": images[0], "srcs": images[1:], "K": K, "gt_depth": depth,
           "gt_T_src_from_tgt": poses}
    assert images.shape == (3, 3, H, W) and depth.shape == (1, H, W)
    assert _warp_error(out) < 0.015
    # K, depth and the image still agree with the scene: back-project the target pixels
    # (un-mirroring x after a flip) onto the world plane and look up its texture there.
    assert _texture_error(images[0], K, depth, flip) < 0.02
    wrong_K = s["K"].clone()  # the intrinsics as if nothing had been done
    assert _texture_error(images[0], wrong_K, depth, flip) > 0.05
    if flip:
        assert motion[0, :, -1].eq(1).all() and motion[0, :, 0].eq(0).all()
        # forgetting to conjugate the poses breaks the alignment
        assert _warp_error(dict(out, gt_T_src_from_tgt=s["gt_T_src_from_tgt"])) > 0.04


def _texture_error(image, K, depth, flip, t=3):
    from egodepth.geometry import backproject

    X = backproject(depth[None].double(), K[None].double())[0].numpy()
    if flip:
        X[0] *= -1
    T = _poses(7)[t]
    Xw = T[:3, :3] @ X + T[:3, 3:]
    ref = plane_texture(Xw).reshape(3, H, W)
    return float(np.abs(ref - image.numpy()).mean())


def test_augmented_dataset_samples_align(tmp_path):
    """The dataset's own random draws (scale-crop, flip, jitter) keep the warp aligned."""
    ds = SnippetDataset(make_prepared(tmp_path), height=H, width=W,
                        augment=AugmentConfig(color_jitter=False))
    torch.manual_seed(0)
    flipped = 0
    for _ in range(6):
        s = ds[1]
        assert _warp_error(s) < 0.015
        flipped += int(s["K"][0, 2] > W / 2)  # cx = 50 moves to the right half
    assert 0 < flipped < 6


@pytest.mark.parametrize("angle", [0.03, -0.05])
def test_extra_yaw_is_exact_with_its_pose(tmp_path, angle):
    """A source turned by rotate_sources still warps onto the target with the new pose, and
    does not with the old one."""
    s = _sample(tmp_path)
    images = torch.cat([s["tgt"][None], s["srcs"]])
    turned, poses = transforms.rotate_sources(images, s["K"], [0.0, angle],
                                              poses=s["gt_T_src_from_tgt"])
    assert torch.equal(turned[:2], images[:2])  # the target and an angle of 0 stay
    strip = int(np.ceil(abs(angle) * K_NP[0, 0])) + 2  # the columns with nothing to show
    keep = slice(strip, W - strip)
    out = dict(s, srcs=turned[1:], gt_T_src_from_tgt=poses)
    assert _warp_error(out, columns=keep) < 0.01
    assert _warp_error(dict(out, gt_T_src_from_tgt=s["gt_T_src_from_tgt"]), columns=keep) > 0.03


def test_extra_yaw_in_the_dataset_varies_and_aligns(tmp_path):
    ds = SnippetDataset(make_prepared(tmp_path), height=H, width=W,
                        augment=AugmentConfig(scale_crop=False, flip=False, color_jitter=False,
                                              yaw_rate_deg=2.0))
    plain = SnippetDataset(ds.root, height=H, width=W)[1]["gt_T_src_from_tgt"]
    torch.manual_seed(0)
    extra = []
    for _ in range(6):
        s = ds[1]
        R = s["gt_T_src_from_tgt"][:, :3, :3] @ plain[:, :3, :3].transpose(1, 2)
        yaw = torch.rad2deg(torch.atan2(R[:, 0, 2], R[:, 2, 2]))  # per source, offsets -1, 1
        assert float(yaw[0]) == pytest.approx(-float(yaw[1]), abs=1e-4)
        assert float(yaw.abs().max()) <= 2.0 + 1e-4
        extra.append(float(yaw[1]))
        assert _warp_error(s, columns=slice(6, W - 6)) < 0.01
    assert len({round(e, 3) for e in extra}) == 6 and min(extra) < 0 < max(extra)


def test_color_jitter_identical_across_frames():
    rng = np.random.default_rng(0)
    p = transforms.sample_params(H, W, rng, scale_crop=False, flip=False)
    assert (p.scale, p.flip) == (1.0, False) and p.brightness != 1.0
    frame = torch.rand(3, H, W)
    images = frame.expand(3, 3, H, W).clone()
    out, *_ = transforms.apply(p, images, torch.eye(3))
    assert torch.equal(out[0], out[1]) and torch.equal(out[1], out[2])
    assert not torch.allclose(out[0], frame)
    assert 0.0 <= out.min() and out.max() <= 1.0
    grey = torch.full((1, 3, 2, 2), 0.5)
    assert transforms.color_jitter(grey, 1.2, 1.0, 1.0) == pytest.approx(0.6)
    # against the textbook steps: brightness, contrast about the mean grey, saturation
    x = torch.rand(2, 3, 5, 7) * 0.6 + 0.2
    w = torch.tensor([0.299, 0.587, 0.114])[:, None, None]
    ref = x * 1.1
    m = (ref * w).sum(-3, keepdim=True).mean((-2, -1), keepdim=True)
    ref = (ref - m) * 0.9 + m
    g = (ref * w).sum(-3, keepdim=True)
    ref = ((ref - g) * 1.15 + g).clamp(0, 1)
    torch.testing.assert_close(transforms.color_jitter(x, 1.1, 0.9, 1.15), ref)


def test_augmentation_draws_change_with_torch_seed(tmp_path):
    ds = SnippetDataset(make_prepared(tmp_path), height=H, width=W, augment=AugmentConfig())
    torch.manual_seed(1)
    a = ds[0]["K"]
    torch.manual_seed(1)
    b = ds[0]["K"]
    draws = {tuple(ds[0]["K"].flatten().tolist()) for _ in range(5)}
    assert torch.equal(a, b) and len(draws) > 1


def test_prepare_then_load(raw_root, tmp_path):
    prepare_kitti_raw(raw_root, tmp_path / "out", size=(12, 39))
    ds = SnippetDataset(tmp_path / "out", height=12, width=39)
    s = ds[0]
    assert s["gt_T_src_from_tgt"][1, 2, 3] == pytest.approx(-1.0, abs=0.02)  # t+1 is 1 m ahead

