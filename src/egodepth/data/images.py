"""Frames as 8-bit RGB, by the file's real bit depth.

Pillow's `convert("RGB")` clips a 16-bit greyscale frame (modes I;16*, and I for 16-bit PNGs)
at 255 instead of scaling it, so such a frame came out all white; prepare and infer both
read frames through `rgb8`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from egodepth.errors import InputError

# modes whose values run to 65535 (Pillow opens a 16-bit greyscale PNG as I;16 or I)
_SIXTEEN_BIT = ("I;16", "I;16L", "I;16B", "I;16N", "I")


def rgb8(img: Image.Image, path: str | Path) -> Image.Image:
    """`img` as an 8-bit RGB image: 16-bit greyscale scaled by 255/65535, palette, alpha
    and 8-bit modes as Pillow converts them; InputError naming `path` for float frames or
    values past 16 bits."""
    if img.mode in _SIXTEEN_BIT:
        values = np.asarray(img)
        if values.size and (values.min() < 0 or values.max() > 65535):
            raise InputError(f"{path}: {img.mode} pixel values outside 0..65535 (expected an "
                             "8- or 16-bit image)")
        grey = np.round(values.astype(np.float64) * (255.0 / 65535.0)).astype(np.uint8)
        return Image.fromarray(grey, mode="L").convert("RGB")
    if img.mode == "F":
        raise InputError(f"{path}: a floating-point image (expected an 8- or 16-bit frame)")
    return img.convert("RGB")
