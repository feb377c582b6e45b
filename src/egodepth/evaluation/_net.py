"""Running the networks for evaluation: images at the checkpoint's size, batched, no grad."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np


def load_image(path: Path, height: int, width: int) -> np.ndarray:
    """An image file -> float32 [3,height,width] RGB in [0,1] (`inference.load_image`, PIL
    bilinear like the training data)."""
    from egodepth.inference import load_image as load_tensor

    return load_tensor(path, height, width)[0].numpy()


def predict_depths(
    disp_net, paths: Sequence[Path], height: int, width: int, device, batch_size: int = 8,
    attention: bool = False,
) -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
    """Yield (depth [height,width] = 1 / finest disparity, finest alpha [h,w] or None)."""
    import torch

    for i in range(0, len(paths), batch_size):
        batch = np.stack([load_image(p, height, width) for p in paths[i : i + batch_size]])
        with torch.no_grad():
            out = disp_net(torch.from_numpy(batch).to(device))
        disp = out.disps[0][:, 0].float().cpu().numpy()
        alphas = getattr(out, "attention", None) or []
        alpha = alphas[0][:, 0].float().cpu().numpy() if attention and alphas else None
        for j in range(len(disp)):
            yield 1.0 / disp[j], (alpha[j] if alpha is not None else None)


def predict_middle_poses(
    pose_net, paths: Sequence[Path], height: int, width: int, snippet_length: int,
    rotation: str, device, batch_size: int = 8, progress: bool = True, refine=None,
) -> dict[int, dict[int, np.ndarray]]:
    """PoseNet on every middle frame t of a sequence: t -> {offset: T_{t+o from t} [4,4]}.

    Sources in time order without t (the Batch convention): offsets -h..-1, 1..h, h = L//2.
    Images are loaded through a sliding window, so memory does not grow with the sequence.
    refine: None, or (tgt, srcs, PoseOutput) -> pose vectors [B,S,D] that replace PoseNet's
    (`evaluation.refine.refine_poses` with the sequence's intrinsics).
    """
    import torch
    from tqdm import tqdm

    from egodepth.geometry import pose_vec_to_mat

    h = snippet_length // 2
    offsets = [o for o in range(-h, h + 1) if o != 0]
    middles = list(range(h, len(paths) - h))
    cache: dict[int, np.ndarray] = {}
    out: dict[int, dict[int, np.ndarray]] = {}
    bar = tqdm(total=len(middles), desc="poses", disable=not progress, leave=False)
    for i in range(0, len(middles), batch_size):
        mids = middles[i : i + batch_size]
        for k in [k for k in cache if k < mids[0] - h]:
            del cache[k]
        for k in range(mids[0] - h, mids[-1] + h + 1):
            if k not in cache:
                cache[k] = load_image(paths[k], height, width)
        tgt = np.stack([cache[t] for t in mids])
        srcs = np.stack([np.stack([cache[t + o] for o in offsets]) for t in mids])
        tgt_t, srcs_t = torch.from_numpy(tgt).to(device), torch.from_numpy(srcs).to(device)
        with torch.no_grad():  # ExpNet's masks only where refinement weights L_p with them
            res = pose_net(tgt_t, srcs_t, with_masks=refine is not None)
        vec = res.pose_vec if refine is None else refine(tgt_t, srcs_t, res)
        T = pose_vec_to_mat(vec.detach().double().cpu(), rotation).numpy()
        for b, t in enumerate(mids):
            out[t] = {o: T[b, s] for s, o in enumerate(offsets)}
        bar.update(len(mids))
    bar.close()
    return out
