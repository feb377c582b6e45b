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
