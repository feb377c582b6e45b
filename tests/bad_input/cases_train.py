"""Bad inputs to train and the config (issue #12).
CASES is collected by tests/test_bad_input.py."""

from __future__ import annotations

import sys
from pathlib import Path

import torch

from bad_input.case import Call, Case

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "training"))
from tiny_data import TINY, write_prepared  # noqa: E402

from egodepth.cli import main  # noqa: E402


def _train_argv(data: Path, out: Path, *extra: str) -> list[str]:
    return ["train", "--data", str(data), "--out", str(out), "--no-progress", *TINY, *extra]


def _with_config(content: bytes):
    """A --config file holding `content`; the run folder must not appear."""

    def setup(tmp: Path) -> Call:
        cfg = tmp / "bad.yaml"
        cfg.write_bytes(content)
        argv = ["train", "--config", str(cfg), "--data", str(tmp), "--out", str(tmp / "run")]
        return Call(argv, names=str(cfg), keep=[cfg, tmp / "run"])

    return setup


def _with_override(override: str):
    """`override` after the options, as users type it; nothing may be written."""

    def setup(tmp: Path) -> Call:
        data = write_prepared(tmp / "data")
        argv = _train_argv(data, tmp / "run", override)
        return Call(argv, names=f"override {override}", keep=[data, tmp / "run"])

    return setup


def _run(tmp: Path, steps: int = 2) -> tuple[Path, Path]:
    """(prepared folder, run folder) of a finished `steps`-step run: 6 snippets, batch 2."""
    data, run = write_prepared(tmp / "data"), tmp / "run"
    assert main(_train_argv(data, run, f"train.max_steps={steps}")) == 0
    return data, run


def _resume_after_data_changed(tmp: Path) -> Call:
    data, run = _run(tmp)  # saved at batch 2 of 3
    (data / "train.txt").write_text("seq_02 1\nseq_02 2\n")  # now 1 batch an epoch
    argv = ["train", "--resume", str(run), "--no-progress", "train.max_steps=4"]
    return Call(argv, names=str(run / "last.pt"), keep=[run, data])


def _resume_with_architecture_override(tmp: Path) -> Call:
    data, run = _run(tmp)
    argv = ["train", "--resume", str(run), "--no-progress", "model.width=0.5"]
    return Call(argv, names="model.width", keep=[run, data])


def _resume_from(change):
    """Resume from a last.pt that `change(payload)` damaged yet still loads weights_only."""

    def setup(tmp: Path) -> Call:
        data, run = _run(tmp)
        payload = torch.load(run / "last.pt", weights_only=True)
        change(payload)
        torch.save(payload, run / "last.pt")
        argv = ["train", "--resume", str(run), "--no-progress", "train.max_steps=4"]
        return Call(argv, names=str(run / "last.pt"), keep=[run, data])

    return setup


def _wider_disp_net(payload: dict) -> None:
    from egodepth.models import DispNet

    payload["disp_net"] = DispNet(width=0.5, attention=True).state_dict()


def _empty_train_list(tmp: Path) -> Call:
    data = write_prepared(tmp / "data")
    (data / "train.txt").write_text("")  # what `prepare --val-fraction 1` leaves
    return Call(
        _train_argv(data, tmp / "run"), names=str(data / "train.txt"), keep=[data, tmp / "run"]
    )


def _missing_depth(tmp: Path) -> Call:
    data = write_prepared(tmp / "data")
    for f in (data / "seq_02" / "depth").glob("*.npy"):
        f.unlink()
    # a worker process reads it: its InputError must still arrive as one line
    argv = _train_argv(data, tmp / "run", "data.num_workers=1")
    return Call(argv, names=str(data / "seq_02" / "depth"), keep=[data])


def _out_is_a_file(tmp: Path) -> Call:
    data, out = write_prepared(tmp / "data"), tmp / "run"
    out.write_text("not a folder\n")
    return Call(_train_argv(data, out), names=str(out), keep=[out, data])


def _out_in_data(sub: str):
    """--out = --data, or a folder inside it (issue #51): the run would sit among the
    sequences it trains on."""

    def setup(tmp: Path) -> Call:
        data = write_prepared(tmp / "data")
        out = data / sub if sub else data
        return Call(_train_argv(data, out), names=f"the input --data {data}", keep=[data])

    return setup


def _list_target_past_end(split: str, line: str):
    """A train.txt / val.txt target whose snippet runs past its sequence (8 frames, 3-frame
    snippets): the list and its line are named, not silently dropped."""

    def setup(tmp: Path) -> Call:
        data = write_prepared(tmp / "data")
        lines = (data / "train.txt").read_text()
        (data / f"{split}.txt").write_text((lines if split == "train" else "") + line)
        lineno = len(((lines if split == "train" else "") + line).splitlines())
        return Call(_train_argv(data, tmp / "run"), names=f"{data / split}.txt:{lineno}: target",
                    keep=[data, tmp / "run"])

    return setup


def _config_is_a_checkpoint(tmp: Path) -> Call:
    """A checkpoint given as --config: said to be one, not "not UTF-8 text"."""
    data, run = _run(tmp)
    argv = _train_argv(data, tmp / "run2", "--config", str(run / "last.pt"))
    return Call(argv, names=f"{run / 'last.pt'}: a checkpoint, not a YAML config",
                keep=[run, data])


def _resume_a_file(tmp: Path) -> Call:
    """--resume RUN/last.pt: the run folder is asked for by name."""
    data, run = _run(tmp)
    argv = ["train", "--resume", str(run / "last.pt"), "--no-progress"]
    return Call(argv, names=f"--resume {run / 'last.pt'}: a file; expected the run folder "
                f"holding it (--resume {run})", keep=[run, data])


def _typed_option(*extra: str, names: str):
    """An option that sets a config key: the error names the option as typed."""

    def setup(tmp: Path) -> Call:
        data = write_prepared(tmp / "data")
        return Call(_train_argv(data, tmp / "run", *extra), names=names,
                    keep=[data, tmp / "run"])

    return setup


# demo and reproduce: refused before anything is rendered, so a typo costs nothing.
_SMALL = ["--drives", "2", "--frames", "10", "--steps", "1", "--refine-steps", "0"]


def _chain_with_override(command: str, *extra: str):
    """`command` (demo / reproduce) with an unknown override: no world may appear."""

    def setup(tmp: Path) -> Call:
        out = tmp / "out"
        argv = [command, "--out", str(out), *_SMALL, *extra, "train.bogus=1"]
        return Call(argv, names="override train.bogus=1", keep=[out])

    return setup


def _chain_out_is_a_file(command: str):
    def setup(tmp: Path) -> Call:
        out = tmp / "notes.txt"
        out.write_text("precious\n")
        return Call([command, "--out", str(out), *_SMALL], names=str(out), keep=[out])

    return setup


def _demo_fresh_on_a_foreign_folder(tmp: Path) -> Call:
    """--fresh on a folder the demo did not write (a mistyped --out) deletes nothing."""
    out = tmp / "mine"
    (out / "world").mkdir(parents=True)
    (out / "world" / "a.txt").write_text("demo's\n")
    (out / "important.txt").write_text("precious\n")
    return Call(["demo", "--out", str(out), "--fresh", *_SMALL], names=str(out), keep=[out])


def _demo_fresh_with_a_bad_override(tmp: Path) -> Call:
    """A demo folder and --fresh with a typo in an override: the folder is kept."""
    out = tmp / "demo"
    (out / "run").mkdir(parents=True)
    (out / "run" / "last.pt").write_bytes(b"weights")
    (out / "report.md").write_text("# report\n")
    argv = ["demo", "--out", str(out), "--fresh", *_SMALL, "train.bogus=1"]
    return Call(argv, names="override train.bogus=1", keep=[out])


CASES: list[Case] = [
    Case("demo-override-unknown", _chain_with_override("demo")),
    Case("demo-config-missing", lambda tmp: Call(
        ["demo", "--out", str(tmp / "out"), *_SMALL, "--config", str(tmp / "nosuch.yaml")],
        names="nosuch.yaml", keep=[tmp / "out"])),
    Case("train-config-is-a-folder", lambda tmp: Call(
        ["train", "--config", str(tmp), "--data", str(tmp), "--out", str(tmp / "run")],
        names=f"{tmp}: a folder", keep=[tmp / "run"])),
    Case("demo-out-is-a-file", _chain_out_is_a_file("demo")),
    Case("demo-fresh-foreign-folder", _demo_fresh_on_a_foreign_folder),
    Case("demo-fresh-bad-override", _demo_fresh_with_a_bad_override),
    Case("demo-frames-too-few", lambda tmp: Call(
        ["demo", "--out", str(tmp / "out"), *_SMALL, "--frames", "8"], names="--frames 8",
        keep=[tmp / "out"])),
    Case("reproduce-frames-too-few", lambda tmp: Call(
        ["reproduce", "--out", str(tmp / "out"), *_SMALL, "--frames", "5"], names="--frames 5",
        keep=[tmp / "out"])),
    Case("reproduce-steps-negative", lambda tmp: Call(
        ["reproduce", "--out", str(tmp / "out"), *_SMALL, "--steps", "-1"], names="--steps -1",
        keep=[tmp / "out"])),
    Case("reproduce-override-unknown", _chain_with_override("reproduce", "--seeds", "0", "--")),
    Case("reproduce-out-is-a-file", _chain_out_is_a_file("reproduce")),
    Case("train-config-yaml-syntax", _with_config(b"optim:\n  lr: [1,\n")),
    Case("train-config-top-level-list", _with_config(b"- variant\n- bf\n")),
    Case("train-config-binary", _with_config(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR")),
    Case("train-override-unparsable", _with_override("optim.lr=[1,")),
    Case("train-override-batch-size-0", _with_override("optim.batch_size=0")),
    Case("train-override-lr-negative", _with_override("optim.lr=-1")),
    Case("train-override-width-0", _with_override("model.width=0")),
    Case("train-override-max-steps-negative", _with_override("train.max_steps=-5")),
    Case("train-override-yaw-rate-negative", _with_override("data.augment.yaw_rate_deg=-1")),
    # an option the study measured and did not adopt, set to another than today's value
    Case("train-override-removed-option", _with_override("loss.bf_input=swap")),
    Case("train-override-removed-option-typo-value", _with_override("data.augment.max_stride=0")),
    Case("train-override-anchor-level-1", _with_override("loss.disparity_anchor_level=1")),
    Case("train-override-ceiling-level-1", _with_override("loss.disparity_ceiling_level=1")),
    Case("train-override-multiscale-unknown", _with_override("loss.multiscale=full")),
    Case("train-override-input-norm-unknown", _with_override("model.pose_input_norm=grey")),
    Case("train-override-mirror-bool", _with_override("model.pose_mirrored=maybe")),
    Case("train-override-mirror-consistency-without-mirror",
         _with_override("loss.mirror_consistency=0.3")),
    Case("train-resume-after-data-changed", _resume_after_data_changed),
    Case("train-resume-architecture-override", _resume_with_architecture_override),
    Case("train-resume-no-disp-net", _resume_from(lambda p: p.pop("disp_net"))),
    Case("train-resume-size-mismatch", _resume_from(_wider_disp_net)),
    Case("train-empty-train-list", _empty_train_list),
    Case("train-missing-depth", _missing_depth),
    Case("train-out-is-a-file", _out_is_a_file),
    Case("train-config-is-a-checkpoint", _config_is_a_checkpoint),
    Case("train-resume-a-checkpoint-file", _resume_a_file),
    Case("train-out-is-data", _out_in_data("")),
    Case("train-out-inside-data", _out_in_data("runs/a")),
    Case("train-list-target-past-end", _list_target_past_end("train", "seq_02 7\n")),
    Case("train-list-target-beyond-sequence", _list_target_past_end("train", "seq_02 40\n")),
    Case("train-list-target-before-start", _list_target_past_end("train", "seq_02 0\n")),
    Case("train-val-list-target-past-end", _list_target_past_end("val", "seq_02 3\nseq_02 7\n")),
    Case("train-device-named-as-typed", _typed_option("--device", "banana",
                                                      names="--device banana: expected")),
    Case("train-seed-override-past-2-32", _with_override(f"train.seed={2**64}")),
]
