import re

import pytest

from egodepth.config import Config, config_from_dict, load_config, save_config
from egodepth.errors import InputError


def test_defaults_are_the_papers_settings():
    cfg = load_config()
    assert (cfg.loss.smooth_weight, cfg.loss.mask_reg_weight, cfg.loss.bf_weight) == (0.1,) * 3
    assert (cfg.optim.lr, cfg.optim.beta1, cfg.optim.batch_size) == (2e-4, 0.9, 4)
    assert (cfg.data.height, cfg.data.width, cfg.data.snippet_length) == (128, 416, 3)


def test_yaml_then_overrides(tmp_path):
    preset = tmp_path / "p.yaml"
    preset.write_text("variant: attention\noptim:\n  lr: 0.001\ndata:\n  height: 64\n")
    cfg = load_config(preset, ["optim.lr=0.005", "data.augment.flip=false"])
    assert cfg.variant == "attention" and cfg.optim.lr == 0.005
    assert cfg.data.height == 64 and cfg.data.augment.flip is False
    assert cfg.uses_attention and not cfg.uses_explainability and not cfg.uses_bf


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["optim.lrr=1"], "lrr"),
        (["optim.lr=fast"], "lr"),
        (["variant=bff"], "variant"),
        (["model.rotation=rodrigues"], "rotation"),
        (["optim.lr"], "key=value"),
    ],
)
def test_bad_overrides_are_input_errors(overrides, match):
    with pytest.raises(InputError, match=match):
        load_config(None, overrides)


def test_missing_file_names_it(tmp_path):
    with pytest.raises(InputError, match="nope.yaml"):
        load_config(tmp_path / "nope.yaml")


def test_variants_switch_the_right_parts():
    flags = {
        v: (c.uses_explainability, c.uses_attention, c.uses_bf)
        for v in ("baseline", "bf", "attention", "bf_attention")
        for c in [load_config(None, [f"variant={v}"])]
    }
    assert flags == {
        "baseline": (True, False, False),
        "bf": (True, False, True),
        "attention": (False, True, False),
        "bf_attention": (False, True, True),
    }


def test_round_trip_through_dict_and_yaml(tmp_path):
    cfg = load_config(None, ["variant=bf", "model.width=0.5"])
    assert config_from_dict(cfg.to_dict()) == cfg
    save_config(cfg, tmp_path / "c.yaml")
    assert load_config(tmp_path / "c.yaml") == cfg
    assert isinstance(cfg, Config)


@pytest.mark.parametrize(
    "override",
    [
        "optim.batch_size=0",
        "optim.lr=-1",
        "optim.lr=nan",
        "optim.lr=inf",
        "optim.beta2=1",
        "optim.grad_clip_disp=-1",
        "optim.grad_clip_pose=-1",
        "loss.logit_barrier=-1",
        "model.width=0",
        "model.pose_rotation_scale=-0.2",
        "model.pose_contrast_window=8",  # even: the window would not be symmetric
        "model.pose_contrast_window=1",
        "model.pose_passes=0",
        "loss.pose_passes=0",
        "loss.bf_weight=-0.1",
        "loss.ssim_weight=1.5",
        "loss.num_scales=5",
        "data.num_workers=-1",
        "data.height=8",  # 4 scales halve 8 pixels to 1: a NaN smoothness term
        "train.max_steps=-5",
        "train.max_steps=0",
        "train.val_every=-1",
        "train.val_batches=0",
        "train.log_every=0",
        "train.minutes=-1",
        "train.seed=-1",
        "loss.automask=true",  # needs loss.min_reprojection
        "loss.mirror_consistency=0.3",  # needs model.pose_mirrored
    ],
)
def test_out_of_range_values_name_the_override(override):
    with pytest.raises(InputError, match=rf"^override {re.escape(override)}: expected "):
        load_config(None, [override])


def test_edges_of_the_ranges_are_accepted():
    cfg = load_config(
        None,
        ["optim.batch_size=1", "loss.bf_weight=0", "loss.ssim_weight=1", "train.val_every=0",
         "train.checkpoint_every=0", "loss.num_scales=1", "data.height=2", "data.width=2"],
    )
    assert (cfg.optim.batch_size, cfg.loss.num_scales, cfg.data.height) == (1, 1, 2)


def test_a_wrong_override_is_named_not_the_preset(tmp_path):
    preset = tmp_path / "p.yaml"
    preset.write_text("optim:\n  lr: 0.001\n")
    for override in ("optim.lr=abc", "optim.lr=[1,", "optim.lr=-1", "variant=${nope}"):
        with pytest.raises(InputError) as err:
            load_config(preset, ["train.max_steps=3", override])
        assert str(err.value).startswith(f"override {override}: "), str(err.value)
        assert "p.yaml" not in str(err.value)
    # the last override of a key decides, so it is the one named
    with pytest.raises(InputError, match=r"^override optim.lr=0: "):
        load_config(preset, ["optim.lr=-1", "optim.lr=0"])
    assert load_config(preset, ["optim.lr=-1", "optim.lr=0.5"]).optim.lr == 0.5


def test_a_bad_value_in_the_preset_names_the_file_and_key(tmp_path):
    preset = tmp_path / "p.yaml"
    preset.write_text("optim:\n  batch_size: 0\n")
    with pytest.raises(InputError, match=r"p\.yaml: optim\.batch_size=0: expected an integer"):
        load_config(preset)
    assert load_config(preset, ["optim.batch_size=2"]).optim.batch_size == 2


@pytest.mark.parametrize(
    "content, match",
    [
        (b"optim:\n  lr: [1,\n", r"not valid YAML \(.* at line 3\)"),
        (b"variant: bf\n  x: 1\n", "not valid YAML"),
        (b"- variant\n- bf\n", "expected a YAML mapping .*got a list"),
        (b"42\n", "expected a YAML mapping .*got a scalar"),
        (b"\x89PNG\r\n\x1a\n\x00\x00", "not UTF-8 text"),
        (b"variant: bf\x00\n", "not valid YAML"),
    ],
)
def test_a_preset_that_is_not_a_yaml_mapping_is_named(tmp_path, content, match):
    preset = tmp_path / "p.yaml"
    preset.write_bytes(content)
    with pytest.raises(InputError, match=rf"^{re.escape(str(preset))}: {match}"):
        load_config(preset)


def test_config_from_dict_rejects_what_does_not_fit():
    with pytest.raises(InputError, match="config: expected a mapping"):
        config_from_dict([1, 2])
    with pytest.raises(InputError, match="config: foo"):
        config_from_dict({"foo": 1})
    with pytest.raises(InputError, match=r"config: optim\.lr=-1\.0: expected"):
        config_from_dict({"optim": {"lr": -1.0}})


def test_a_removed_option_loads_at_todays_value_and_is_refused_at_another(tmp_path):
    """config.REMOVED: what the study measured and did not adopt. A checkpoint's or a run's
    config that holds today's behaviour still loads; another value names the commit."""
    from egodepth.config import REMOVED, REMOVED_AT

    cfg = load_config(None, ["variant=bf"])
    old = cfg.to_dict()
    old["model"]["pose_coordinates"] = False
    old["loss"]["bf_input"] = "mirror"
    old["train"]["ema_decay"] = 0.0
    assert config_from_dict(old) == cfg
    assert load_config(None, ["loss.bf_input=mirror"]) == load_config(None)
    old["loss"]["bf_input"] = "swap"
    with pytest.raises(InputError, match=rf"^config: loss.bf_input=swap: removed .*{REMOVED_AT}"):
        config_from_dict(old)
    with pytest.raises(InputError, match=r"^override model.pose_coordinates=true: removed "):
        load_config(None, ["model.pose_coordinates=true"])
    (tmp_path / "old.yaml").write_text("data:\n  augment:\n    relight: 0.5\n")
    with pytest.raises(InputError, match=r"old.yaml: data.augment.relight=0.5: removed "):
        load_config(tmp_path / "old.yaml")
    # none of them is a field any more
    for key in REMOVED:
        *sections, name = key.split(".")
        node = cfg
        for part in sections:
            node = getattr(node, part)
        assert not hasattr(node, name), key
