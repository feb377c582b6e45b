"""docs/configuration.md, generated from the dataclasses of `egodepth.config.schema` and their
comments.

  python -m egodepth.config_reference > docs/configuration.md
  python -m egodepth.config_reference --check docs/configuration.md   # exit 1 if stale

A field's text is its `#` comments: the block of comment-only lines directly above it and
the comment on its own line(s), in source order, joined into one paragraph. The comments are
read from the module's source (`inspect.getsource`), so this works on an installed package
too; the presets are read from the packaged `egodepth/configs/*.yaml`.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import io
import sys
import tokenize
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path

from egodepth.config import schema as config_module

COMMAND = "python -m egodepth.config_reference > docs/configuration.md"
_PRAGMAS = ("noqa", "type:", "pragma", "fmt:")


@dataclass(frozen=True)
class FieldDoc:
    key: str  # dotted key, e.g. loss.ssim_weight
    type: str  # the annotation as written
    default: object  # the default value (a dataclass instance for a section)
    comment: str  # the field's comments, one paragraph ("" if it has none)
    owner: str  # the dataclass's name
    after: str | None = None  # key of the field on the source line just above, if any

    @property
    def is_section(self) -> bool:
        return dataclasses.is_dataclass(self.default)


@dataclass(frozen=True)
class SectionDoc:
    prefix: str  # "" for Config's own fields, else e.g. "data.augment"
    cls: type
    doc: str  # the class's docstring ("" if none)
    fields: tuple[FieldDoc, ...]


@dataclass(frozen=True)
class _ClassSource:
    doc: str
    lines: dict[str, tuple[int, int]]  # field name -> (first line, last line)
    comments: dict[int, tuple[str, bool]]  # line -> (comment text, alone on its line)


@cache
def _module_classes(module_name: str) -> dict[str, _ClassSource]:
    source = inspect.getsource(sys.modules[module_name])
    text_lines = source.splitlines()
    comments: dict[int, tuple[str, bool]] = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            row, col = tok.start
            text = tok.string.lstrip("#").strip()
            comments[row] = (text, not text_lines[row - 1][:col].strip())
    classes: dict[str, _ClassSource] = {}
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.ClassDef):
            continue
        lines = {
            stmt.target.id: (stmt.lineno, stmt.end_lineno or stmt.lineno)
            for stmt in node.body
            if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)
        }
        classes.setdefault(node.name, _ClassSource(ast.get_docstring(node) or "", lines, comments))
    return classes


def _class_source(cls: type) -> _ClassSource:
    try:
        return _module_classes(cls.__module__)[cls.__name__]
    except (KeyError, OSError, TypeError):
        return _ClassSource("", {}, {})


def class_doc(cls: type) -> str:
    """`cls`'s own docstring as written in its source ("" if none; not dataclass's signature)."""
    return _class_source(cls).doc


def _comment(src: _ClassSource, name: str) -> str:
    if name not in src.lines:
        return ""
    first, last = src.lines[name]
    above = []
    row = first - 1
    while row in src.comments and src.comments[row][1]:
        above.append(src.comments[row][0])
        row -= 1
    own = [src.comments[r][0] for r in range(first, last + 1) if r in src.comments]
    parts = [t for t in [*reversed(above), *own] if t and not t.startswith(_PRAGMAS)]
    return " ".join(parts)


def _default(f: dataclasses.Field) -> object:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def sections(root: type = config_module.Config) -> list[SectionDoc]:
    """Every dataclass reachable from `root`, depth first in field order, `root` first."""
    out: list[SectionDoc] = []

    def walk(cls: type, prefix: str) -> None:
        src = _class_source(cls)
        by_end = {last: name for name, (_, last) in src.lines.items()}
        docs, nested = [], []
        for f in dataclasses.fields(cls):
            key = f"{prefix}.{f.name}" if prefix else f.name
            first_last = src.lines.get(f.name)
            above = by_end.get(first_last[0] - 1) if first_last else None
            typ = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
            doc = FieldDoc(
                key=key,
                type=typ,
                default=_default(f),
                comment=_comment(src, f.name),
                owner=cls.__name__,
                after=f"{prefix}.{above}" if above and prefix else above,
            )
            docs.append(doc)
            if doc.is_section:
                nested.append((type(doc.default), key))
        out.append(SectionDoc(prefix, cls, src.doc, tuple(docs)))
        for sub, key in nested:
            walk(sub, key)

    walk(root, "")
    return out


def all_fields(root: type = config_module.Config) -> list[FieldDoc]:
    return [f for s in sections(root) for f in s.fields]


def yaml_value(value: object) -> str:
    """`value` as a YAML scalar (or flow collection) would show it."""
    import yaml

    if value is dataclasses.MISSING:
        return "(required)"
    if isinstance(value, tuple):
        value = list(value)
    try:
        text = yaml.safe_dump(value, default_flow_style=True, width=1_000_000).strip()
    except yaml.YAMLError:  # an object YAML has no tag for
        return str(value)
    return text.removesuffix("...").strip()


def _checks() -> dict[str, str]:
    out: dict[str, str] = {}
    for entry in getattr(config_module, "_CHECKS", ()):
        out.setdefault(entry[0], entry[-1])
    return out


def _preset_names() -> list[str]:
    folder = resources.files("egodepth") / "configs"
    found = sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))
    known = [n for n in getattr(config_module, "PRESETS", ()) if n in found]
    return known + [n for n in found if n not in known]


def _flatten(tree: object, prefix: str = "") -> dict[str, object]:
    if not isinstance(tree, dict):
        return {prefix: tree} if prefix else {}
    out: dict[str, object] = {}
    for k, v in tree.items():
        out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def presets() -> dict[str, dict[str, object]]:
    """Preset name -> {dotted key: value} of the packaged configs/*.yaml."""
    import yaml

    folder = resources.files("egodepth") / "configs"
    return {
        name: _flatten(yaml.safe_load((folder / f"{name}.yaml").read_text("utf-8")) or {})
        for name in _preset_names()
    }


def _same(value: object, default: object) -> bool:
    if isinstance(default, str):
        return (value if isinstance(value, str) else yaml_value(value)) == default
    if isinstance(value, bool) or isinstance(default, bool):
        return value is default
    return value == default


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _preset_table(fields: list[FieldDoc]) -> list[str]:
    sets = presets()
    defaults = {f.key: f.default for f in fields if not f.is_section}
    order = [f.key for f in fields if not f.is_section]
    keys = {k for values in sets.values() for k in values}
    rows = [k for k in order if k in keys] + sorted(keys - set(order))
    changed = [
        k for k in rows
        if k not in defaults or any(
            k in v and not _same(v[k], defaults[k]) for v in sets.values()
        )
    ]
    restated = [k for k in rows if k not in changed]
    names = list(sets)
    lines = [
        "| key | default | " + " | ".join(f"`{n}`" for n in names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for k in changed:
        default = f"`{_cell(yaml_value(defaults[k]))}`" if k in defaults else "(not a key)"
        cells = []
        for n in names:
            v = sets[n].get(k, dataclasses.MISSING)
            differs = v is not dataclasses.MISSING and (
                k not in defaults or not _same(v, defaults[k])
            )
            cells.append(f"`{_cell(yaml_value(v))}`" if differs else "")
        lines.append(f"| `{k}` | {default} | " + " | ".join(cells) + " |")
    if restated:
        lines += [
            "",
            "Also written out in presets, at their defaults: "
            + ", ".join(f"`{k}`" for k in restated) + ".",
        ]
    return lines


def _field_entry(f: FieldDoc, checks: dict[str, str]) -> str:
    if f.is_section:
        head = f"- **`{f.key}`**: section, see [`{f.key}`](#{f.key.replace('.', '')})."
        return head + (f" {f.comment}" if f.comment else "")
    meta = f"`{f.type}`, default `{yaml_value(f.default)}`"
    if f.key in checks:
        meta += f"; accepted: {checks[f.key]}"
    text = f.comment or (
        f"(no comment of its own in schema.py; see `{f.after}` above)" if f.after
        else "(no comment in schema.py)"
    )
    return f"- **`{f.key}`** ({meta}). {text}"


def render() -> str:
    """The Markdown of docs/configuration.md."""
    secs = sections()
    fields = [f for s in secs for f in s.fields]
    checks = _checks()
    names = ", ".join(f"`{n}`" for n in _preset_names())
    lines = [
        "# Configuration reference",
        "",
        "<!-- Generated from the dataclasses of src/egodepth/config/schema.py and their comments;",
        f"     do not edit by hand. Regenerate: {COMMAND} -->",
        "",
        "Generated from the dataclasses in `src/egodepth/config/schema.py` and their comments by "
        f"`{COMMAND}`; `tests/test_config_reference.py` fails when this file is stale. "
        "Edit the comments in schema.py, not this file.",
        "",
        "## How configs work",
        "",
        "A run's configuration is built in three layers, each overriding the one before:",
        "",
        "1. the dataclass defaults listed below (`egodepth.config.Config`);",
        f"2. a YAML preset: `--config NAME` ({names}: `configs/NAME.yaml`, packaged as "
        "`src/egodepth/configs/`) or `--config PATH` for a YAML file of your own, with the "
        "same sections as below;",
        "3. `key=value` overrides on the command line, by dotted key, e.g. "
        "`optim.lr=1e-4 train.max_steps=5000 data.augment.flip=false`.",
        "",
        "An unknown key or a value of the wrong type is an error, and so is a value outside "
        "the accepted range given below. A run saves its full configuration as "
        "`RUN_DIR/config.yaml`.",
        "",
        "## What the presets change",
        "",
        "Each preset's value where it differs from the default; an empty cell keeps the "
        "default.",
        "",
        *_preset_table(fields),
    ]
    for s in secs:
        title = f"`{s.prefix}` ({s.cls.__name__})" if s.prefix else f"Top level ({s.cls.__name__})"
        lines += ["", f"## {title}", ""]
        if s.prefix:
            lines += [f'<a id="{s.prefix.replace(".", "")}"></a>', ""]
        if s.doc:
            lines += [s.doc, ""]
        lines += [_field_entry(f, checks) for f in s.fields]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m egodepth.config_reference",
        description="Write docs/configuration.md's Markdown to stdout, or check a copy of it.",
    )
    parser.add_argument("--check", metavar="PATH", help="exit 1 if PATH differs from the output")
    args = parser.parse_args(argv)
    text = render()
    if args.check is None:
        sys.stdout.write(text)
        return 0
    path = Path(args.check)
    try:
        current = path.read_text(encoding="utf-8")
    except OSError:
        current = None
    if current != text:
        what = "missing" if current is None else "out of date"
        print(f"{path}: {what}; run `{COMMAND}`", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
