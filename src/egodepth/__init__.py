"""egodepth: self-supervised depth and ego-motion from monocular video.

Implements Sadek & Chidlovskii, "Self-Supervised Attention Learning for Depth and
Ego-motion Estimation": SfMLearner's DispNet + PoseNet trained by inverse warping, with
a backward-forward SE(3) consistency loss and attention gates in the DispNet decoder.
"""

__version__ = "0.1.0"
