"""The derotated read-out (eval-pose --pose-passes): N readings compound a gain g towards 1."""

import math

import pytest
import torch

from egodepth.evaluation.derotate import derotated_poses
from egodepth.geometry import pose_vec_to_mat, rotate_views
from egodepth.models.pose_net import PoseOutput

H, W = 20, 64
K = torch.tensor([[[0.58 * W, 0, W / 2 - 0.5], [0, 1.92 * H, H / 2 - 0.5], [0, 0, 1]]])


def _ramp():
    v, u = torch.meshgrid(torch.arange(H, dtype=torch.float32),
                          torch.arange(W, dtype=torch.float32), indexing="ij")
    return torch.stack([0.01 * u, 0.02 * v, 0.005 * (u + v)])[None]


class UnderReadingPoseNet(torch.nn.Module):
    """Reads each source's yaw from the horizontal shift of a ramp at the principal point and
    answers `gain` times it; its translation is (yaw read, 0, 1), so it shows which reading
    the translations come from."""

    rotation = "euler"

    def __init__(self, gain: float):
        super().__init__()
        self.gain = gain

    def forward(self, tgt, srcs, *, with_masks=True):
        c = slice(W // 2 - 1, W // 2 + 1)  # the two columns about cx = W/2 - 0.5
        shift = (srcs[:, :, 0, :, c].mean((-1, -2)) - tgt[:, None, 0, :, c].mean((-1, -2))) / 0.01
        yaw = self.gain * torch.atan(-shift / K[0, 0, 0])
        vec = torch.zeros(*yaw.shape, 6)
        vec[..., 0], vec[..., 2], vec[..., 4] = yaw, 1.0, yaw
        return PoseOutput(pose_vec=vec, exp_masks=None, rotation="euler")


@pytest.mark.parametrize("passes", [1, 2, 4])
def test_each_pass_reads_a_part_of_what_is_left(passes):
    turns = torch.tensor([[0.03, -0.02]])  # the sources' cameras turned by these yaws
    R = pose_vec_to_mat(torch.nn.functional.pad(turns[..., None], (4, 1)))[..., :3, :3]
    tgt = _ramp()
    srcs = rotate_views(tgt.expand(2, 3, H, W), R[0], K.expand(2, 3, 3))[None]
    net = UnderReadingPoseNet(gain=0.5)
    first = net(tgt, srcs).pose_vec
    torch.testing.assert_close(first[..., 4], 0.5 * turns, atol=2e-4, rtol=0)
    out = derotated_poses(net, tgt, srcs, K, first, passes=passes)
    torch.testing.assert_close(out[..., 4], (1 - 0.5**passes) * turns, atol=2e-4, rtol=0)
    torch.testing.assert_close(out[..., :3], first[..., :3])  # the first reading's translation
    torch.testing.assert_close(out[..., [3, 5]], torch.zeros(1, 2, 2), atol=1e-6, rtol=0)


def test_a_net_that_reads_the_whole_turn_needs_no_second_pass():
    turn = torch.tensor([[0.025]])
    R = pose_vec_to_mat(torch.nn.functional.pad(turn[..., None], (4, 1)))[..., :3, :3]
    tgt = _ramp()
    srcs = rotate_views(tgt, R[0], K)[None]
    net = UnderReadingPoseNet(gain=1.0)
    first = net(tgt, srcs).pose_vec
    out = derotated_poses(net, tgt, srcs, K, first, passes=3)
    torch.testing.assert_close(out, first, atol=2e-4, rtol=0)
    assert math.isclose(float(out[0, 0, 4]), 0.025, abs_tol=2e-4)
    with pytest.raises(ValueError, match="passes"):
        derotated_poses(net, tgt, srcs, K, first, passes=0)


def test_every_pass_passes_its_gradient_and_the_turned_view_is_a_given():
    """Training with loss.pose_passes: the composed yaw g t + g (t - g t) of a net with gain
    g has the gradient t + (1 - g) t in g when the view turned by the first reading is held
    fixed (detached) and both readings keep theirs."""
    turn = torch.tensor([[0.03]])
    R = pose_vec_to_mat(torch.nn.functional.pad(turn[..., None], (4, 1)))[..., :3, :3]
    tgt = _ramp()
    srcs = rotate_views(tgt, R[0], K)[None]
    net = UnderReadingPoseNet(gain=0.5)
    net.gain = torch.tensor(0.5, requires_grad=True)
    out = derotated_poses(net, tgt, srcs, K, net(tgt, srcs).pose_vec, passes=2)
    assert math.isclose(out[0, 0, 4].item(), 0.75 * 0.03, abs_tol=2e-4)
    (grad,) = torch.autograd.grad(out[0, 0, 4], net.gain)
    assert math.isclose(float(grad), (1 + 0.5) * 0.03, abs_tol=3e-4)


class TranslationReadingPoseNet(UnderReadingPoseNet):
    """Reads each view's yaw psi as UnderReadingPoseNet does (rotation: gain * psi) and its
    translation as a right one would: the sources' true translation t, seen from a camera
    turned to psi of a source whose true turn was `turn`, is R_y(psi) R_y(turn)^T t."""

    def __init__(self, gain: float, turn: float, t: torch.Tensor):
        super().__init__(gain)
        self.turn, self.t = turn, t

    def forward(self, tgt, srcs, *, with_masks=True):
        out = super().forward(tgt, srcs, with_masks=with_masks)
        psi = out.pose_vec[..., 4] / self.gain
        undo = _yaw(torch.full_like(psi, -self.turn))
        vec = out.pose_vec.clone()
        vec[..., :3] = (_yaw(psi) @ undo @ self.t[:, None])[..., 0]
        return PoseOutput(pose_vec=vec, exp_masks=None, rotation="euler")


def _yaw(angle):
    return pose_vec_to_mat(torch.nn.functional.pad(angle[..., None], (4, 1)))[..., :3, :3]

