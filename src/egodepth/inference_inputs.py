"""The inputs of `infer`: one image, a list of images, a folder of images (numbers in names
compared as numbers) or a video, as frames resized to the network's size.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from egodepth.errors import InputError, exception_detail

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".tif", ".tiff", ".webp")
VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".gif")


@dataclass
class Frame:
    """One input frame, resized for the network."""

    name: str  # output file stem
    image: Tensor  # [3,H,W] float32 RGB in [0,1] at the network resolution
    source: str  # the file it came from
    size: tuple[int, int]  # (width, height) of the original image
    timestamp: float  # frame index, or seconds for a video with a known frame rate


@dataclass
class FrameSource:
    """Where frames come from: an iterator, its length if known, and whether it is ordered."""

    frames: Iterator[Frame]
    count: int | None
    is_sequence: bool
    # what Frame.timestamp is: "seconds from PATH", "seconds at the video's N fps", ...
    timestamps: str = "frame index"
    warnings: list[str] = field(default_factory=list)


def _natural_key(path: Path) -> list:
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", path.name)]


def _to_tensor(img, height: int, width: int, source: str | Path = "frame") -> Tensor:
    """PIL image -> [3,H,W] float32 in [0,1] at the network size (bilinear, antialiased);
    16-bit greyscale by its real bit depth (`data.images.rgb8`)."""
    from PIL import Image

    from egodepth.data.images import rgb8

    img = rgb8(img, source)
    if img.size != (width, height):
        img = img.resize((width, height), Image.Resampling.BILINEAR)
    arr = np.asarray(img, dtype=np.float32) / 255.0
    return torch.from_numpy(arr).permute(2, 0, 1).contiguous()


def load_image(path: str | Path, height: int, width: int) -> tuple[Tensor, tuple[int, int]]:
    """(image [3,height,width] float32 in [0,1], original (width, height)); InputError if bad."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    try:
        with Image.open(path) as img:
            img.load()
            return _to_tensor(img, height, width, path), img.size
    except FileNotFoundError:
        raise InputError(f"{path}: image not found") from None
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable image ({type(exc).__name__})") from None


def _image_frames(paths: list[Path], height: int, width: int,
                  stamps: np.ndarray | None = None) -> Iterator[Frame]:
    names = [p.stem for p in paths]
    if len(set(names)) != len(names):  # same stem in two folders: keep outputs apart
        names = [f"{i:06d}_{n}" for i, n in enumerate(names)]
    for i, (path, name) in enumerate(zip(paths, names, strict=True)):
        image, size = load_image(path, height, width)
        stamp = float(stamps[i]) if stamps is not None else float(i)
        yield Frame(name=name, image=image, source=str(path), size=size, timestamp=stamp)


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) from an image file's header; InputError naming it if unreadable."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            return img.size
    except FileNotFoundError:
        raise InputError(f"{path}: image not found") from None
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable image ({type(exc).__name__})") from None


def check_one_size(paths: Sequence[Path], why: str) -> tuple[int, int]:
    """The frames' one (width, height), read from the headers before any frame is decoded;
    InputError naming the first file of another size (issue #51: inputs that disagree)."""
    first = image_size(paths[0])
    for p in paths[1:]:
        size = image_size(p)
        if size != first:
            raise InputError(
                f"{p}: {size[0]}x{size[1]} among {first[0]}x{first[1]} frames ({paths[0].name} "
                f"is {first[0]}x{first[1]}); {why} needs frames of one size"
            )
    return first


TIMES_FILES = ("times.txt", "timestamps.txt")  # KITTI odometry's and KITTI raw's


def folder_times(folder: Path, count: int) -> tuple[np.ndarray | None, str, list[str]]:
    """(seconds [count] or None, what the stamps are, warnings) for a folder of frames.

    KITTI keeps its times beside the frames: odometry's sequences/NN/times.txt (seconds from
    the start) next to image_2/, raw's image_02/timestamps.txt (date and time) next to
    data/. Looked for in the folder, then in its parent; a file with another count of lines
    than there are frames is not theirs (warned), so the stamps are frame indices.
    """
    from egodepth.data.kitti_odometry import read_times
    from egodepth.data.kitti_raw import read_timestamps

    for where in (folder, folder.parent):
        for name in TIMES_FILES:
            path = where / name
            if not path.is_file():
                continue
            stamps = read_times(path) if name == "times.txt" else read_timestamps(path)
            if len(stamps) != count or not np.isfinite(stamps).all():
                return None, "frame index", [
                    f"{path}: {len(stamps)} finite times for {count} frames: not these "
                    "frames' times, so the TUM timestamps are frame indices"]
            return stamps, f"seconds from {path}", []
    return None, "frame index (no times.txt or timestamps.txt beside the frames)", []


def _gif_frames(path: Path, height: int, width: int) -> FrameSource:
    from PIL import Image, ImageSequence, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            count = getattr(img, "n_frames", 1)
            duration_ms = img.info.get("duration") or 0
            # Decode every frame once up front (cheap for a GIF): a truncated file fails
            # here, before any depth map is written, not after its first frames (#12).
            for frame in ImageSequence.Iterator(img):
                frame.load()
    except (UnidentifiedImageError, OSError, EOFError, ValueError) as exc:
        raise InputError(f"{path}: not a readable GIF ({exception_detail(exc)})") from None

    def frames() -> Iterator[Frame]:
        with Image.open(path) as img:
            for i, frame in enumerate(ImageSequence.Iterator(img)):
                stamp = i * duration_ms / 1000.0 if duration_ms else float(i)
                yield Frame(f"{i:06d}", _to_tensor(frame, height, width), str(path),
                            frame.size, stamp)

    what = (f"seconds at the GIF's {duration_ms} ms a frame" if duration_ms
            else "frame index (the GIF gives no frame duration)")
    return FrameSource(frames(), count, is_sequence=True, timestamps=what)


def _video_frames(path: Path, height: int, width: int) -> FrameSource:
    try:
        import imageio.v3 as iio
    except ImportError:
        raise InputError(
            f"{path}: reading video needs the optional dependency imageio[ffmpeg] "
            "(pip install 'egodepth[video]'), or extract the frames to a folder of images"
        ) from None
    from PIL import Image

    try:
        meta = iio.immeta(path)
    except Exception as exc:  # imageio raises plugin-specific errors
        raise InputError(f"{path}: not a readable video ({type(exc).__name__})") from None
    fps = meta.get("fps") or 0.0
    duration = meta.get("duration") or 0.0
    count = round(fps * duration) if fps and duration else None

    def frames() -> Iterator[Frame]:
        try:
            for i, arr in enumerate(iio.imiter(path)):
                img = Image.fromarray(np.asarray(arr)[..., :3])
                stamp = i / fps if fps else float(i)
                yield Frame(f"{i:06d}", _to_tensor(img, height, width), str(path), img.size,
                            stamp)
        except InputError:
            raise
        except Exception as exc:
            raise InputError(f"{path}: video decoding failed ({type(exc).__name__})") from None

    what = f"seconds at the video's {fps:g} fps" if fps else "frame index (no frame rate)"
    return FrameSource(frames(), count, is_sequence=True, timestamps=what)


def open_inputs(
    inputs: str | Path | Sequence[str | Path], *, height: int, width: int,
    one_size: str | None = None,
) -> FrameSource:
    """Frames from one image, a list of images, a folder of images or a video file.

    A folder's images are sorted by name with numbers compared as numbers; a folder or a
    video is a sequence, a list of image files is not (the caller may say otherwise). A
    folder's frames have one size (a sequence of one camera); a list's too where
    `one_size` says why (e.g. "a trajectory"), checked from the headers before any frame
    is read.
    """
    paths = [Path(inputs)] if isinstance(inputs, (str, Path)) else [Path(p) for p in inputs]
    if not paths:
        raise InputError("no input given: expected images, a folder or a video")
    for p in paths:
        if not p.exists():
            raise InputError(f"{p}: input not found")
    if len(paths) == 1 and paths[0].is_dir():
        folder = paths[0]
        images = sorted(
            (p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS),
            key=_natural_key,
        )
        if not images:
            raise InputError(
                f"{folder}: no images in folder (expected {', '.join(IMAGE_EXTENSIONS)})"
            )
        check_one_size(images, one_size or "a folder (one camera's sequence)")
        stamps, what, warnings = folder_times(folder, len(images))
        return FrameSource(_image_frames(images, height, width, stamps), len(images),
                           is_sequence=True, timestamps=what, warnings=warnings)
    if len(paths) == 1 and paths[0].suffix.lower() in VIDEO_EXTENSIONS:
        if paths[0].suffix.lower() == ".gif":
            return _gif_frames(paths[0], height, width)
        return _video_frames(paths[0], height, width)
    for p in paths:
        if p.is_dir():
            raise InputError(f"{p}: a folder among several inputs; give one folder or files")
        if p.suffix.lower() not in IMAGE_EXTENSIONS:
            raise InputError(
                f"{p}: not an image file (expected {', '.join(IMAGE_EXTENSIONS)})"
            )
    if one_size:
        check_one_size(paths, one_size)
    return FrameSource(_image_frames(paths, height, width), len(paths), is_sequence=False,
                       timestamps="frame index (a list of images)")


def _batched(frames: Iterable[Frame], n: int) -> Iterator[list[Frame]]:
    chunk: list[Frame] = []
    for f in frames:
        chunk.append(f)
        if len(chunk) == n:
            yield chunk
            chunk = []
    if chunk:
        yield chunk
