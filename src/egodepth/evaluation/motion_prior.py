"""A kinematic prior on the sideways motion: the camera moves along its heading on an arc.

Why: on worlds whose drives curve gently, what is left of the snippet ATE after test-time
refinement is sideways translation (docs/learning.md, section 18). The true sideways step of
a car's camera is a fraction of a pixel (half a 0.5-degree turn over a 1 m step is 4 mm,
0.05 px at 10 m at 208x64), so the photometric loss can hardly pin it and PoseNet's tx is
mostly noise, even of the wrong sign. Planar circular motion fixes it from the rotation: a
camera that moves tangentially to an arc and turns by an angle theta between two frames has
moved in the direction theta / 2 off its optical axis, i.e. tx = tz * tan(ry / 2) (the
constraint behind Scaramuzza et al.'s 1-point RANSAC for on-road vehicles, 2009). It holds
for T_{a from b} and T_{b from a} alike, and for any gap between frames along one arc.

It is an approximation: a camera mounted ahead of the rear axle also swings into the turn
(about 1 m x theta, which needs the metric scale a monocular prediction lacks), and body
roll moves it sideways a little. It is off unless asked (eval-pose --motion-prior circular),
and metrics.json and table.md say when it was applied; the paper's protocol scores the raw
output.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from egodepth.evaluation.pose import chain_relative


def circular_steps(T: np.ndarray) -> np.ndarray:
    """[N,4,4] relative motions -> the same with tx = tz * tan(ry / 2), ry the turn of the
    optical axis about the camera's y (down) axis, atan2(R[0,2], R[2,2]); the rest unchanged."""
    T = np.array(T, dtype=np.float64)
    ry = np.arctan2(T[:, 0, 2], T[:, 2, 2])
    T[:, 0, 3] = T[:, 2, 3] * np.tan(ry / 2)
    return T


def apply_circular_motion(snippets: Mapping[int, np.ndarray]) -> dict[int, np.ndarray]:
    """Snippets (first frame -> [n,4,4] T_first_from_k) with each consecutive step
    T_{k from k+1} replaced by `circular_steps` of it and the snippet chained again."""
    out = {}
    for first, P in snippets.items():
        P = np.asarray(P, dtype=np.float64)
        out[first] = P[0] @ chain_relative(circular_steps(np.linalg.inv(P[:-1]) @ P[1:]))
    return out
