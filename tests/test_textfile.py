import pytest

from egodepth.errors import InputError
from egodepth.textfile import read_text


def test_text_files_that_are_not_text_are_input_errors(tmp_path):
    good = tmp_path / "calib.txt"
    good.write_text("P2: 1 2 3\n")
    assert read_text(good, "a calibration file") == "P2: 1 2 3\n"
    bad = tmp_path / "latin1.txt"
    bad.write_bytes("P2: caf\xe9\n".encode("latin-1"))
    with pytest.raises(InputError, match=r"latin1.txt: not UTF-8 text \(byte 7\); expected a c"):
        read_text(bad, "a calibration file")
    with pytest.raises(InputError, match="is a folder; expected a list"):
        read_text(tmp_path, "a list")
    with pytest.raises(InputError, match="nope.txt: not found"):
        read_text(tmp_path / "nope.txt", "a list")
