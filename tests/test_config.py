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
