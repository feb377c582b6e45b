"""Permission denied and other refusals of the file system (issue #51): one line naming the
file, exit 2, nothing written. The tests run as root, where chmod provokes nothing, so the
refusal is monkeypatched in: reading one named file, or creating a folder under one."""

from __future__ import annotations

import errno
import sys
from pathlib import Path

import pytest
from bad_input.case import visible_lines

from egodepth.cli import main

sys.path.insert(0, str(Path(__file__).resolve().parent / "data"))
sys.path.insert(0, str(Path(__file__).resolve().parent / "training"))
from kitti_fixtures import make_drive  # noqa: E402
from tiny_data import TINY, write_prepared  # noqa: E402

DATE = "2011_09_26"


def _one_line(capsys, rc: int) -> str:
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = visible_lines(err)
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture
def unreadable(monkeypatch):
    """unreadable(name): reading any file called `name` raises PermissionError."""
    names: set[str] = set()
    read_bytes, read_text, open_ = Path.read_bytes, Path.read_text, Path.open

    def denied(path: Path) -> None:
        if Path(path).name in names:
            raise PermissionError(errno.EACCES, "Permission denied", str(path))

    def patched_bytes(self):
        denied(self)
        return read_bytes(self)

    def patched_text(self, *a, **k):
        denied(self)
        return read_text(self, *a, **k)

    def patched_open(self, *a, **k):
        denied(self)
        return open_(self, *a, **k)

    monkeypatch.setattr(Path, "read_bytes", patched_bytes)
    monkeypatch.setattr(Path, "read_text", patched_text)
    monkeypatch.setattr(Path, "open", patched_open)
    return names.add


@pytest.fixture
def read_only(monkeypatch):
    """read_only(folder): creating anything under `folder` raises PermissionError."""
    folders: list[Path] = []
    mkdir = Path.mkdir

    def patched(self, *a, **k):
        if any(f == self or f in self.parents for f in folders) and not self.is_dir():
            raise PermissionError(errno.EACCES, "Permission denied", str(self))
        return mkdir(self, *a, **k)

    monkeypatch.setattr(Path, "mkdir", patched)
    return lambda folder: folders.append(Path(folder))


def _raw(tmp_path: Path) -> Path:
    make_drive(tmp_path / "raw", DATE, 1, frames=5)
    return tmp_path / "raw"


def _prepare(root: Path, out: Path, *more: str) -> list[str]:
    return ["prepare", "kitti-raw", "--root", str(root), "--out", str(out), "--size", "39x12",
            *more]


def test_unreadable_calibration_is_one_line(tmp_path, capsys, unreadable):
    root = _raw(tmp_path)
    unreadable("calib_cam_to_cam.txt")
    line = _one_line(capsys, main(_prepare(root, tmp_path / "out")))
    assert "calib_cam_to_cam.txt: cannot be read (Permission denied)" in line
    assert not (tmp_path / "out").exists()


def test_unreadable_split_list_is_one_line(tmp_path, capsys, unreadable):
    root = _raw(tmp_path)
    (tmp_path / "scenes.txt").write_text("2011_09_26_drive_0009\n")
    unreadable("scenes.txt")
    rc = main(_prepare(root, tmp_path / "out", "--test-scenes", str(tmp_path / "scenes.txt")))
    assert f"{tmp_path / 'scenes.txt'}: cannot be read (Permission denied)" in _one_line(capsys, rc)
    assert not (tmp_path / "out").exists()


def test_unreadable_train_list_is_one_line(tmp_path, capsys, unreadable, one_thread):
    data = write_prepared(tmp_path / "data")
    unreadable("train.txt")
    rc = main(["train", "--data", str(data), "--out", str(tmp_path / "run"), "--no-progress",
               *TINY])
    assert f"{data / 'train.txt'}: cannot be read (Permission denied)" in _one_line(capsys, rc)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("command", ["prepare", "train", "synth", "eval-pose"])
def test_out_under_a_read_only_parent_is_one_line(command, tmp_path, capsys, read_only):
    (tmp_path / "ro").mkdir()
    read_only(tmp_path / "ro")
    out = tmp_path / "ro" / "new" / "out"
    argv = {
        "prepare": lambda: _prepare(_raw(tmp_path), out),
        "train": lambda: ["train", "--data", str(write_prepared(tmp_path / "data")), "--out",
                          str(out), *TINY],
        "synth": lambda: ["synth", "--out", str(out), "--drives", "1", "--frames", "2",
                          "--size", "32x8", "--no-velodyne"],
        "eval-pose": lambda: ["eval-pose", "--predictions", str(tmp_path / "pred"),
                              "--kitti-odometry", str(tmp_path / "data"), "--out", str(out)],
    }[command]()
    (tmp_path / "data").mkdir(exist_ok=True)
    (tmp_path / "pred").mkdir(exist_ok=True)
    line = _one_line(capsys, main(argv))
    assert f"--out {out}: cannot create the folder (Permission denied)" in line
    assert list((tmp_path / "ro").iterdir()) == []


def test_an_os_error_anywhere_is_one_line(tmp_path, capsys, monkeypatch):
    """What no check saw coming (a disk that turns read-only mid-run): the system's reason
    and the file, exit 2, no traceback."""
    import egodepth.commands.synth as synth

    def run(args):
        raise OSError(errno.EROFS, "Read-only file system", str(tmp_path / "w" / "x.png"))

    monkeypatch.setattr(synth, "run", run)
    line = _one_line(capsys, main(["synth", "--out", str(tmp_path / "w")]))
    assert line.endswith(f"{tmp_path / 'w' / 'x.png'}: Read-only file system")
