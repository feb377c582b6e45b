"""A tiny in-memory snippet dataset for trainer tests (no prepared folder needed).

The scene is a random texture seen by a camera translating sideways: the sources are the
target shifted by +-`shift` pixels, so `gt_T_src_from_tgt` and a constant `gt_depth` are
consistent with the pixels. With `augment` on, each sample draws a brightness factor from
the global torch RNG, which makes the RNG part of what an exact resume must restore.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from torch.utils.data import Dataset

from egodepth.config import Config, load_config


class TinySnippets(Dataset):
    def __init__(
        self, n: int, height: int, width: int, *, seed: int = 0, augment: bool = True
    ) -> None:
        self.n, self.h, self.w, self.seed, self.augment = n, height, width, seed, augment

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        g = torch.Generator().manual_seed(self.seed * 1000 + i)
        shift, depth, f = 2, 10.0, float(self.w)
        tex = torch.rand(3, self.h // 4 + 1, (self.w + 2 * shift) // 4 + 1, generator=g)
        tex = torch.nn.functional.interpolate(
            tex[None], size=(self.h, self.w + 2 * shift), mode="bilinear"
        )[0]
        tgt = tex[:, :, shift : shift + self.w]
        srcs = torch.stack([tex[:, :, 0 : self.w], tex[:, :, 2 * shift : 2 * shift + self.w]])
        if self.augment:
            b = 0.8 + 0.4 * torch.rand(())  # global RNG on purpose (see module docstring)
            tgt, srcs = (tgt * b).clamp(0, 1), (srcs * b).clamp(0, 1)
        K = torch.tensor([[f, 0, self.w / 2], [0, f, self.h / 2], [0, 0, 1.0]])
        T = torch.eye(4).repeat(2, 1, 1)
        # source t-1 sees the texture shifted right: camera at -x relative to the target
        T[0, 0, 3], T[1, 0, 3] = shift * depth / f, -shift * depth / f
        return {
            "tgt": tgt.contiguous(),
            "srcs": srcs.contiguous(),
            "K": K,
            "gt_depth": torch.full((1, self.h, self.w), depth),
            "gt_T_src_from_tgt": T,
        }


# tiny networks and inputs, one process, no periodic validation or checkpoints; also
# usable on the command line (`egodepth train ... *TINY`)
TINY = [
    "model.width=0.25",
    "data.height=32",
    "data.width=96",
    "data.snippet_length=3",
    "data.num_workers=0",
    "optim.batch_size=2",
    "train.max_steps=3",
    "train.val_every=0",
    "train.val_batches=1",
    "train.log_every=1",
    "train.image_every=2",
    "train.checkpoint_every=0",
    "train.device=cpu",
]


def tiny_config(variant: str = "bf_attention", *overrides: str) -> Config:
    return load_config(None, [f"variant={variant}", *TINY, "data.root=unused", *overrides])


def write_prepared(root: Path, frames: int = 8, *, depth: bool = True) -> Path:
    """A prepared folder (the format of `egodepth.data`) with one sequence of `frames`
    random 32x96 frames, constant ground-truth depth and a train.txt of every target with
    both neighbours (frames - 2 snippets of 3 frames); no val.txt. Returns `root`."""
    seq = root / "seq_02"
    (seq / "depth").mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(frames):
        Image.fromarray(rng.integers(0, 256, (32, 96, 3), dtype=np.uint8)).save(
            seq / f"{i:06d}.png"
        )
        if depth:
            np.save(seq / "depth" / f"{i:06d}.npy", np.full((32, 96), 10.0, np.float32))
    (seq / "cam.txt").write_text("96 0 48\n0 96 16\n0 0 1\n")
    (seq / ".done").write_text(json.dumps({"frames": frames, "size": [32, 96]}) + "\n")
    (root / "train.txt").write_text("".join(f"seq_02 {t}\n" for t in range(1, frames - 1)))
    return root


def fake_datasets(n_train: int = 6, n_val: int = 4, augment: bool = True):
    def build(cfg: Config):
        h, w = cfg.data.height, cfg.data.width
        return (
            TinySnippets(n_train, h, w, seed=cfg.train.seed, augment=augment),
            TinySnippets(n_val, h, w, seed=cfg.train.seed + 99, augment=False),
        )

    return build
