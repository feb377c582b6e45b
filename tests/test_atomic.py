import os
import threading

import pytest

from egodepth import atomic


def test_concurrent_writers_of_one_file_never_collide(tmp_path):
    # two runs started side by side prepare the same folder: every writer renames its own
    # temporary file, so each call succeeds and the file holds one writer's whole text
    path = tmp_path / "sub" / "train.txt"
    texts = [f"{i}\n" * 20_000 for i in range(8)]
    errors = []

    def write(text):
        try:
            for _ in range(20):
                atomic.write_text(path, text)
        except Exception as exc:  # what one shared .train.txt.tmp raised (FileNotFoundError)
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(t,)) for t in texts]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert path.read_text() in texts
    assert [p.name for p in path.parent.iterdir()] == ["train.txt"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "summary.json"
    atomic.write_text(path, "old\n")

    def fail(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        atomic.write_bytes(path, b"new\n")
    assert path.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]
