"""Where a checkpoint's disparity level sits in DispNet's sigmoid (docs/learning.md, section 34)

  .venv/bin/python studies/learning/disparity_level.py CHECKPOINT IMAGE_DIR [--every 10]
  .venv/bin/python studies/learning/disparity_level.py --fresh PRESET IMAGE_DIR \
      [--seed 0] [key=value]

DispNet's disparity is alpha sigmoid + beta (10 and 0.01). Under loss.normalize_depth no
loss term sees the map's overall level, so where it sits is the network's start and drift,
and the nearest pixels of a scene, at about twice the mean, reach the cap first. Runs the
checkpoint's DispNet, at its own input size, on every --every-th PNG of IMAGE_DIR (a held-out
drive's image_02/data) and prints JSON: the sigmoid's value of the mean disparity and of
the geometric mean (DispNet's activation inverted: (disp - beta) / alpha if linear), the
largest disparity of each image over its mean, and the fractions of pixels within 1 % of
the cap and of the floor (eval-depth's collapse detectors). With --fresh the first argument
is a preset, and its DispNet is scored as training would start it (seed --seed).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import torch

from egodepth.config import load_config, preset_path
from egodepth.evaluation.motion import cap_fraction, floor_fraction
from egodepth.inference import load_image, load_networks, predict
from egodepth.models import build_disp_net


def level(disp: torch.Tensor, alpha: float, beta: float, activation: str,
          floor: float) -> dict:
    """disp [B,1,H,W] -> the level figures, averaged over the images; the sigmoid's value of
    a disparity inverts DispNet's activation (linear or log); floor: DispNet.floor_level()."""
    def sigmoid_of(d: torch.Tensor) -> float:
        if activation == "log":
            return float((torch.log(d / beta) / math.log((alpha + beta) / beta)).mean())
        return float(((d - beta) / alpha).mean())

    mean = disp.mean((1, 2, 3))
    geometric = disp.log().mean((1, 2, 3)).exp()
    return {
        "sigmoid_mean": round(sigmoid_of(mean), 3),
        "sigmoid_of_geometric_mean": round(sigmoid_of(geometric), 3),
        "largest_over_mean": round(float((disp.amax((1, 2, 3)) / mean).mean()), 2),
        "at_cap": round(cap_fraction(disp.numpy(), alpha + beta), 4),
        "at_floor": round(floor_fraction(disp.numpy(), floor), 4),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", help="a checkpoint, or with --fresh a preset")
    ap.add_argument("images", type=Path)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--fresh", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--largest", type=int, default=0, metavar="N",
                    help="also list the N frames on which DispNet's deepest encoder stage "
                         "answers most strongly (section 38's trigger frames)")
    ap.add_argument("overrides", nargs="*", metavar="key=value")
    a = ap.parse_intermixed_args()
    if a.fresh:
        cfg = load_config(preset_path(a.checkpoint), a.overrides)
        torch.manual_seed(a.seed)
        disp_net = build_disp_net(cfg).eval()
    else:
        disp_net, _, cfg = load_networks(a.checkpoint)
    paths = sorted(a.images.glob("*.png"))[:: a.every]
    if not paths:
        raise SystemExit(f"{a.images}: no PNG frames")
    images = torch.stack([load_image(p, cfg.data.height, cfg.data.width)[0] for p in paths])
    deepest: list[torch.Tensor] = []  # per image, the largest activation of the last stage
    disp_net.encoder[-1].register_forward_hook(
        lambda _m, _i, o: deepest.append(o.detach().flatten(1).abs().amax(1)))
    with torch.no_grad():
        depth, _ = predict(disp_net, images)
    floor = disp_net.floor_level()
    out = level(1.0 / depth, disp_net.alpha, disp_net.beta, "linear", floor)
    print(json.dumps({"frames": len(paths), **out}))
    if a.largest:
        act = torch.cat(deepest)
        print(json.dumps({"deepest_encoder_activation_median": round(float(act.median()), 3)}))
        for i in act.argsort(descending=True)[: a.largest].tolist():
            print(json.dumps({"frame": paths[i].name, "deepest_encoder_activation":
                              round(float(act[i]), 3), "at_floor": round(
                                  floor_fraction((1.0 / depth[i]).numpy(), floor), 4)}))


if __name__ == "__main__":
    main()
