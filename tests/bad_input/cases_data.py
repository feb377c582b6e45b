"""Bad inputs to synth and prepare (issue #12). CASES is collected by tests/test_bad_input.py.

Every setup builds a tiny KITTI tree or synthetic world in tmp_path (a few 78x24 frames, no
velodyne), so the whole table runs in seconds.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from bad_input.case import Call, Case

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "data"))
from kitti_fixtures import make_drive, make_odometry, write_image  # noqa: E402

DATE = "2011_09_26"
NOT_UTF8 = b"P_rect_02: 7.2e+02 \xe9\xff 0\n"  # Latin-1 / binary bytes


def _raw(tmp: Path, frames: int = 5) -> Path:
    root = tmp / "raw"
    make_drive(root, DATE, 1, frames=frames)
    return root


def _prepare_raw(root: Path, out: Path, *more: str) -> list[str]:
    return ["prepare", "kitti-raw", "--root", str(root), "--out", str(out), "--size", "39x12",
            *more]


def _prepared(tmp: Path) -> tuple[Path, Path]:
    """A raw root and an output already prepared from it at 39x12."""
    from egodepth.data.prepare import prepare_kitti_raw

    root = _raw(tmp)
    prepare_kitti_raw(root, tmp / "out", size=(12, 39), val_fraction=0.0)
    return root, tmp / "out"


def _replace_calib(root: Path, key: str, index: int, value: str) -> Path:
    """Set number `index` of `key` in the date's calib_cam_to_cam.txt to `value`."""
    path = root / DATE / "calib_cam_to_cam.txt"
    lines = path.read_text().splitlines()
    for i, line in enumerate(lines):
        if line.startswith(key + ":"):
            numbers = line.split(":", 1)[1].split()
            numbers[index] = value
            lines[i] = f"{key}: {' '.join(numbers)}"
    path.write_text("\n".join(lines) + "\n")
    return path


def calib_not_utf8(tmp: Path) -> Call:
    root = _raw(tmp)
    (root / DATE / "calib_cam_to_cam.txt").write_bytes(NOT_UTF8)
    return Call(_prepare_raw(root, tmp / "out"), "calib_cam_to_cam.txt", [root, tmp / "out"])


def odometry_calib_not_utf8(tmp: Path) -> Call:
    seq = make_odometry(tmp / "odo", "00", frames=5)
    (seq / "calib.txt").write_bytes(NOT_UTF8)
    argv = ["prepare", "kitti-odometry", "--root", str(tmp / "odo"), "--out", str(tmp / "out"),
            "--sequences", "00", "--size", "39x12"]
    return Call(argv, "calib.txt", [tmp / "odo", tmp / "out"])


def list_not_utf8(option: str):
    def setup(tmp: Path) -> Call:
        root = _raw(tmp)
        bad = tmp / "list.txt"
        bad.write_bytes(b"2011_09_26_drive_0001\xff\xfe\n")
        return Call(_prepare_raw(root, tmp / "out", option, str(bad)), "list.txt",
                    [root, tmp / "out"])

    return setup


def _video(tmp: Path) -> Path:
    for i in range(5):
        write_image(tmp / "vid" / f"{i:03d}.png", np.zeros((10, 20, 3), np.uint8))
    return tmp / "vid"


def _prepare_images(tmp: Path, *more: str) -> list[str]:
    return ["prepare", "images", "--folder", str(_video(tmp)), "--out", str(tmp / "out"),
            "--size", "10x5", *more]


def images_calib(content: bytes):
    def setup(tmp: Path) -> Call:
        (tmp / "K.txt").write_bytes(content)
        return Call(_prepare_images(tmp, "--calib", str(tmp / "K.txt")), "K.txt",
                    [tmp / "vid", tmp / "out"])

    return setup


def intrinsics(spec: str):
    def setup(tmp: Path) -> Call:
        return Call(_prepare_images(tmp, "--intrinsics", spec), "--intrinsics",
                    [tmp / "vid", tmp / "out"])

    return setup


def calib_focal(key: str, value: str):
    def setup(tmp: Path) -> Call:
        root = _raw(tmp)
        _replace_calib(root, key, 0, value)
        return Call(_prepare_raw(root, tmp / "out"), "calib_cam_to_cam.txt",
                    [root, tmp / "out"])

    return setup


def odometry_focal_nan(tmp: Path) -> Call:
    seq = make_odometry(tmp / "odo", "00", frames=5)
    text = (seq / "calib.txt").read_text().splitlines()
    text = [("P2: nan " + line.split(maxsplit=2)[2]) if line.startswith("P2:") else line
            for line in text]
    (seq / "calib.txt").write_text("\n".join(text) + "\n")
    argv = ["prepare", "kitti-odometry", "--root", str(tmp / "odo"), "--out", str(tmp / "out"),
            "--sequences", "00", "--size", "39x12"]
    return Call(argv, "calib.txt", [tmp / "odo", tmp / "out"])


def other_size(tmp: Path) -> Call:
    root, out = _prepared(tmp)
    argv = ["prepare", "kitti-raw", "--root", str(root), "--out", str(out), "--size", "40x12"]
    return Call(argv, str(out), [root, out])


def size_swapped(tmp: Path) -> Call:
    root = _raw(tmp)
    argv = ["prepare", "kitti-raw", "--root", str(root), "--out", str(tmp / "out"),
            "--size", "12x39"]  # the old HEIGHTxWIDTH order, for 78x24 frames
    return Call(argv, "--size", [root, tmp / "out"])


def synth_size_swapped(tmp: Path) -> Call:
    return Call(["synth", "--out", str(tmp / "w"), "--size", "128x416"], "--size", [tmp / "w"])


def val_fraction_one(tmp: Path) -> Call:
    root, out = _prepared(tmp)
    return Call(_prepare_raw(root, out, "--val-fraction", "1"), "--val-fraction", [root, out])


def val_sequences_unknown(tmp: Path) -> Call:
    root = _raw(tmp)
    argv = _prepare_raw(root, tmp / "out", "--val-sequences", "2011_09_26_drive_0009")
    return Call(argv, "--val-sequences", [root, tmp / "out"])


def every_sequence_held_out(tmp: Path) -> Call:
    root = _raw(tmp)
    argv = _prepare_raw(root, tmp / "out", "--val-sequences", "2011_09_26_drive_0001")
    return Call(argv, "--val-sequences", [root, tmp / "out"])


def every_target_drawn_for_val(tmp: Path) -> Call:
    """Two targets, both drawn for val.txt (seed 8964): the sequences are written, the lists
    and summary.json are not."""
    root = _raw(tmp)
    argv = _prepare_raw(root, tmp / "out", "--val-fraction", "0.99")
    return Call(argv, "train.txt", [root, tmp / "out" / "train.txt",
                                    tmp / "out" / "summary.json"])


def world_too_short(tmp: Path) -> Call:
    from egodepth.synth import synthesize

    s = synthesize(tmp / "world", layout="raw", drives=2, frames=3, size=(32, 8),
                   velodyne=False, stereo=False)
    argv = _prepare_raw(s.raw_root, tmp / "out")
    return Call(argv, str(s.raw_root), [s.raw_root, tmp / "out"])


def every_sequence_skipped(tmp: Path) -> Call:
    root = _raw(tmp)
    drive = root / DATE / f"{DATE}_drive_0001_sync"
    for cam in ("02", "03"):
        (drive / f"image_{cam}" / "data" / "0000000002.png").write_bytes(b"\x89PNG cut")
    return Call(_prepare_raw(root, tmp / "out"), str(root),
                [root, tmp / "out" / "train.txt", tmp / "out" / "summary.json"])


def _world(tmp: Path) -> Path:
    """A finished one-drive world that a failed `synth --force` must leave as it is."""
    from egodepth.synth import synthesize

    synthesize(tmp / "w", layout="raw", drives=1, frames=2, size=(32, 8), velodyne=False,
               stereo=False)
    return tmp / "w"


def trajectory(content: bytes):
    def setup(tmp: Path) -> Call:
        out = _world(tmp)
        (tmp / "poses.txt").write_bytes(content)
        argv = ["synth", "--out", str(out), "--force", "--trajectory", str(tmp / "poses.txt"),
                "--drives", "1", "--frames", "2", "--size", "32x8", "--no-velodyne"]
        return Call(argv, "poses.txt", [out])

    return setup


IDENTITY = b"1 0 0 0 0 1 0 0 0 0 1 0\n"


# output inside the input (issue #51): a prepared folder inside the KITTI root or image
# folder it was made from would be read as data by the next prepare

def out_inside_raw_root(sub: str):
    def setup(tmp: Path) -> Call:
        root = _raw(tmp)
        out = root / sub if sub else root
        where = "lies inside" if sub else "is"
        return Call(_prepare_raw(root, out), f"--out {out}: {where} the input --root", [root])

    return setup


def out_inside_odometry_root(tmp: Path) -> Call:
    make_odometry(tmp / "odo", "00", frames=5)
    argv = ["prepare", "kitti-odometry", "--root", str(tmp / "odo"), "--out",
            str(tmp / "odo" / "prepared"), "--sequences", "00", "--size", "39x12"]
    return Call(argv, "the input --root", [tmp / "odo"])


def out_inside_image_folder(tmp: Path) -> Call:
    argv = _prepare_images(tmp, "--intrinsics", "10,10,9.5,4.5")
    argv[argv.index("--out") + 1] = str(tmp / "vid" / "prepared")
    return Call(argv, "the input --folder", [tmp / "vid"])


def out_via_symlink_into_root(tmp: Path) -> Call:
    """Another name for the root (a symbolic link) is the root."""
    root = _raw(tmp)
    (tmp / "link").symlink_to(root, target_is_directory=True)
    return Call(_prepare_raw(root, tmp / "link" / "prepared"), "the input --root", [root])


def list_twice(*more: str, names: str, odometry: bool = False):
    """A list option naming an entry twice: the same sequence would be prepared twice and
    each of its targets listed twice in train.txt (weighted double), without a word."""

    def setup(tmp: Path) -> Call:
        if odometry:
            make_odometry(tmp / "odo", "00", frames=5)
            make_odometry(tmp / "odo", "01", frames=5)
            argv = ["prepare", "kitti-odometry", "--root", str(tmp / "odo"), "--out",
                    str(tmp / "out"), "--size", "39x12", *more]
            return Call(argv, names, [tmp / "odo", tmp / "out"])
        root = _raw(tmp)
        return Call(_prepare_raw(root, tmp / "out", *more), names, [root, tmp / "out"])

    return setup


# a principal point outside the frames (issue #51): a K for another camera or resolution

def calib_centre_outside(tmp: Path) -> Call:
    root = _raw(tmp)
    _replace_calib(root, "P_rect_03", 2, "609.5593")  # KITTI's cx, for 78-pixel frames
    return Call(_prepare_raw(root, tmp / "out"), "calib_cam_to_cam.txt (P_rect_03): principal "
                "point cx=609.559", [root, tmp / "out"])


def odometry_centre_outside(tmp: Path) -> Call:
    seq = make_odometry(tmp / "odo", "00", frames=5)
    lines = (seq / "calib.txt").read_text().splitlines()
    for i, line in enumerate(lines):
        if line.startswith("P2:"):
            numbers = line.split()[1:]
            numbers[6] = "-3"  # cy
            lines[i] = "P2: " + " ".join(numbers)
    (seq / "calib.txt").write_text("\n".join(lines) + "\n")
    argv = ["prepare", "kitti-odometry", "--root", str(tmp / "odo"), "--out", str(tmp / "out"),
            "--sequences", "00", "--size", "39x12"]
    return Call(argv, "calib.txt (P2): principal point", [tmp / "odo", tmp / "out"])

CASES: list[Case] = [
    Case("prepare-calib-not-utf8", calib_not_utf8),
    Case("prepare-odometry-calib-not-utf8", odometry_calib_not_utf8),
    Case("prepare-static-frames-not-utf8", list_not_utf8("--static-frames")),
    Case("prepare-test-scenes-not-utf8", list_not_utf8("--test-scenes")),
    Case("prepare-images-calib-not-utf8", images_calib(NOT_UTF8)),
    Case("prepare-calib-nan-focal", calib_focal("P_rect_02", "nan")),
    Case("prepare-calib-zero-focal", calib_focal("P_rect_03", "0")),
    Case("prepare-odometry-calib-nan-focal", odometry_focal_nan),
    Case("prepare-intrinsics-nan-focal", intrinsics("nan,100,9.5,4.5")),
    Case("prepare-intrinsics-zero-focal", intrinsics("0,100,9.5,4.5")),
    Case("prepare-intrinsics-nan-centre", intrinsics("100,100,nan,4.5")),
    Case("prepare-images-calib-zero-focal", images_calib(b"0 0 9.5 0 10 4.5 0 0 1\n")),
    Case("prepare-images-calib-nan-focal", images_calib(b"P_rect_02: nan 0 9.5 0 0 10 4.5 0 "
                                                        b"0 0 1 0\n")),
    Case("prepare-existing-output-other-size", other_size),
    Case("prepare-size-in-height-width-order", size_swapped),
    Case("synth-size-in-height-width-order", synth_size_swapped),
    Case("prepare-val-fraction-1", val_fraction_one),
    Case("prepare-val-sequences-unknown", val_sequences_unknown),
    Case("prepare-val-sequences-hold-out-everything", every_sequence_held_out),
    Case("prepare-val-fraction-leaves-train-empty", every_target_drawn_for_val),
    Case("prepare-world-drives-under-5-frames", world_too_short),
    Case("prepare-every-sequence-skipped", every_sequence_skipped),
    Case("synth-trajectory-nan", trajectory(IDENTITY + b"1 0 0 nan 0 1 0 0 0 0 1 1\n")),
    Case("synth-trajectory-not-utf8", trajectory(IDENTITY + b"1 0 0 0 \xff 1 0 0 0 0 1 1\n")),
    Case("synth-trajectory-too-short-keeps-world", trajectory(IDENTITY)),
    Case("prepare-out-is-the-raw-root", out_inside_raw_root("")),
    Case("prepare-out-inside-the-raw-root", out_inside_raw_root("prepared")),
    Case("prepare-out-inside-the-raw-root-by-a-link", out_via_symlink_into_root),
    Case("prepare-out-inside-the-odometry-root", out_inside_odometry_root),
    Case("prepare-out-inside-the-image-folder", out_inside_image_folder),
    Case("prepare-cameras-twice", list_twice("--cameras", "2,2", names="--cameras 2,2")),
    Case("prepare-odometry-sequences-twice", list_twice(
        "--sequences", "00-01,01", names="--sequences 00-01,01: names sequence 01 twice",
        odometry=True)),
    Case("prepare-val-sequences-twice", list_twice(
        "--val-sequences", "2011_09_26_drive_0001,2011_09_26_drive_0001",
        names="--val-sequences 2011_09_26_drive_0001,2011_09_26_drive_0001: names")),
    Case("prepare-calib-principal-point-outside", calib_centre_outside),
    Case("prepare-odometry-calib-principal-point-outside", odometry_centre_outside),
    Case("prepare-intrinsics-principal-point-outside", intrinsics("10,10,25,4.5")),
    Case("prepare-images-calib-principal-point-outside",
         images_calib(b"10 0 -1 0 10 4.5 0 0 1\n")),
]
