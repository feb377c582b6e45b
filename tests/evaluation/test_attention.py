import numpy as np
import pytest

from egodepth.evaluation.attention import attention_motion_auc, roc_auc


def test_roc_auc_hand_computed():
    # positives 0.8, 0.4; negatives 0.5, 0.1: pairs won (0.8>0.5, 0.8>0.1, 0.4>0.1) = 3/4
    assert roc_auc([0.8, 0.4, 0.5, 0.1], [1, 1, 0, 0]) == pytest.approx(0.75)
    assert roc_auc([0.5, 0.5], [1, 0]) == pytest.approx(0.5)  # tie counts one half
    assert np.isnan(roc_auc([0.1, 0.2], [0, 0]))


def test_roc_auc_matches_pairwise_definition():
    rng = np.random.default_rng(0)
    s = rng.integers(0, 5, 60).astype(float)
    y = rng.random(60) < 0.3
    pos, neg = s[y], s[~y]
    brute = np.mean((pos[:, None] > neg[None]) + 0.5 * (pos[:, None] == neg[None]))
    assert roc_auc(s, y) == pytest.approx(brute)


def test_attention_singles_out_moving_pixels():
    moving = np.zeros((8, 8), bool)
    moving[2:4, 2:4] = True
    alpha = np.where(moving, 0.1, 0.9)
    r = attention_motion_auc([alpha], [moving])
    assert r["auc"] == 1.0 and r["mean_alpha_moving"] == pytest.approx(0.1)
    assert r["mean_alpha_static"] == pytest.approx(0.9) and r["n_moving"] == 4
    # an alpha map at half resolution: the mask is resized to it
    r = attention_motion_auc([alpha[::2, ::2]], [moving])
    assert r["auc"] == 1.0 and r["n_moving"] == 1
    assert attention_motion_auc([1 - alpha], [moving])["auc"] == 0.0
