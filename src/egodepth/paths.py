"""The output folder a command writes into, and the record of what it wrote there."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path

from egodepth.errors import InputError

# Folders output_dir created inside `removed_if_empty_on_failure`, innermost last; None outside.
_created: list[Path] | None = None


def output_dir(path: str | Path, option: str = "--out") -> Path:
    """Create `path` (and its parents) as an output folder, or raise InputError naming it.

    Called before any work, so an --out that is an existing file (or under one, or not
    writable) is one line and exit 2 instead of a FileExistsError traceback,
    and the file is left as it was.
    """
    path = Path(path)
    try:
        if path.exists() and not path.is_dir():
            raise InputError(f"{option} {path}: exists and is not a folder")
    except OSError as exc:  # a name too long for the file system
        raise InputError(f"{option} {path}: not a usable path ({exc.strerror})") from None
    missing = [p for p in (path, *path.parents) if not p.exists()]
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a parent is a file, no permission, read-only file system
        reason = exc.strerror or type(exc).__name__
        raise InputError(f"{option} {path}: cannot create the folder ({reason})") from None
    if _created is not None:
        _created.extend(reversed(missing))  # outermost first, so undone innermost first
    return path


def refuse_output_inside(out: str | Path, inputs: dict[str, str | Path | None],
                         option: str = "--out") -> None:
    """InputError when the output folder `out` is one of the input folders or lies inside
    one: `inputs` maps the option that named each input (`--root`, `--data`) to its path.

    A command's results inside what it reads mix into that input: the next `prepare` of a
    KITTI root, or `infer` of a folder, would find them there as data. Symbolic links are
    followed, so another name for the same folder is refused too. Inputs that are not
    folders (a checkpoint, a file list) are skipped; a missing one is its command's error.
    """
    try:
        target = Path(out).resolve()
    except (OSError, RuntimeError):  # an unusable name: output_dir says so
        return
    for flag, given in inputs.items():
        if given is None:
            continue
        try:
            folder = Path(given).resolve()
            if not folder.is_dir():
                continue
        except (OSError, RuntimeError):
            continue
        if target == folder or folder in target.parents:
            where = "is" if target == folder else "lies inside"
            raise InputError(f"{option} {out}: {where} the input {flag} {given} (expected an "
                             "output folder outside what the command reads)")


@contextlib.contextmanager
def removed_if_empty_on_failure() -> Iterator[None]:
    """Undo the folders output_dir creates in this block if the block raises and they are
    still empty.

    A command checks its --out before its inputs (so a bad --out costs nothing), which
    means a refused input would otherwise leave a new, empty --out behind. Only empty
    folders this block created are removed (os.rmdir refuses anything else), so whatever
    a failed command did write stays where it is.
    """
    global _created
    outer, _created = _created, []
    try:
        yield
    except BaseException:
        for folder in reversed(_created):
            with contextlib.suppress(OSError):  # not empty, or already gone
                folder.rmdir()
        raise
    finally:
        _created = outer


# What a command wrote into its output folder last time (`owned_outputs`).
OUTPUTS_RECORD = ".egodepth-outputs.json"


def _files(folder: Path) -> dict[str, tuple[int, int]]:
    """Relative path -> (mtime_ns, size) of every file under `folder`, the record aside."""
    found = {}
    for root, _, names in os.walk(folder):
        for name in names:
            path = Path(root) / name
            rel = path.relative_to(folder).as_posix()
            if rel != OUTPUTS_RECORD:
                st = path.stat()
                found[rel] = (st.st_mtime_ns, st.st_size)
    return found


def _recorded(out: Path) -> list[str]:
    try:
        files = json.loads((out / OUTPUTS_RECORD).read_text()).get("files", [])
    except (OSError, ValueError, AttributeError):
        return []
    return [f for f in files if isinstance(f, str) and ".." not in Path(f).parts]


@contextlib.contextmanager
def owned_outputs(out: Path, command: str, source: str) -> Iterator[None]:
    """A command owns what it writes into `out`: entering, the files its previous run there
    recorded are removed (so a reused --out never mixes another checkpoint's or input's
    snippets, maps or figures into this run's), and leaving, even by an error, the files
    this block wrote are recorded in OUT/OUTPUTS_RECORD. Files it did not write (a user's
    own) are never touched. Enter it after the inputs are checked, right before writing."""
    out = Path(out)
    for rel in _recorded(out):
        path = out / rel
        with contextlib.suppress(OSError):
            path.unlink()
        for parent in path.parents:  # the folders it leaves empty
            if parent == out or out not in parent.parents:
                break
            with contextlib.suppress(OSError):
                parent.rmdir()
    before = _files(out)
    try:
        yield
    finally:
        written = sorted(rel for rel, st in _files(out).items() if before.get(rel) != st)
        record = {"command": command, "source": source, "files": written}
        (out / OUTPUTS_RECORD).write_text(json.dumps(record, indent=1) + "\n")
