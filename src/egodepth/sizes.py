"""`--size WIDTHxHEIGHT`, the one size convention of every command (synth, prepare).

Image tools and the KITTI literature say 416x128 (width first), and so did `synth`;
`prepare` used to read HEIGHTxWIDTH, so an old command line may arrive in the other
order. The parser cannot tell 128x416 from a genuine portrait frame; the commands check
the orientation against what they know (the KITTI rig for synth, the source frames for
prepare) and name the expected order when the two disagree. Library functions keep their
documented tuples: `synthesize(size=(W, H))`, `prepare_*(size=(H, W))` like tensors.
"""

from __future__ import annotations

import re

from egodepth.errors import InputError

HELP = "WIDTHxHEIGHT in pixels, width first as image tools write it"


def parse_size(text: str, *, minimum: int = 2, option: str = "--size") -> tuple[int, int]:
    """`416x128` -> (416, 128) = (width, height); InputError naming `option` otherwise."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise InputError(f"{option} {text!r}: expected WIDTHxHEIGHT, e.g. 416x128")
    w, h = int(m.group(1)), int(m.group(2))
    if w < minimum or h < minimum:
        raise InputError(f"{option} {text!r}: expected WIDTHxHEIGHT, both >= {minimum}")
    return w, h


def _shape(w: int, h: int) -> str:
    return "landscape" if w > h else "portrait" if h > w else "square"


def check_orientation(w: int, h: int, src_w: int, src_h: int, source: str,
                      option: str = "--size") -> None:
    """InputError when a w x h output would be portrait for a landscape source or the other
    way round: resizing across orientations stretches pixels several times over, so such a
    value is a size typed in the other order."""
    if (w - h) * (src_w - src_h) < 0:
        raise InputError(
            f"{option} {w}x{h}: expected WIDTHxHEIGHT; that is {_shape(w, h)}, but {source}: "
            f"{src_w}x{src_h}, {_shape(src_w, src_h)}. Did you mean {h}x{w}?"
        )
