"""Does a trained PoseNet measure a turn? Its answer to an extra turn added to real snippets.

  .venv/bin/python studies/learning/yaw_response.py CHECKPOINT PREPARED \
      [--split train] [--snippets 40]

Every source of evenly spaced snippets of PREPARED is re-rendered as if the camera had turned
at an extra rate r (degrees a frame; `data.transforms.rotate_sources`, the extra-turn
augmentation's homography), for r in +-0.75 and +-1.5. Prints, per source slot, the gain of
the change of PoseNet's yaw on the added angle r x offset (1 = it follows the extra turn
fully), and the mean yaw PoseNet gives the unaltered snippets against the truth. A gain near 1
with a held-out yaw that is still off (eval-pose) says PoseNet measures changes of turn but
adds a place-dependent offset of its own (docs/learning.md, section 11). With --band-only
the sources keep their content and only the band the turn pads at the image's edge (border
padding repeats the edge column) is put in: a gain there means PoseNet reads the turn off the
padding, a shortcut the augmentation offers, not off the motion (section 19). For a held-out
drive, prepare it as the validation split (`egodepth prepare kitti-raw ... --test-scenes none
--val-fraction 0 --val-sequences DRIVE`) and pass --split val (docs/learning.md, section 13).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from egodepth.checkpoint import load_models
from egodepth.data import transforms
from egodepth.data.dataset import SnippetDataset
from egodepth.evaluation.motion import motion_vectors

RATES_DEG = (-1.5, -0.75, 0.75, 1.5)


def yaw_deg(T: torch.Tensor) -> torch.Tensor:
    """Yaw of T [B,S,4,4] in degrees, as eval-pose's motion table measures it."""
    yaw = motion_vectors(T.flatten(0, 1).double().numpy())[:, 3]
    return torch.from_numpy(np.degrees(yaw)).view(T.shape[:2])


def padded_band(srcs: torch.Tensor, samples: list[dict], angles: list[float]) -> torch.Tensor:
    """[B,S,1,H,W] True where turning source s by angles[s] samples outside the image (the
    band border padding fills), found by turning an image of ones with zero padding."""
    from egodepth.geometry import inverse_warp

    bands = []
    for sample in samples:
        h, w = srcs.shape[-2:]
        ones = torch.ones(1, 3, h, w)
        per_slot = []
        for angle in angles:
            R = transforms.yaw_matrix(angle)
            seen, _ = inverse_warp(ones, torch.ones(1, 1, h, w), R.T[None], sample["K"][None])
            per_slot.append(seen[0, :1] < 0.5)
        bands.append(torch.stack(per_slot))
    return torch.stack(bands)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("prepared")
    ap.add_argument("--split", default="train")
    ap.add_argument("--snippets", type=int, default=40)
    ap.add_argument("--band-only", action="store_true",
                    help="only the padded edge band of each turn, the content unmoved")
    args = ap.parse_args()

    _, pose_net, cfg = load_models(args.checkpoint)
    ds = SnippetDataset(args.prepared, args.split, height=cfg.data.height,
                        width=cfg.data.width, snippet_length=cfg.data.snippet_length)
    picks = np.linspace(0, len(ds) - 1, args.snippets).astype(int)
    samples = [ds[int(i)] for i in picks]
    tgt = torch.stack([s["tgt"] for s in samples])
    srcs = torch.stack([s["srcs"] for s in samples])
    half = cfg.data.snippet_length // 2
    offsets = [o for o in range(-half, half + 1) if o != 0]

    def predicted_yaw(sources: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            out = pose_net(tgt, sources, with_masks=False)
        return yaw_deg(out.T_src_from_tgt(cfg.model.rotation))

    base = predicted_yaw(srcs)
    gains = []
    for rate in RATES_DEG:
        angles = [float(np.radians(rate * o)) for o in offsets]
        turned = torch.stack([
            transforms.rotate_sources(torch.cat([t[None], s]), sample["K"], angles)[0][1:]
            for t, s, sample in zip(tgt, srcs, samples, strict=True)
        ])
        if args.band_only:
            turned = torch.where(padded_band(srcs, samples, angles), turned, srcs)
        change = (predicted_yaw(turned) - base).mean(0)
        gains.append([float(change[j]) / (rate * o) for j, o in enumerate(offsets)])
    gain = np.mean(gains, 0)
    print(f"{args.checkpoint}: {len(samples)} {args.split} snippets, offsets {offsets}")
    print("gain on an extra turn, per slot:", " / ".join(f"{g:.2f}" for g in gain))
    if "gt_T_src_from_tgt" in samples[0]:
        true = yaw_deg(torch.stack([s["gt_T_src_from_tgt"] for s in samples]))
        print("mean yaw, predicted / true, per slot:",
              " / ".join(f"{p:+.2f}/{t:+.2f}" for p, t in zip(base.mean(0).tolist(),
                                                              true.mean(0).tolist(), strict=True)))


if __name__ == "__main__":
    main()
