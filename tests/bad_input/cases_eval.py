"""Bad inputs to eval-depth, eval-pose, infer and export (issue #12).

CASES is collected by tests/test_bad_input.py. Trees and checkpoints come from
tests/eval_trees.py; every setup builds its inputs under tmp_path, and where the command
has an output folder, a result of an earlier run sits in it and must survive.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from eval_trees import build_kitti_odometry, build_kitti_raw, make_checkpoint
from PIL import Image

from bad_input.case import Call, Case


def _earlier_output(tmp_path: Path) -> Path:
    """An output folder holding a result that a failed run must leave alone."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text('{"earlier": "run"}\n')
    return out


def _new_output(tmp_path: Path) -> Path:
    """An output folder, and its parent, that do not exist yet: a refused run must not
    leave them behind, empty."""
    return tmp_path / "results" / "out"


def _a_file(tmp_path: Path) -> Path:
    path = tmp_path / "results.txt"
    path.write_text("not a folder\n")
    return path


def _edited_checkpoint(tmp_path: Path, edit) -> Path:
    """A tiny checkpoint whose loaded payload went through edit(payload) before saving;
    still plain tensors and containers, so it loads under weights_only."""
    path = make_checkpoint(tmp_path / "model.pt")
    payload = torch.load(path, weights_only=True)
    edit(payload)
    torch.save(payload, path)
    return path


def _drop_disp_net(payload: dict) -> None:
    del payload["disp_net"]


def _wider_config(payload: dict) -> None:  # weights of width 0.25, config says 0.5
    payload["config"]["model"]["width"] = 0.5


def _nan_weights(payload: dict) -> None:
    for value in payload["disp_net"].values():
        if value.is_floating_point():
            value.fill_(float("nan"))


def _zero_height(payload: dict) -> None:
    payload["config"]["data"]["height"] = 0


def _zero_translation_scale(payload: dict) -> None:
    payload["config"]["model"]["pose_translation_scale"] = 0.0


def _unknown_config_key(payload: dict) -> None:
    payload["config"]["model"]["depth"] = 3


# eval-depth

def _eval_depth(tmp_path: Path, source: list[str], out: Path, *extra: str) -> list[str]:
    root, files, _ = build_kitti_raw(tmp_path)
    return ["eval-depth", *source, "--kitti-raw", str(root), "--files", str(files),
            "--out", str(out), "--device", "cpu", *extra]


def _predictions(tmp_path: Path) -> Path:
    path = tmp_path / "pred.npy"
    np.save(path, np.full((3, 30, 100), 10.0, np.float32))
    return path


def depth_out_is_a_file(tmp_path: Path) -> Call:
    out = _a_file(tmp_path)
    argv = _eval_depth(tmp_path, ["--predictions", str(_predictions(tmp_path))], out)
    return Call(argv, names=str(out), keep=[out])


def depth_cache_is_a_file(tmp_path: Path) -> Call:
    cache, out = _a_file(tmp_path), _earlier_output(tmp_path)
    argv = _eval_depth(tmp_path, ["--predictions", str(_predictions(tmp_path))], out,
                       "--cache", str(cache))
    return Call(argv, names=str(cache), keep=[cache, out])


def depth_npz_named_npy(tmp_path: Path) -> Call:
    pred, out = tmp_path / "pred.npy", _earlier_output(tmp_path)
    with open(pred, "wb") as fh:  # np.savez would append .npz to a name
        np.savez(fh, depth=np.full((3, 30, 100), 10.0, np.float32))
    return Call(_eval_depth(tmp_path, ["--predictions", str(pred)], out), names=str(pred),
                keep=[pred, out])


def depth_truncated_npy(tmp_path: Path) -> Call:
    pred, out = _predictions(tmp_path), _earlier_output(tmp_path)
    pred.write_bytes(pred.read_bytes()[:1000])  # the header promises more than is there
    return Call(_eval_depth(tmp_path, ["--predictions", str(pred)], out), names=str(pred),
                keep=[pred, out])


def depth_nan_npy(tmp_path: Path) -> Call:
    """A finite-looking file whose second map is NaN: the file is named, not only its index."""
    pred, out = _predictions(tmp_path), _earlier_output(tmp_path)
    depths = np.load(pred)
    depths[1, 4, 7] = np.nan
    np.save(pred, depths)
    return Call(_eval_depth(tmp_path, ["--predictions", str(pred)], out), names=f"{pred}[1]",
                keep=[pred, out])


def depth_text_named_npy(tmp_path: Path) -> Call:
    pred, out = tmp_path / "pred.npy", _earlier_output(tmp_path)
    pred.write_text("10 10 10\n")
    return Call(_eval_depth(tmp_path, ["--predictions", str(pred)], out),
                names=f"{pred}: not a readable .npy array (no .npy header)", keep=[pred, out])


def depth_files_not_utf8(tmp_path: Path) -> Call:
    out = _earlier_output(tmp_path)
    argv = _eval_depth(tmp_path, ["--predictions", str(_predictions(tmp_path))], out)
    files = Path(argv[argv.index("--files") + 1])
    files.write_bytes(b"\xff\xfe" + files.read_bytes())
    return Call(argv, names=str(files), keep=[files, out])


def depth_nan_npy_new_out(tmp_path: Path) -> Call:
    pred = _predictions(tmp_path)
    np.save(pred, np.full((3, 30, 100), np.nan, np.float32))
    return Call(_eval_depth(tmp_path, ["--predictions", str(pred)], _new_output(tmp_path)),
                names=f"{pred}[0]", keep=[pred])


def depth_calib_without_p_rect_02(tmp_path: Path) -> Call:
    """Found under the progress bar: the bar gives way to the one line."""
    out = _earlier_output(tmp_path)
    argv = _eval_depth(tmp_path, ["--predictions", str(_predictions(tmp_path))], out)
    calib = next((tmp_path / "raw").glob("*/calib_cam_to_cam.txt"))
    calib.write_text("".join(line + "\n" for line in calib.read_text().splitlines()
                             if not line.startswith("P_rect_02")))
    return Call(argv, names=str(calib), keep=[calib, out])


def depth_truncated_scan(tmp_path: Path) -> Call:
    """The second frame's scan is cut mid-point, after the first frame was scored (and its
    ground truth cached, outside --out here, so that --out must stay exactly as it was)."""
    out = _earlier_output(tmp_path)
    argv = _eval_depth(tmp_path, ["--predictions", str(_predictions(tmp_path))], out,
                       "--cache", str(tmp_path / "gt_cache"))
    scan = sorted((tmp_path / "raw").glob("*/*/velodyne_points/data/*.bin"))[1]
    scan.write_bytes(scan.read_bytes()[:-6])
    return Call(argv, names=str(scan), keep=[scan, out])


def _depth_checkpoint(edit):
    def setup(tmp_path: Path) -> Call:
        ckpt, out = _edited_checkpoint(tmp_path, edit), _earlier_output(tmp_path)
        return Call(_eval_depth(tmp_path, ["--checkpoint", str(ckpt)], out),
                    names=f"checkpoint {ckpt}", keep=[ckpt, out])
    return setup


# eval-pose

def _eval_pose(root: Path, source: list[str], out: Path, sequences=("09",)) -> list[str]:
    return ["eval-pose", *source, "--kitti-odometry", str(root), "--sequences", *sequences,
            "--out", str(out), "--device", "cpu"]


def _gt_snippets(tmp_path: Path) -> tuple[Path, Path]:
    """(odometry root, tmp_path/pred with 09/%06d.txt: the GT as SfMLearner snippet files)."""
    from egodepth.evaluation import pose as P

    root, G = build_kitti_odometry(tmp_path)
    P.write_snippets(tmp_path / "pred" / "09",
                     {s: P.gt_snippet(G, s) for s in P.snippet_starts(len(G))},
                     np.arange(len(G)) * 0.1)
    return root, tmp_path / "pred"


def _bad_snippet(edit_lines):
    """eval-pose --predictions where snippet 000003.txt went through edit_lines(lines)."""
    def setup(tmp_path: Path) -> Call:
        (root, pred), out = _gt_snippets(tmp_path), _earlier_output(tmp_path)
        bad = pred / "09" / "000003.txt"
        bad.write_text("\n".join(edit_lines(bad.read_text().splitlines())) + "\n")
        return Call(_eval_pose(root, ["--predictions", str(pred)], out), names=str(bad),
                    keep=[pred, out])
    return setup


def _set_field(line: str, index: int, value: str) -> str:
    fields = line.split()
    fields[index] = value
    return " ".join(fields)


def _drop_line(lines: list[str]) -> list[str]:
    return lines[:-1]


def pose_snippet_not_text(tmp_path: Path) -> Call:
    (root, pred), out = _gt_snippets(tmp_path), _earlier_output(tmp_path)
    bad = pred / "09" / "000003.txt"
    bad.write_bytes(b"\xff\xfe\x00\x01" * 10)
    return Call(_eval_pose(root, ["--predictions", str(pred)], out), names=str(bad),
                keep=[pred, out])


def pose_out_is_a_file(tmp_path: Path) -> Call:
    (root, pred), out = _gt_snippets(tmp_path), _a_file(tmp_path)
    return Call(_eval_pose(root, ["--predictions", str(pred)], out), names=str(out),
                keep=[out])


def pose_refine_without_checkpoint(tmp_path: Path) -> Call:
    """Refinement needs a DispNet's depth; snippet files have none."""
    (root, pred), out = _gt_snippets(tmp_path), _earlier_output(tmp_path)
    return Call(_eval_pose(root, ["--predictions", str(pred)], out) + ["--refine-steps", "5"],
                names="--refine-steps", keep=[pred, out])


def pose_passes_without_checkpoint(tmp_path: Path) -> Call:
    """Reading PoseNet again needs PoseNet; snippet files have none."""
    (root, pred), out = _gt_snippets(tmp_path), _earlier_output(tmp_path)
    return Call(_eval_pose(root, ["--predictions", str(pred)], out) + ["--pose-passes", "3"],
                names="--pose-passes", keep=[pred, out])


def pose_gt_with_nan(tmp_path: Path) -> Call:
    (root, pred), out = _gt_snippets(tmp_path), _earlier_output(tmp_path)
    poses = root / "poses" / "09.txt"
    lines = poses.read_text().splitlines()
    lines[7] = _set_field(lines[7], 3, "nan")
    poses.write_text("\n".join(lines) + "\n")
    return Call(_eval_pose(root, ["--predictions", str(pred)], out), names=str(poses),
                keep=[poses, out])


def pose_time_nan(tmp_path: Path) -> Call:
    (root, pred), out = _gt_snippets(tmp_path), _earlier_output(tmp_path)
    times = root / "sequences" / "09" / "times.txt"
    lines = times.read_text().splitlines()
    lines[3] = "nan"
    times.write_text("\n".join(lines) + "\n")
    return Call(_eval_pose(root, ["--predictions", str(pred)], out), names=str(times),
                keep=[times, out])


def pose_bad_second_sequence(tmp_path: Path) -> Call:
    """A bad file in sequence 10 must not let sequence 09 overwrite an earlier run's files."""
    import shutil

    (root, pred), out = _gt_snippets(tmp_path), _earlier_output(tmp_path)
    shutil.copytree(root / "sequences" / "09", root / "sequences" / "10")
    shutil.copy(root / "poses" / "09.txt", root / "poses" / "10.txt")
    shutil.copytree(pred / "09", pred / "10")
    bad = pred / "10" / "000004.txt"
    bad.write_text(bad.read_text().replace(" ", " nan ", 1))
    (out / "snippets" / "09").mkdir(parents=True)
    (out / "snippets" / "09" / "000000.txt").write_text("an earlier run\n")
    argv = _eval_pose(root, ["--predictions", str(pred)], out, sequences=("09", "10"))
    return Call(argv, names=str(bad), keep=[pred, out])


def pose_bad_snippet_new_out(tmp_path: Path) -> Call:
    root, pred = _gt_snippets(tmp_path)
    bad = pred / "09" / "000002.txt"
    bad.write_text(bad.read_text().replace(" ", " nan ", 1))
    argv = _eval_pose(root, ["--predictions", str(pred)], _new_output(tmp_path))
    return Call(argv, names=str(bad), keep=[pred])


def _pose_checkpoint(edit):
    def setup(tmp_path: Path) -> Call:
        ckpt, out = _edited_checkpoint(tmp_path, edit), _earlier_output(tmp_path)
        root, _ = build_kitti_odometry(tmp_path)
        return Call(_eval_pose(root, ["--checkpoint", str(ckpt)], out),
                    names=f"checkpoint {ckpt}", keep=[ckpt, out])
    return setup


def pose_principal_point_outside(tmp_path: Path) -> Call:
    """calib.txt's P2 with cy above the frames: PoseNet's second pass would turn the
    sources about a point off the image."""
    root, _ = build_kitti_odometry(tmp_path)
    calib = root / "sequences" / "09" / "calib.txt"
    lines = calib.read_text().splitlines()
    for i, line in enumerate(lines):
        if line.startswith("P2:"):
            numbers = line.split()[1:]
            numbers[6] = "-3"  # cy
            lines[i] = "P2: " + " ".join(numbers)
    calib.write_text("\n".join(lines) + "\n")
    out = _earlier_output(tmp_path)
    argv = _eval_pose(root, ["--checkpoint", str(make_checkpoint(tmp_path / "model.pt"))],
                      out) + ["--pose-passes", "2"]
    return Call(argv, names=f"{calib} (P2): principal point cx=", keep=[calib, out])


# infer

def _gif(path: Path, frames: int = 6) -> Path:
    rng = np.random.default_rng(0)
    images = [Image.fromarray(rng.integers(0, 256, (40, 60, 3), dtype=np.uint8))
              for _ in range(frames)]
    images[0].save(path, save_all=True, append_images=images[1:], duration=100)
    return path


def _infer(ckpt: Path, inputs: Path, out: Path, *, bar: bool = False) -> list[str]:
    return ["infer", "--checkpoint", str(ckpt), str(inputs), "--out", str(out),
            "--device", "cpu", *([] if bar else ["--no-progress"])]


def infer_out_is_a_file(tmp_path: Path) -> Call:
    out, gif = _a_file(tmp_path), _gif(tmp_path / "clip.gif")
    return Call(_infer(make_checkpoint(tmp_path / "model.pt"), gif, out), names=str(out),
                keep=[out])


def infer_truncated_gif(tmp_path: Path) -> Call:
    gif, out = _gif(tmp_path / "clip.gif"), _earlier_output(tmp_path)
    data = gif.read_bytes()
    gif.write_bytes(data[: len(data) * 3 // 4])  # the first frames decode, a later one not
    return Call(_infer(make_checkpoint(tmp_path / "model.pt"), gif, out), names=str(gif),
                keep=[gif, out])


def infer_bad_frame_under_bar(tmp_path: Path) -> Call:
    """A folder whose fifth image is not one, read with the progress bar on into a new
    --out: the bar gives way to the one line."""
    folder = tmp_path / "frames"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(6):
        Image.fromarray(rng.integers(0, 256, (40, 60, 3), dtype=np.uint8)).save(
            folder / f"{i:06d}.png")
    bad = folder / "000004.png"
    bad.write_bytes(b"not a PNG")
    argv = _infer(make_checkpoint(tmp_path / "model.pt"), folder, _new_output(tmp_path), bar=True)
    return Call([*argv, "--batch-size", "2"], names=str(bad), keep=[folder])


def infer_mixed_frame_sizes(tmp_path: Path) -> Call:
    """A folder whose third frame is wider than the others, into an earlier run's --out:
    refused from the headers, naming the frame and both sizes, before any map is written."""
    folder = tmp_path / "frames"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(5):
        w = 70 if i == 2 else 60
        Image.fromarray(rng.integers(0, 256, (40, w, 3), dtype=np.uint8)).save(
            folder / f"{i:06d}.png")
    out = _earlier_output(tmp_path)
    argv = _infer(make_checkpoint(tmp_path / "model.pt"), folder, out)
    return Call(argv, names=f"{folder / '000002.png'}: 70x40 among 60x40 frames",
                keep=[folder, out])


def _infer_checkpoint(edit):
    def setup(tmp_path: Path) -> Call:
        ckpt, out = _edited_checkpoint(tmp_path, edit), _earlier_output(tmp_path)
        return Call(_infer(ckpt, _gif(tmp_path / "clip.gif"), out),
                    names=f"checkpoint {ckpt}", keep=[ckpt, out])
    return setup


def infer_nan_checkpoint_new_out(tmp_path: Path) -> Call:
    ckpt = _edited_checkpoint(tmp_path, _nan_weights)
    return Call(_infer(ckpt, _gif(tmp_path / "clip.gif"), _new_output(tmp_path)),
                names=f"checkpoint {ckpt}", keep=[ckpt])


# export

def _export_checkpoint(edit):
    def setup(tmp_path: Path) -> Call:
        ckpt = _edited_checkpoint(tmp_path, edit)
        onnx = tmp_path / "onnx"
        onnx.mkdir()
        (onnx / "disp_net.onnx").write_bytes(b"an earlier export")
        return Call(["export", "--checkpoint", str(ckpt), "--onnx", str(onnx)],
                    names=f"checkpoint {ckpt}", keep=[ckpt, onnx])
    return setup


def export_no_disp_net_new_onnx(tmp_path: Path) -> Call:
    ckpt = _edited_checkpoint(tmp_path, _drop_disp_net)
    return Call(["export", "--checkpoint", str(ckpt), "--onnx", str(_new_output(tmp_path))],
                names=f"checkpoint {ckpt}", keep=[ckpt])


def export_onnx_is_a_file(tmp_path: Path) -> Call:
    onnx = _a_file(tmp_path)
    return Call(["export", "--checkpoint", str(make_checkpoint(tmp_path / "model.pt")),
                 "--onnx", str(onnx)], names=str(onnx), keep=[onnx])


def export_over_an_earlier_export(option: str, value: str):
    """`export --OPTION VALUE` into an --onnx holding an earlier export, which must stay:
    an opset the exporter would silently replace by 18, a tolerance that disables the
    parity check."""

    def setup(tmp_path: Path) -> Call:
        onnx = tmp_path / "onnx"
        onnx.mkdir()
        (onnx / "disp_net.onnx").write_bytes(b"an earlier export")
        return Call(["export", "--checkpoint", str(make_checkpoint(tmp_path / "model.pt")),
                     "--onnx", str(onnx), option, value], names=f"{option} {value}",
                    keep=[onnx])

    return setup


def export_int8_target_past_end(content: bytes, names: str):
    """--calibration data whose train.txt names a frame its sequence does not have, or is
    not text: the list (and line) is named before anything is exported."""

    def setup(tmp_path: Path) -> Call:
        import sys

        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "training"))
        from tiny_data import write_prepared

        data, onnx = write_prepared(tmp_path / "data"), tmp_path / "onnx"
        (data / "train.txt").write_bytes((data / "train.txt").read_bytes() + content)
        onnx.mkdir()
        (onnx / "disp_net.onnx").write_bytes(b"an earlier export")
        argv = ["export", "--checkpoint", str(make_checkpoint(tmp_path / "model.pt")),
                "--onnx", str(onnx), "--int8", "--calibration", str(data)]
        return Call(argv, names=names.format(data=data), keep=[onnx, data])

    return setup


def option(argv: list[str], names: str):
    """A command whose option breaks a rule every command keeps (finite numbers, seeds >= 0,
    no entry twice): refused before anything is read or written."""

    def setup(tmp_path: Path) -> Call:
        out = tmp_path / "out"
        full = [a.replace("OUT", str(out)).replace("CKPT", str(tmp_path / "model.pt"))
                for a in argv]
        return Call(full, names=names, keep=[out])

    return setup


# output inside the input (issue #51): results written into what the command reads

def depth_out_inside_kitti_raw(option: str):
    def setup(tmp_path: Path) -> Call:
        root, files, _ = build_kitti_raw(tmp_path)
        argv = ["eval-depth", "--predictions", str(_predictions(tmp_path)), "--kitti-raw",
                str(root), "--files", str(files), "--out", str(tmp_path / "out"),
                "--device", "cpu"]
        if option == "--cache":
            argv += ["--cache", str(root / "gt_cache")]
        else:
            argv[argv.index("--out") + 1] = str(root / "results")
        return Call(argv, names=f"{option} {root}", keep=[root])
    return setup


def pose_out_is_kitti_odometry(tmp_path: Path) -> Call:
    root, pred = _gt_snippets(tmp_path)
    return Call(_eval_pose(root, ["--predictions", str(pred)], root),
                names=f"--out {root}: is the input --kitti-odometry", keep=[root, pred])


def pose_out_inside_predictions(tmp_path: Path) -> Call:
    root, pred = _gt_snippets(tmp_path)
    return Call(_eval_pose(root, ["--predictions", str(pred)], pred / "scored"),
                names="lies inside the input --predictions", keep=[root, pred])


def infer_out_inside_frames(tmp_path: Path) -> Call:
    """Depth maps written into the frame folder would be read as frames by the next infer."""
    frames = tmp_path / "frames"
    rng = np.random.default_rng(0)
    for i in range(3):
        frames.mkdir(exist_ok=True)
        Image.fromarray(rng.integers(0, 256, (40, 60, 3), dtype=np.uint8)).save(
            frames / f"{i:03d}.png")
    argv = _infer(make_checkpoint(tmp_path / "model.pt"), frames, frames / "depth")
    return Call(argv, names=f"lies inside the input folder {frames}", keep=[frames])


def infer_principal_point_outside(how: str):
    """A camera whose principal point lies outside the 60x40 frames (cy past the bottom, or
    cx past the right edge): refused as prepare refuses it, naming the file or the option."""
    def setup(tmp_path: Path) -> Call:
        gif, out = _gif(tmp_path / "clip.gif"), _earlier_output(tmp_path)
        argv = _infer(make_checkpoint(tmp_path / "model.pt"), gif, out)
        if how == "--calib":
            (tmp_path / "K.txt").write_text("50 0 30 0 50 50 0 0 1\n")
            return Call(argv + ["--calib", str(tmp_path / "K.txt")],
                        names=f"{tmp_path / 'K.txt'}: principal point cx=30, cy=50",
                        keep=[out, tmp_path / "K.txt"])
        return Call(argv + ["--intrinsics", "50,50,80,20"],
                    names="--intrinsics: principal point cx=80, cy=20 lies outside the 60x40",
                    keep=[out])
    return setup


def pose_checkpoint_not_torch(name: str, content: bytes, what: str):
    """A file torch.save did not write, given as --checkpoint: said so, not a pickle error."""
    def setup(tmp_path: Path) -> Call:
        ckpt, out = tmp_path / name, _earlier_output(tmp_path)
        ckpt.write_bytes(content)
        root, _ = build_kitti_odometry(tmp_path)
        return Call(_eval_pose(root, ["--checkpoint", str(ckpt)], out),
                    names=f"{ckpt}: not a checkpoint ({what}; expected a .pt file written by "
                    "egodepth train", keep=[ckpt, out])
    return setup


CASES: list[Case] = [
    Case("synth --seed negative", option(["synth", "--out", "OUT", "--seed=-5"], "--seed -5")),
    Case("reproduce --world-seed negative",
         option(["reproduce", "--out", "OUT", "--world-seed=-3"], "--world-seed -3")),
    Case("reproduce --seeds twice", option(["reproduce", "--out", "OUT", "--seeds", "1", "1"],
                                           "--seeds 1 1: names an entry twice")),
    Case("eval-depth --max-depth nan",
         option(["eval-depth", "--checkpoint", "CKPT", "--kitti-raw", "OUT", "--out", "OUT",
                 "--max-depth", "nan"], "--max-depth nan: expected a finite number")),
    Case("eval-pose --refine-lr inf",
         option(["eval-pose", "--checkpoint", "CKPT", "--kitti-odometry", "OUT", "--out",
                 "OUT", "--refine-lr", "inf"], "--refine-lr inf")),
    Case("eval-pose --sequences twice",
         option(["eval-pose", "--checkpoint", "CKPT", "--kitti-odometry", "OUT", "--out",
                 "OUT", "--sequences", "09", "09"], "--sequences 09 09")),
    Case("infer --device cuda without CUDA",
         option(["infer", "--checkpoint", "CKPT", "OUT", "--out", "OUT", "--device", "cuda"],
                "--device cuda: CUDA is not available")),
    Case("infer --device mps", option(["infer", "--checkpoint", "CKPT", "OUT", "--out", "OUT",
                                       "--device", "mps"], "--device mps: expected auto")),
    Case("export --opset past onnx's keeps an earlier export",
         export_over_an_earlier_export("--opset", "99")),
    Case("export --atol nan keeps an earlier export",
         export_over_an_earlier_export("--atol", "nan")),
    Case("export --int8 --calibration train.txt target past its sequence",
         export_int8_target_past_end(b"seq_02 40\n",
                                     "{data}/train.txt:7: {data}/seq_02/000040.png")),
    Case("export --int8 --calibration train.txt not UTF-8",
         export_int8_target_past_end(b"seq_02 \xff\n", "{data}/train.txt: not UTF-8")),
    Case("export --atol negative keeps an earlier export",
         export_over_an_earlier_export("--atol", "-1")),
    Case("export --int8-rtol negative keeps an earlier export",
         export_over_an_earlier_export("--int8-rtol", "-0.5")),
    Case("eval-depth --out is a file", depth_out_is_a_file),
    Case("eval-depth --cache is a file", depth_cache_is_a_file),
    Case("eval-depth --predictions .npz named .npy", depth_npz_named_npy),
    Case("eval-depth --predictions truncated .npy", depth_truncated_npy),
    Case("eval-depth --predictions NaN", depth_nan_npy),
    Case("eval-depth --predictions text named .npy", depth_text_named_npy),
    Case("eval-depth --files not UTF-8", depth_files_not_utf8),
    Case("eval-depth --predictions NaN, new --out", depth_nan_npy_new_out),
    Case("eval-depth calib without P_rect_02", depth_calib_without_p_rect_02),
    Case("eval-depth truncated velodyne scan", depth_truncated_scan),
    Case("eval-depth checkpoint without disp_net", _depth_checkpoint(_drop_disp_net)),
    Case("eval-depth checkpoint NaN weights", _depth_checkpoint(_nan_weights)),
    Case("eval-depth checkpoint data.height=0", _depth_checkpoint(_zero_height)),
    Case("eval-pose --out is a file", pose_out_is_a_file),
    Case("eval-pose snippet with NaN", _bad_snippet(
        lambda lines: [*lines[:2], _set_field(lines[2], 1, "nan"), *lines[3:]])),
    Case("eval-pose snippet with inf", _bad_snippet(
        lambda lines: [_set_field(lines[0], 7, "inf"), *lines[1:]])),
    Case("eval-pose snippet of 4 lines", _bad_snippet(_drop_line)),
    Case("eval-pose snippet of 6 lines", _bad_snippet(lambda lines: [*lines, lines[-1]])),
    Case("eval-pose snippet with a zero quaternion", _bad_snippet(
        lambda lines: [*lines[:4], " ".join(lines[4].split()[:4] + ["0"] * 4)])),
    Case("eval-pose snippet with 7 numbers a line", _bad_snippet(
        lambda lines: [" ".join(line.split()[:7]) for line in lines])),
    Case("eval-pose snippet not text", pose_snippet_not_text),
    Case("eval-pose --refine-steps without a checkpoint", pose_refine_without_checkpoint),
    Case("eval-pose --pose-passes without a checkpoint", pose_passes_without_checkpoint),
    Case("eval-pose GT pose with NaN", pose_gt_with_nan),
    Case("eval-pose times.txt with NaN", pose_time_nan),
    Case("eval-pose bad snippet in the second sequence", pose_bad_second_sequence),
    Case("eval-pose bad snippet, new --out", pose_bad_snippet_new_out),
    Case("eval-pose checkpoint size mismatch", _pose_checkpoint(_wider_config)),
    Case("eval-pose checkpoint unknown config key", _pose_checkpoint(_unknown_config_key)),
    Case("infer --out is a file", infer_out_is_a_file),
    Case("infer checkpoint NaN weights, new --out", infer_nan_checkpoint_new_out),
    Case("infer truncated GIF", infer_truncated_gif),
    Case("infer a bad image under the progress bar", infer_bad_frame_under_bar),
    Case("infer mixed frame sizes", infer_mixed_frame_sizes),
    Case("infer checkpoint NaN weights", _infer_checkpoint(_nan_weights)),
    Case("infer checkpoint size mismatch", _infer_checkpoint(_wider_config)),
    Case("infer checkpoint pose_translation_scale=0",
         _infer_checkpoint(_zero_translation_scale)),
    Case("export --onnx is a file", export_onnx_is_a_file),
    Case("export checkpoint without disp_net, new --onnx", export_no_disp_net_new_onnx),
    Case("export --opset below the exporter's", export_over_an_earlier_export("--opset", "3")),
    Case("export checkpoint without disp_net", _export_checkpoint(_drop_disp_net)),
    Case("export checkpoint size mismatch", _export_checkpoint(_wider_config)),
    Case("export checkpoint data.height=0", _export_checkpoint(_zero_height)),
    Case("eval-depth --out inside --kitti-raw", depth_out_inside_kitti_raw("--out")),
    Case("eval-depth --cache inside --kitti-raw", depth_out_inside_kitti_raw("--cache")),
    Case("eval-pose --out is --kitti-odometry", pose_out_is_kitti_odometry),
    Case("eval-pose --out inside --predictions", pose_out_inside_predictions),
    Case("eval-pose calib.txt principal point outside", pose_principal_point_outside),
    Case("eval-pose --checkpoint is a config YAML", pose_checkpoint_not_torch(
        "config.yaml", b"variant: bf_attention\noptim:\n  lr: 0.0002\n", "a YAML file")),
    Case("eval-pose --checkpoint is empty", pose_checkpoint_not_torch("m.pt", b"",
                                                                       "an empty file")),
    Case("eval-pose --checkpoint is a PNG", pose_checkpoint_not_torch(
        "m.pt", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR",
        "a binary file torch.save did not write")),
    Case("synth --seed past 2**32",
         option(["synth", "--out", "OUT", "--seed", str(2**32)], f"--seed {2**32}")),
    Case("demo --seed past 2**32", option(["demo", "--out", "OUT", "--seed", str(2**70)],
                                          f"--seed {2**70}: expected a seed in 0..2**32-1")),
    Case("reproduce --seeds past 2**32",
         option(["reproduce", "--out", "OUT", "--seeds", "0", str(2**64)], "--seeds")),
    Case("prepare --seed negative (a source's own option)",
         option(["prepare", "images", "--folder", "OUT", "--out", "OUT", "--intrinsics",
                 "1,1,1,1", "--seed=-1"], "--seed -1")),
    Case("infer --out inside the frame folder", infer_out_inside_frames),
    Case("infer --intrinsics principal point outside",
         infer_principal_point_outside("--intrinsics")),
    Case("infer --calib principal point outside", infer_principal_point_outside("--calib")),
    Case("eval-depth --figures negative", lambda tmp_path: Call(
        _eval_depth(tmp_path, ["--predictions", str(_predictions(tmp_path))],
                    _earlier_output(tmp_path), "--figures", "-1"),
        names="--figures -1: expected >= 0", keep=[tmp_path / "out"])),
    Case("synth --test-drives past --drives", option(
        ["synth", "--out", "OUT", "--drives", "2", "--frames", "2", "--size", "32x8",
         "--test-drives", "1,2"], "--test-drives 1,2: expected drive indices in 0..1")),
    Case("prepare --val-fraction nan", option(["prepare", "kitti-raw", "--root", "OUT",
                                               "--out", "OUT", "--val-fraction", "nan"],
                                              "--val-fraction nan: expected a finite number")),
]
