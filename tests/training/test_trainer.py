import json
import math
import os
import shutil
import signal
import socket
from pathlib import Path

import pytest
import torch
from tiny_data import TINY, fake_datasets, tiny_config, write_prepared

from egodepth.checkpoint import load_checkpoint, load_models
from egodepth.cli import main
from egodepth.config import load_config
from egodepth.training import environment, trainer
from egodepth.training.sampler import EpochBatchSampler
from egodepth.training.system import DepthPoseSystem
from egodepth.training.trainer import TrainingDiverged, train

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture
def fake_data(monkeypatch):
    monkeypatch.setattr(trainer, "build_datasets", fake_datasets())


def _weights(path):
    p = load_checkpoint(path)
    return {f"{net}.{k}": v for net in ("disp_net", "pose_net") for k, v in p[net].items()}


def test_sampler_epochs_are_permutations_sharded_and_resumable():
    s = EpochBatchSampler(10, 2, seed=3)
    s.set_epoch(0)
    e0 = [i for b in s for i in b]
    assert sorted(e0) == list(range(10)) and e0 != list(range(10))
    s.set_epoch(1)
    assert [i for b in s for i in b] != e0  # a fresh order each epoch
    s.set_epoch(0, start_batch=3)
    assert [i for b in s for i in b] == e0[6:]  # position (epoch, batch) resumes exactly
    shards = [EpochBatchSampler(10, 2, seed=3, rank=r, world_size=3) for r in range(3)]
    for sh in shards:
        sh.set_epoch(0)
    got = [[i for b in sh for i in b] for sh in shards]
    assert all(len(g) == 4 for g in got)  # ceil(10/3)=4 per rank, 2 batches each
    assert set().union(*map(set, got)) <= set(range(10))
    assert len({i for g in got for i in g}) >= 9  # padding repeats at most 2 samples


@pytest.fixture(scope="module")
def tiny_world(tmp_path_factory):
    """A prepared folder from a rendered synthetic world: 2 drives x 10 frames at 96x32,
    with ground-truth depth and poses (so validation computes depth and pose errors)."""
    from egodepth.data.prepare import prepare_kitti_raw
    from egodepth.synth import synthesize

    root = tmp_path_factory.mktemp("world")
    synthesize(root / "raw", layout="raw", drives=2, frames=10, size=(96, 32), velodyne=False)
    prepare_kitti_raw(
        root / "raw", root / "prepared", size=(32, 96), cameras=(2,), test_scenes=None
    )
    return root / "prepared"


@pytest.mark.parametrize("variant", ["baseline", "bf", "attention", "bf_attention"])
def test_each_variant_trains_on_a_tiny_world(tiny_world, tmp_path, variant):
    cfg = tiny_config(variant, "train.val_every=2", f"data.root={tiny_world}")
    result = train(cfg, tmp_path, progress=False)
    assert result.steps == 3 and result.stopped_by == "steps"
    assert result.last_checkpoint == tmp_path / "last.pt"
    assert result.best_checkpoint == tmp_path / "best.pt"
    assert load_config(tmp_path / "config.yaml") == cfg
    payload = load_checkpoint(result.last_checkpoint)
    # 9 training snippets, batch 2: 4 batches an epoch, 3 steps taken
    assert payload["step"] == 3 and payload["data_position"] == {"epoch": 0, "batch": 3}
    disp_net, pose_net, cfg2 = load_models(result.last_checkpoint)
    assert cfg2.variant == variant
    # the saved weights are trained ones, not the seeded initialisation
    torch.manual_seed(cfg.train.seed)
    _, init_disp, init_pose = trainer.build_system(cfg)
    for init, trained in ((init_disp, disp_net), (init_pose, pose_net)):
        pairs = zip(init.state_dict().values(), trained.state_dict().values(), strict=True)
        assert any(not torch.equal(a, b) for a, b in pairs)
    assert ("val/bf" in result.metrics) == cfg.uses_bf
    for key in ("val/total", "val/photometric", "val/abs_rel", "val/a1", "val/pose_trans_rmse"):
        assert math.isfinite(result.metrics[key]), key
    assert 0 <= result.metrics["val/a1"] <= 1
    assert 0 <= result.metrics["val/disp_at_cap"] <= 1
    assert 0 <= result.metrics["val/disp_at_floor"] <= 1
    for axis in ("tx", "tz", "yaw"):
        assert math.isfinite(result.metrics[f"val/gain_{axis}"]), axis
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path)).Reload().Tags()
    mask = "images/attention" if cfg.uses_attention else "images/explainability"
    for tag in ("images/target", "images/disp", "images/warped_sources", "images/photo_error"):
        assert tag in events["images"], tag
    assert mask in events["images"]
    terms = ["photometric", "smoothness", "mask_reg"] + (["bf"] if cfg.uses_bf else [])
    for tag in ["total", "lr", "samples_per_s", "grad_norm_disp", "grad_norm_pose", *terms]:
        assert f"train/{tag}" in events["scalars"], tag
    assert "val/abs_rel" in events["scalars"]
    assert "val/gain_yaw" in events["scalars"] and "val/disp_at_cap" in events["scalars"]
    assert "val/disp_at_floor" in events["scalars"]


def test_resume_is_exact_and_needs_the_rng(fake_data, tmp_path, monkeypatch):
    # 6 snippets, batch 2: 3 batches an epoch, so stopping at step 2 is mid-epoch and the
    # straight run crosses an epoch boundary; the brightness augmentation draws from the
    # global RNG, which the checkpoint must restore; the lr decays at step 3.
    base = ["train.checkpoint_every=2", "optim.lr_decay_steps=3"]
    straight = train(tiny_config("bf", *base, "train.max_steps=4"), tmp_path / "a", progress=False)
    first = train(tiny_config("bf", *base, "train.max_steps=2"), tmp_path / "b", progress=False)
    assert first.steps == 2
    assert load_checkpoint(tmp_path / "b" / "last.pt")["data_position"] == {
        "epoch": 0,
        "batch": 2,
    }
    shutil.copytree(tmp_path / "b", tmp_path / "c")
    resumed = train(
        tiny_config("bf", *base, "train.max_steps=4"), tmp_path / "b", resume=True, progress=False
    )
    assert straight.steps == resumed.steps == 4
    wa, wb = _weights(straight.last_checkpoint), _weights(resumed.last_checkpoint)
    assert max(float((wa[k] - wb[k]).abs().max()) for k in wa) <= 1e-7
    pa, pb = load_checkpoint(straight.last_checkpoint), load_checkpoint(resumed.last_checkpoint)
    assert pa["scheduler"] == pb["scheduler"] and pa["scheduler"]["last_epoch"] == 4
    assert torch.equal(pa["rng"][0]["torch"], pb["rng"][0]["torch"])
    # each start says where it ran: the fresh one at step 0, the resume at step 2
    lines = (tmp_path / "b" / "environment.jsonl").read_text().splitlines()
    starts = [json.loads(s) for s in lines]
    assert [s["step"] for s in starts] == [0, 2]
    assert starts[1] == {**starts[0], "step": 2}
    assert starts[0]["cpu"] == environment.cpu_model() and starts[0]["device"] == "cpu"
    assert starts[0]["threads"] == torch.get_num_threads() and starts[0]["world_size"] == 1
    assert environment.last(tmp_path / "b") == starts[1]
    assert environment.last(tmp_path / "nowhere") is None

    # the check can fail: resume without restoring the RNG and the weights diverge
    monkeypatch.setattr(trainer, "set_rng_state", lambda state: None)
    unseeded = train(
        tiny_config("bf", *base, "train.max_steps=4"), tmp_path / "c", resume=True, progress=False
    )
    wc = _weights(unseeded.last_checkpoint)
    assert max(float((wa[k] - wc[k]).abs().max()) for k in wa) > 1e-6


def _nan_at(monkeypatch, step: int, term: str):
    calls = {"n": 0}
    forward = DepthPoseSystem.forward

    def poisoned(self, batch):
        out = forward(self, batch)
        if self.training:
            calls["n"] += 1
            if calls["n"] == step:
                out.terms[term] = out.terms[term] * float("nan")
                out.total = out.total + out.terms[term]
        return out

    monkeypatch.setattr(DepthPoseSystem, "forward", poisoned)


def test_nan_guard_names_step_and_term_and_keeps_last_good_checkpoint(
    fake_data, tmp_path, monkeypatch
):
    _nan_at(monkeypatch, step=3, term="smoothness")
    cfg = tiny_config("baseline", "train.max_steps=4", "train.checkpoint_every=2")
    with pytest.raises(TrainingDiverged) as err:
        train(cfg, tmp_path, progress=False)
    assert err.value.step == 3 and err.value.term == "smoothness"
    assert "step 3" in str(err.value) and "smoothness" in str(err.value)
    assert load_checkpoint(tmp_path / "last.pt")["step"] == 2


def test_cli_nan_exit_is_one_line_and_nonzero(fake_data, tmp_path, monkeypatch, capsys):
    _nan_at(monkeypatch, step=2, term="photometric")
    args = ["train", "--config", "cpu_small", "--data", str(tmp_path / "data"), "--out"]
    args += [str(tmp_path / "run"), "--device", "cpu", "--no-progress"]
    args += ["model.width=0.25", "data.height=32", "data.width=96", "data.num_workers=0"]
    args += ["data.snippet_length=3"]  # the fake data carry 3-frame snippets
    args += ["optim.batch_size=2", "train.max_steps=3"]
    assert main(args) == 3
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "step 2" in err and "photometric" in err


def test_interrupt_saves_and_resumes(fake_data, tmp_path, monkeypatch):
    calls = {"n": 0}
    forward = DepthPoseSystem.forward

    def ctrl_c_at_step_2(self, batch):
        if self.training:
            calls["n"] += 1
            if calls["n"] == 2:
                os.kill(os.getpid(), signal.SIGINT)
        return forward(self, batch)

    monkeypatch.setattr(DepthPoseSystem, "forward", ctrl_c_at_step_2)
    cfg = tiny_config("attention", "train.max_steps=3")
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN when run in the background (nohup)
    result = train(cfg, tmp_path, progress=False)
    assert result.stopped_by == "interrupt" and result.steps == 2
    assert load_checkpoint(tmp_path / "last.pt")["step"] == 2
    assert signal.getsignal(signal.SIGINT) is before  # the trainer restores the handler
    monkeypatch.setattr(DepthPoseSystem, "forward", forward)
    assert train(cfg, tmp_path, resume=True, progress=False).steps == 3


def _leaves(tree, prefix=""):
    """(path, value) for every tensor and number of a nested checkpoint payload."""
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from _leaves(v, f"{prefix}{k}.")
    elif isinstance(tree, (list, tuple)):
        for i, v in enumerate(tree):
            yield from _leaves(v, f"{prefix}{i}.")
    else:
        yield prefix.rstrip("."), tree


def _same(x, y) -> bool:
    if isinstance(x, torch.Tensor):
        return torch.equal(x, y)
    if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
        return True  # a validation metric undefined in both runs (e.g. a correlation)
    return x == y


def _differences(a: dict, b: dict) -> list[str]:
    la, lb = dict(_leaves(a)), dict(_leaves(b))
    if la.keys() != lb.keys():
        return sorted(la.keys() ^ lb.keys())
    return [k for k in la if not _same(la[k], lb[k])]


def _signal_at(monkeypatch, signum: int, step: int) -> None:
    """Deliver `signum` to this process during the forward pass of training step `step`."""
    calls = {"n": 0}
    forward = DepthPoseSystem.forward

    def signalling(self, batch):
        if self.training:
            calls["n"] += 1
            if calls["n"] == step:
                os.kill(os.getpid(), signum)
        return forward(self, batch)

    monkeypatch.setattr(DepthPoseSystem, "forward", signalling)


@pytest.mark.parametrize("signum, at", [(signal.SIGINT, 2), (signal.SIGTERM, 3)])
def test_interrupt_and_resume_equals_an_uninterrupted_run(
    fake_data, tmp_path, monkeypatch, signum, at
):
    # 3 batches an epoch: a stop at step 2 is mid-epoch, at step 3 on the epoch boundary;
    # the augmentation draws from the global RNG, so a batch drawn and thrown away at the
    # stop shifts every later draw
    cfg = tiny_config("bf", "train.max_steps=5", "optim.lr_decay_steps=3")
    straight = train(cfg, tmp_path / "a", progress=False)
    with monkeypatch.context() as m:
        _signal_at(m, signum, at)
        stopped = train(cfg, tmp_path / "b", progress=False)
    assert stopped.stopped_by == "interrupt" and stopped.steps == at
    resumed = train(cfg, tmp_path / "b", resume=True, progress=False)
    assert resumed.steps == straight.steps == 5
    pa, pb = load_checkpoint(straight.last_checkpoint), load_checkpoint(resumed.last_checkpoint)
    assert {"disp_net", "pose_net", "optimizer", "scheduler", "rng"} <= pa.keys()
    assert _differences(pa, pb) == []


@pytest.mark.parametrize("clip_disp, clip_pose",
                         [(0.0, 0.0), (1e-3, 0.0), (0.0, 2e-3), (1e3, 1e-3)])
def test_grad_clip_bounds_each_networks_gradient_apart(fake_data, tmp_path, monkeypatch,
                                                       clip_disp, clip_pose):
    # what the optimizer steps with: each network's gradient at most its own clip, untouched
    # with 0; the norms reported are those before the clip
    seen = []
    clip_gradients = trainer._Trainer._clip_gradients

    def record(self):
        before = {k: float(v) for k, v in clip_gradients(self).items()}
        after = {k: float(torch.stack([p.grad.norm() for p in net.parameters()
                                       if p.grad is not None]).norm())
                 for k, net in (("disp", self.disp_net), ("pose", self.pose_net))}
        seen.append((before, after))
        return before

    monkeypatch.setattr(trainer._Trainer, "_clip_gradients", record)
    train(tiny_config("bf", "train.max_steps=3", "train.log_every=2",
                      f"optim.grad_clip_disp={clip_disp}", f"optim.grad_clip_pose={clip_pose}"),
          tmp_path, progress=False)
    assert len(seen) == 3
    for before, after in seen:
        for net, clip in (("disp", clip_disp), ("pose", clip_pose)):
            assert 1e-2 < before[net] < 1e3, net  # so that the small clips have work to do
            expected = before[net] if clip in (0, 1e3) else clip
            assert after[net] == pytest.approx(expected, rel=1e-4), net
    # the clipped steps are counted per log interval (steps 1-2, logged at 2); none for an
    # unclipped network
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path)).Reload()
    for net, clip in (("disp", clip_disp), ("pose", clip_pose)):
        tag = f"train/clipped_steps_{net}"
        if clip == 0:
            assert tag not in events.Tags()["scalars"], tag
        else:
            cut = 0.0 if clip == 1e3 else 2.0
            assert [(e.step, e.value) for e in events.Scalars(tag)] == [(2, cut)], tag


@pytest.mark.parametrize("level,acted", [(1e-4, 2.0), (1e6, 0.0)])
def test_steps_the_logit_barrier_acts_on_are_counted(fake_data, tmp_path, monkeypatch, level,
                                                     acted):
    # train/barrier_steps per log interval: every step for a band no logit stays in, none
    # for one every logit does; no tag without the barrier
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from egodepth.training import system

    monkeypatch.setattr(system, "LOGIT_BAND", level)
    train(tiny_config("baseline", "train.max_steps=3", "train.log_every=2",
                      "loss.logit_barrier=1"),
          tmp_path / "on", progress=False)
    events = EventAccumulator(str(tmp_path / "on")).Reload()
    assert [(e.step, e.value) for e in events.Scalars("train/barrier_steps")] == [(2, acted)]
    train(tiny_config("baseline", "train.max_steps=2", "train.log_every=2"), tmp_path / "off",
          progress=False)
    assert "train/barrier_steps" not in EventAccumulator(str(tmp_path / "off")).Reload().Tags()[
        "scalars"]


def test_cli_presets_and_errors(tmp_path, capsys):
    from egodepth.commands.train import preset_path

    assert preset_path("bf_attention").name == "bf_attention.yaml"
    assert load_config(preset_path("baseline.yaml")).variant == "baseline"
    paper = load_config(preset_path("bf"))
    assert (paper.optim.lr, paper.optim.beta1, paper.optim.batch_size) == (2e-4, 0.9, 4)
    assert (paper.data.height, paper.data.width, paper.data.snippet_length) == (128, 416, 3)
    assert paper.loss.smooth_weight == paper.loss.mask_reg_weight == paper.loss.bf_weight == 0.1
    assert main(["train", "--config", "nope", "--out", str(tmp_path)]) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["train", "--resume", str(tmp_path / "missing")]) == 2
    assert (
        main(
            [
                "train",
                "--out",
                str(tmp_path),
                "--precision",
                "16",
                "--device",
                "cpu",
                "--data",
                str(tmp_path / "data"),
            ]
        )
        == 2
    )
    assert "float16" in capsys.readouterr().err


def _cli_train(data, out, *extra) -> int:
    return main(["train", "--data", str(data), "--out", str(out), "--no-progress", *TINY, *extra])


def test_overrides_are_accepted_anywhere_on_the_command_line(tmp_path):
    data, run = write_prepared(tmp_path / "data"), tmp_path / "run"
    argv = ["train", "optim.lr=1e-3", "--data", str(data), "train.max_steps=1"]
    argv += ["--out", str(run), *TINY, "--no-progress", "train.max_steps=1", "optim.lr=3e-3"]
    assert main(argv) == 0
    cfg = load_config(run / "config.yaml")
    assert cfg.optim.lr == 3e-3 and cfg.train.max_steps == 1  # the last of a key wins
    assert load_checkpoint(run / "last.pt")["step"] == 1


def test_a_failed_resume_keeps_config_yaml_and_a_plain_resume_still_works(tmp_path, capsys):
    data, run = write_prepared(tmp_path / "data"), tmp_path / "run"
    assert _cli_train(data, run, "train.max_steps=2") == 0
    before = (run / "config.yaml").read_bytes()
    resume = ["train", "--resume", str(run), "--no-progress"]
    assert main([*resume, "model.width=0.5", "train.max_steps=3"]) == 2
    assert "model.width" in capsys.readouterr().err
    assert main([*resume, "model.rotation=quat", "train.max_steps=3"]) == 2
    assert "model.rotation" in capsys.readouterr().err
    assert (run / "config.yaml").read_bytes() == before
    assert main([*resume, "train.max_steps=3"]) == 0
    assert load_checkpoint(run / "last.pt")["step"] == 3
    assert load_config(run / "config.yaml").train.max_steps == 3  # rewritten once it loaded


def test_next_start_removes_temp_files_of_a_killed_checkpoint_write(tmp_path):
    data, run = write_prepared(tmp_path / "data"), tmp_path / "run"
    assert _cli_train(data, run, "train.max_steps=1") == 0
    # what kill -9 during save_checkpoint leaves: mkstemp's .<name>.<random>.tmp
    stale = [run / ".last.pt.k3x9q_1a.tmp", run / ".best.pt.zz01.tmp"]
    for f in stale:
        f.write_bytes(b"half a checkpoint")
    (run / "notes.tmp").write_text("not ours\n")
    assert main(["train", "--resume", str(run), "--no-progress", "train.max_steps=2"]) == 0
    assert not any(f.exists() for f in stale)
    assert (run / "notes.tmp").read_text() == "not ours\n"
    assert load_checkpoint(run / "last.pt")["step"] == 2


def _ddp_worker(rank: int, world: int, port: int, out_dir: str) -> None:
    os.environ.update(
        RANK=str(rank),
        WORLD_SIZE=str(world),
        LOCAL_RANK=str(rank),
        MASTER_ADDR="127.0.0.1",
        MASTER_PORT=str(port),
    )
    torch.set_num_threads(1)
    trainer.build_datasets = fake_datasets(n_train=8)
    built = []
    real_build = trainer.build_system
    trainer.build_system = lambda cfg: built.append(real_build(cfg)) or built[-1]
    train(tiny_config("bf_attention", "train.val_every=2"), Path(out_dir), progress=False)
    system = built[0][0]
    torch.save({k: v.clone() for k, v in system.state_dict().items()}, f"{out_dir}/rank{rank}.bin")


def test_ddp_two_processes_gloo(tmp_path):
    import torch.multiprocessing as mp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mp.spawn(_ddp_worker, args=(2, port, str(tmp_path)), nprocs=2, join=True)
    assert sorted(p.name for p in tmp_path.glob("*.pt")) == ["best.pt", "last.pt"]
    assert not list(tmp_path.glob(".*.tmp"))
    assert len(list(tmp_path.glob("events.out.tfevents.*"))) == 1  # rank 0 logs alone
    payload = load_checkpoint(tmp_path / "last.pt")
    assert payload["step"] == 3 and payload["world_size"] == 2 and len(payload["rng"]) == 2
    # 8 snippets over 2 ranks of batch 2: 2 batches an epoch, so step 3 is (epoch 1, batch 1)
    assert payload["data_position"] == {"epoch": 1, "batch": 1}
    # the ranks trained on different snippets (and augmentation draws) yet end with the same
    # weights, because DDP averaged their gradients; the checkpoint holds those weights
    r0, r1 = (torch.load(tmp_path / f"rank{r}.bin", weights_only=True) for r in (0, 1))
    assert all(torch.equal(r0[k], r1[k]) for k in r0)
    saved = payload["disp_net"]
    assert all(torch.equal(saved[k], r0[f"disp_net.{k}"]) for k in saved)
    assert not torch.equal(payload["rng"][0]["torch"], payload["rng"][1]["torch"])


def test_lr_factor_warms_up_linearly_then_decays_in_steps():
    from egodepth.config import OptimConfig
    from egodepth.training.trainer import lr_factor

    o = OptimConfig(warmup_steps=4, lr_decay_steps=10, lr_decay_gamma=0.5)
    assert [lr_factor(o, s) for s in range(5)] == [0.25, 0.5, 0.75, 1.0, 1.0]
    assert lr_factor(o, 10) == 0.5 and lr_factor(o, 25) == 0.25
    assert lr_factor(OptimConfig(), 12345) == 1.0


def test_a_resume_applies_the_optimizer_settings_its_config_records(tmp_path, capsys):
    """config.yaml edited (or an optim override) before --resume: the optimizer trains at
    the recorded rate, where load_state_dict had brought the saved one back."""
    data = write_prepared(tmp_path / "data")
    for name in ("plain", "edited"):
        assert _cli_train(data, tmp_path / name, "train.max_steps=2") == 0
    config = tmp_path / "edited" / "config.yaml"
    config.write_text(config.read_text().replace("lr: 0.0002", "lr: 0.05"))
    resume = ["train", "--no-progress", "train.max_steps=3", "--resume"]
    assert main([*resume, str(tmp_path / "plain")]) == 0
    capsys.readouterr()
    assert main([*resume, str(tmp_path / "edited")]) == 0
    assert "optim.lr 0.0002 -> 0.05 (applied from the config)" in capsys.readouterr().out
    plain, edited = (load_checkpoint(tmp_path / n / "last.pt") for n in ("plain", "edited"))
    assert [g["lr"] for g in edited["optimizer"]["param_groups"]] == [0.05]
    assert [g["lr"] for g in plain["optimizer"]["param_groups"]] == [2e-4]
    assert _differences({n: plain[n] for n in ("disp_net", "pose_net")},
                        {n: edited[n] for n in ("disp_net", "pose_net")}) != []
    assert load_config(config).optim.lr == 0.05


def test_a_second_training_into_a_busy_run_folder_is_refused(tmp_path, capsys):
    from egodepth.training.run_lock import run_folder_lock

    data, run = write_prepared(tmp_path / "data"), tmp_path / "run"
    with run_folder_lock(run):  # another process training there
        assert _cli_train(data, run, "train.max_steps=1") == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"{run}: another egodepth train is writing" in err[0]
        assert f"pid {os.getpid()}" in err[0]
        assert sorted(p.name for p in run.iterdir()) == [".lock"]  # nothing of the second
    assert not run.exists() or list(run.iterdir()) == []
    assert _cli_train(data, run, "train.max_steps=1") == 0  # the lock goes with its holder
    assert not (run / ".lock").exists()


@pytest.mark.parametrize("select_on, metric", [("photometric", "val/photometric"),
                                               ("abs_rel", "val/abs_rel")])
def test_best_pt_is_chosen_on_the_metric_train_select_on_names(tiny_world, tmp_path, select_on,
                                                               metric):
    cfg = tiny_config("baseline", "train.val_every=1", f"data.root={tiny_world}",
                      f"train.select_on={select_on}")
    train(cfg, tmp_path, progress=False)
    best, last = load_checkpoint(tmp_path / "best.pt"), load_checkpoint(tmp_path / "last.pt")
    assert (best["saved_as"], last["saved_as"]) == ("best", "last")
    assert best["best_metric_name"] == metric and best["config"]["train"]["select_on"] == select_on
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    # best.pt holds the validation that scored lowest on that metric
    events = EventAccumulator(str(tmp_path)).Reload().Scalars(metric)
    lowest = min(events, key=lambda e: e.value)
    assert best["step"] == lowest.step and math.isclose(best["best_metric"], lowest.value,
                                                        rel_tol=1e-6)


def test_selecting_on_abs_rel_without_ground_truth_depth_is_refused(tmp_path, capsys):
    data = write_prepared(tmp_path / "data", depth=False)
    shutil.rmtree(data / "seq_02" / "depth")
    (data / "val.txt").write_text("seq_02 3\n")
    assert _cli_train(data, tmp_path / "run", "train.select_on=abs_rel") == 2
    err = capsys.readouterr().err
    assert "train.select_on=abs_rel" in err and "ground-truth" in err
