"""The attention claim as a number: does 1 - alpha single out moving-object pixels?

The paper (Section III, Fig. 2) shows attention maps only as pictures. On synthetic worlds
the moving-object masks are known, so the claim becomes a ROC AUC: the probability that a
random moving pixel gets a higher score 1 - alpha than a random static pixel (ties count
one half). Computed by ranking (Mann-Whitney U), which is the exact AUC.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.stats import rankdata


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Exact ROC AUC of scores [M] for binary labels [M] (1 = positive), ties = 1/2."""
    scores = np.asarray(scores, dtype=np.float64).ravel()
    labels = np.asarray(labels).astype(bool).ravel()
    if scores.shape != labels.shape:
        raise ValueError(
            f"scores, labels: expected the same size, got {scores.shape}, {labels.shape}"
        )
    n_pos = int(labels.sum())
    n_neg = labels.size - n_pos
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = rankdata(scores)  # average ranks for ties
    u = ranks[labels].sum() - n_pos * (n_pos + 1) / 2.0
    return float(u / (n_pos * n_neg))


def _resize_nearest(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize of a mask [H,W] to shape (h, w) (pixel centres)."""
    H, W = mask.shape
    rows = np.minimum(((np.arange(shape[0]) + 0.5) * H / shape[0]).astype(int), H - 1)
    cols = np.minimum(((np.arange(shape[1]) + 0.5) * W / shape[1]).astype(int), W - 1)
    return mask[rows[:, None], cols[None, :]]


def attention_motion_auc(
    alphas: Sequence[np.ndarray], moving: Sequence[np.ndarray]
) -> dict[str, float]:
    """alphas: list of [h,w] attention maps in [0,1]; moving: list of bool [H,W] masks of
    the same frames (resized to each alpha map by nearest neighbour).

    Returns dict(auc, mean_alpha_moving, mean_alpha_static, n_moving, n_static), pooled
    over all pixels of all frames; auc is NaN if one class is absent.
    """
    if len(alphas) != len(moving) or not alphas:
        raise ValueError("alphas, moving: expected two non-empty lists of the same length")
    a_all, m_all = [], []
    for a, m in zip(alphas, moving, strict=True):
        a = np.asarray(a, dtype=np.float64)
        a = a.reshape(a.shape[-2:]) if a.ndim > 2 else a
        m = np.asarray(m).astype(bool)
        m = m.reshape(m.shape[-2:]) if m.ndim > 2 else m
        if m.shape != a.shape:
            m = _resize_nearest(m, a.shape)
        a_all.append(a.ravel())
        m_all.append(m.ravel())
    a = np.concatenate(a_all)
    m = np.concatenate(m_all)
    return {
        "auc": roc_auc(1.0 - a, m),
        "mean_alpha_moving": float(a[m].mean()) if m.any() else float("nan"),
        "mean_alpha_static": float(a[~m].mean()) if (~m).any() else float("nan"),
        "n_moving": int(m.sum()),
        "n_static": int((~m).sum()),
    }
