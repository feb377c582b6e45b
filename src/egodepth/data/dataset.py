"""Training snippets from a prepared folder (see `egodepth.data` for the format)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from torch import Tensor
from torch.utils.data import Dataset

from egodepth.data import transforms
from egodepth.errors import InputError
from egodepth.textfile import read_text

SPLITS = ("train", "val")


def load_image(path: str | Path) -> Tensor:
    """An 8-bit image file -> float32 RGB [3,H,W] in [0,1]: pixel value v becomes v / 255.

    The one place where uint8 becomes float, so nothing downstream rescales twice
    (SfmLearner-Pytorch #134); tests/data pin 255 -> 1.0 and 128 -> 128/255.
    """
    path = Path(path)
    try:
        with Image.open(path) as img:
            arr = np.asarray(img.convert("RGB"), dtype=np.uint8)
    except (OSError, SyntaxError, ValueError) as exc:
        raise InputError(f"{path}: not a readable image ({exc.__class__.__name__})") from None
    return torch.from_numpy(arr.copy()).permute(2, 0, 1).float().div_(255.0)


def load_mask(path: str | Path) -> Tensor:
    """A 0/255 mask image -> float32 [1,H,W] of 0 / 1."""
    path = Path(path)
    try:
        with Image.open(path) as img:
            arr = np.asarray(img.convert("L"), dtype=np.uint8)
    except (OSError, SyntaxError, ValueError) as exc:
        raise InputError(f"{path}: not a readable mask image ({exc.__class__.__name__})") from None
    return torch.from_numpy((arr >= 128).astype(np.float32))[None]


def load_depth(path: str | Path) -> Tensor:
    """A prepared depth map (.npy, HxW metres, 0 = unknown) -> float32 [1,H,W]."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: depth map missing (its sequence has a depth/ folder)")
    try:
        arr = np.load(path)
    except (OSError, ValueError) as exc:  # truncated, pickled, not .npy at all
        raise InputError(f"{path}: not a readable depth map ({exc.__class__.__name__})") from None
    if not isinstance(arr, np.ndarray) or arr.ndim != 2:  # an .npz archive is not an array
        shape = getattr(arr, "shape", "an .npz archive")
        raise InputError(f"{path}: expected an HxW depth map, got {shape}")
    return torch.from_numpy(arr)[None].float()


@dataclass
class _Sequence:
    folder: Path
    frames: int
    K: np.ndarray  # [3,3]
    poses: np.ndarray | None  # [N,4,4] T_world_from_cam
    has_depth: bool
    has_motion: bool


def _read_sequence(root: Path, name: str) -> _Sequence:
    folder = root / name
    done = folder / ".done"
    if not done.is_file():
        raise InputError(f"{folder}: sequence not prepared (no .done); rerun egodepth prepare")
    try:
        frames = int(json.loads(done.read_text())["frames"])
    except (ValueError, KeyError, TypeError):
        frames = len(list(folder.glob("[0-9]*.png")))
    cam = folder / "cam.txt"
    try:
        K = np.loadtxt(cam, dtype=np.float64).reshape(3, 3)
    except (OSError, ValueError):
        raise InputError(f"{cam}: expected 3 lines of 3 numbers (intrinsics)") from None
    poses = None
    if (folder / "poses.txt").is_file():
        from egodepth.data.kitti_odometry import read_poses

        poses = read_poses(folder / "poses.txt")
        if len(poses) != frames:
            raise InputError(f"{folder / 'poses.txt'}: {len(poses)} poses, expected {frames}")
    return _Sequence(
        folder=folder,
        frames=frames,
        K=K,
        poses=poses,
        has_depth=(folder / "depth").is_dir(),
        has_motion=(folder / "motion").is_dir(),
    )


def read_split(split_file: Path) -> list[tuple[str, int, int]]:
    """(sequence, frame, line number) of each entry of a prepared train.txt / val.txt;
    InputError naming the file and line of a malformed one."""
    entries = []
    text = read_text(split_file, "'<sequence> <frame>' lines from egodepth prepare")
    for lineno, line in enumerate(text.splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 2 or not parts[1].isdigit():
            raise InputError(f"{split_file}:{lineno}: expected '<sequence> <frame>'")
        entries.append((parts[0], int(parts[1]), lineno))
    return entries


class SnippetDataset(Dataset):
    """Snippets (t-r .. t+r) around the targets listed in `<root>/<split>.txt`.

    Sample i is a dict keyed by egodepth.data.batch.Batch field names:
      tgt [3,H,W], srcs [S,3,H,W] (t-1, t+1 or t-2, t-1, t+1, t+2: time order without t,
      S = snippet_length - 1), K [3,3], and where the prepared
      data have them:
      gt_depth [1,H,W] (metres, 0 = none), gt_T_src_from_tgt [S,4,4] =
      inv(T_world_from_src) @ T_world_from_tgt, moving_mask [1,H,W] (0/1).
    Images are float32 in [0,1]. Frames of another size than (height, width) are resized
    with K scaled to match. augment: an AugmentConfig (None = no augmentation); its random
    draw is the same for every frame of a snippet and comes from (seed, index, torch's RNG),
    so it differs between epochs and DataLoader workers yet follows torch.manual_seed.
    """

    def __init__(
        self,
        root: str | Path,
        split: str = "train",
        *,
        height: int,
        width: int,
        snippet_length: int = 3,
        augment=None,
        seed: int = 0,
    ):
        if split not in SPLITS:
            raise ValueError(f"split: expected one of {SPLITS}, got {split!r}")
        if snippet_length not in (3, 5):
            raise ValueError(f"snippet_length: expected 3 or 5, got {snippet_length!r}")
        if height < 2 or width < 2:
            raise ValueError(f"height, width: expected >= 2, got {width}x{height} (WIDTHxHEIGHT)")
        self.root = Path(root)
        split_file = self.root / f"{split}.txt"
        if not self.root.is_dir() or not split_file.is_file():
            raise InputError(
                f"{self.root}: not a prepared folder (expected {split}.txt written by "
                "egodepth prepare)"
            )
        self.height, self.width = int(height), int(width)
        self.snippet_length = snippet_length
        self.radius = snippet_length // 2
        self.augment = augment
        self.seed = int(seed)
        self.sequences: dict[str, _Sequence] = {}
        self.samples: list[tuple[str, int]] = []
        for name, t, lineno in read_split(split_file):
            if name not in self.sequences:
                self.sequences[name] = _read_sequence(self.root, name)
            frames, r = self.sequences[name].frames, self.radius
            if not r <= t < frames - r:  # a list edited by hand, or from another prepare
                raise InputError(
                    f"{split_file}:{lineno}: target {t} of {name} needs frames {t - r}..{t + r} "
                    f"for a {snippet_length}-frame snippet, the sequence has 0..{frames - 1} "
                    f"(expected a target in {r}..{frames - 1 - r})"
                )
            self.samples.append((name, t))

    def __len__(self) -> int:
        return len(self.samples)

    def offsets(self) -> list[int]:
        """Source offsets in time order without 0: [-1, 1] or [-2, -1, 1, 2]."""
        return [o for o in range(-self.radius, self.radius + 1) if o != 0]

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        name, t = self.samples[index]
        seq = self.sequences[name]
        offsets = self.offsets()
        draw = None
        if self.augment is not None:
            draw = int(torch.randint(0, 2**31 - 1, ()).item())
        frame_ids = [t] + [t + o for o in offsets]
        images = torch.stack([load_image(seq.folder / f"{i:06d}.png") for i in frame_ids])
        K = torch.from_numpy(seq.K).float()
        depth = motion = poses = None
        if seq.has_depth:
            depth = load_depth(seq.folder / "depth" / f"{t:06d}.npy")
        if seq.has_motion:
            motion = load_mask(seq.folder / "motion" / f"{t:06d}.png")
        if seq.poses is not None:
            T_w_tgt = seq.poses[t]
            rel = [np.linalg.solve(seq.poses[t + o], T_w_tgt) for o in offsets]
            poses = torch.from_numpy(np.stack(rel)).float()

        images, K, (depth, motion) = transforms.resize(
            images, K, (self.height, self.width), nearest=(depth, motion)
        )
        if self.augment is not None and self.augment.yaw_rate_deg > 0:
            rate = np.random.default_rng([self.seed, index, draw, 2]).uniform(-1.0, 1.0)
            angles = [float(np.radians(rate * self.augment.yaw_rate_deg)) * o for o in offsets]
            images, poses = transforms.rotate_sources(images, K, angles, poses=poses)
        if self.augment is not None:
            rng = np.random.default_rng([self.seed, index, draw])
            params = transforms.sample_params(
                self.height,
                self.width,
                rng,
                scale_crop=self.augment.scale_crop,
                flip=self.augment.flip,
                color_jitter=self.augment.color_jitter,
            )
            images, K, depth, motion, poses = transforms.apply(
                params, images, K, depth=depth, motion=motion, poses=poses
            )
        sample = {"tgt": images[0], "srcs": images[1:], "K": K}
        if depth is not None:
            sample["gt_depth"] = depth
        if poses is not None:
            sample["gt_T_src_from_tgt"] = poses
        if motion is not None:
            sample["moving_mask"] = motion
        return sample


def build_dataset(cfg, split: str) -> SnippetDataset:
    """The dataset of a Config (cfg.data.root, height, width, snippet_length, augment).

    Augmentation applies to the train split only.
    """
    d = cfg.data
    return SnippetDataset(
        d.root,
        split,
        height=d.height,
        width=d.width,
        snippet_length=d.snippet_length,
        augment=d.augment if split == "train" else None,
        seed=cfg.train.seed,
    )
