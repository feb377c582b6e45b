import os
import pickle

import pytest
import torch

from egodepth.checkpoint import load_checkpoint, save_checkpoint
from egodepth.config import Config
from egodepth.errors import InputError


class Evil:
    def __reduce__(self):
        return (os.system, ("touch /tmp/egodepth_pwned",))


def test_round_trip(tmp_path):
    payload = {"config": Config().to_dict(), "disp_net": {"w": torch.arange(3.0)}, "step": 7}
    save_checkpoint(tmp_path / "a.pt", payload)
    back = load_checkpoint(tmp_path / "a.pt")
    assert back["step"] == 7 and torch.equal(back["disp_net"]["w"], torch.arange(3.0))
    assert [p.name for p in tmp_path.iterdir()] == ["a.pt"]  # no temp file left behind


def test_loading_never_executes_code(tmp_path):
    torch.save({"config": {}, "x": Evil()}, tmp_path / "evil.pt")
    with pytest.raises(InputError, match="evil.pt"):
        load_checkpoint(tmp_path / "evil.pt")
    assert not os.path.exists("/tmp/egodepth_pwned")


def test_a_refusal_says_why_and_never_advises_loading_unsafely(tmp_path, recwarn):
    torch.save({"config": {}, "x": Evil()}, tmp_path / "evil.pt")
    with open(tmp_path / "raw.pt", "wb") as f:  # plain pickle: torch warns on its protocol
        pickle.dump({"config": {}, "x": Evil()}, f)
    for name in ("evil.pt", "raw.pt"):
        with pytest.raises(InputError) as err:
            load_checkpoint(tmp_path / name)
        message = str(err.value)
        assert message.startswith(str(tmp_path / name)) and "could run code" in message
        assert "weights_only" not in message and "\n" not in message
    assert not [w for w in recwarn if "pickle" in str(w.message)]
    assert not os.path.exists("/tmp/egodepth_pwned")


def test_a_checkpoint_from_a_newer_format_is_refused(tmp_path):
    save_checkpoint(tmp_path / "a.pt", {"config": {}, "step": 1})
    payload = torch.load(tmp_path / "a.pt", weights_only=True)
    torch.save({**payload, "format_version": 999}, tmp_path / "a.pt")
    with pytest.raises(InputError, match=r"a\.pt: checkpoint format 999, this egodepth reads"):
        load_checkpoint(tmp_path / "a.pt")


def test_failed_write_keeps_the_previous_checkpoint(tmp_path):
    save_checkpoint(tmp_path / "last.pt", {"config": {}, "step": 1})
    with pytest.raises((pickle.PicklingError, AttributeError)):
        save_checkpoint(tmp_path / "last.pt", {"config": {}, "bad": lambda: 0})
    assert load_checkpoint(tmp_path / "last.pt")["step"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]


def test_truncated_or_missing_file_is_an_input_error(tmp_path):
    save_checkpoint(tmp_path / "a.pt", {"config": {}, "w": torch.zeros(1000)})
    data = (tmp_path / "a.pt").read_bytes()
    (tmp_path / "b.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="b.pt"):
        load_checkpoint(tmp_path / "b.pt")
    with pytest.raises(InputError, match="not found"):
        load_checkpoint(tmp_path / "c.pt")


def _model_payload(**config) -> dict:
    from egodepth.config import load_config
    from egodepth.models import build_disp_net, build_pose_net

    cfg = load_config(None, [f"{k}={v}" for k, v in {"model.width": 0.25, **config}.items()])
    return {
        "config": cfg.to_dict(),
        "disp_net": build_disp_net(cfg).state_dict(),
        "pose_net": build_pose_net(cfg).state_dict(),
    }


def test_load_models_names_the_file_when_the_structure_is_wrong(tmp_path):
    from egodepth.checkpoint import load_models

    ok = _model_payload()
    save_checkpoint(tmp_path / "ok.pt", ok)
    assert load_models(tmp_path / "ok.pt")[2].model.width == 0.25
    wider = _model_payload(**{"model.width": 0.5})
    broken = {
        "no_disp.pt": ({**ok, "disp_net": None}, "no 'disp_net' state dict"),
        "no_pose.pt": ({k: v for k, v in ok.items() if k != "pose_net"}, "'pose_net'"),
        "mismatch.pt": ({**ok, "pose_net": wider["pose_net"]}, "'pose_net' weights do not fit"),
        "bad_config.pt": ({**ok, "config": {"model": {"width": 0.0}}}, r"model\.width=0\.0"),
        "odd_config.pt": ({**ok, "config": [1]}, "config: expected a mapping"),
    }
    for name, (payload, match) in broken.items():
        save_checkpoint(tmp_path / name, payload)
        with pytest.raises(InputError, match=rf"{name}: .*{match}"):
            load_models(tmp_path / name)


def test_a_run_folder_means_its_last_checkpoint_and_outputs_name_it(tmp_path):
    from egodepth.checkpoint import checkpoint_record, resolve_checkpoint

    base = {"config": Config().to_dict(), "best_metric_name": "val/photometric",
            "best_metric": 0.25}
    save_checkpoint(tmp_path / "best.pt", {**base, "step": 4, "saved_as": "best"})
    with pytest.raises(InputError, match="no last.pt.*best.pt"):  # never best.pt silently
        resolve_checkpoint(tmp_path)
    save_checkpoint(tmp_path / "last.pt", {**base, "step": 9, "saved_as": "last"})
    assert resolve_checkpoint(tmp_path) == tmp_path / "last.pt"
    assert load_checkpoint(tmp_path)["step"] == 9
    assert checkpoint_record(tmp_path) == {
        "file": str(tmp_path / "last.pt"), "step": 9, "saved_as": "last"}
    assert checkpoint_record(tmp_path / "best.pt") == {
        "file": str(tmp_path / "best.pt"), "step": 4, "saved_as": "best",
        "selected_on": "val/photometric", "selected_value": 0.25}
