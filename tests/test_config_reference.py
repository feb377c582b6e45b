"""docs/configuration.md is generated from config/schema.py's dataclasses and comments: keep it
current."""

from pathlib import Path

from egodepth import config_reference
from egodepth.config_reference import COMMAND, all_fields, class_doc, render

DOC = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"


def test_docs_configuration_md_is_current():
    assert DOC.is_file(), f"{DOC} is missing: run `{COMMAND}`"
    assert DOC.read_text(encoding="utf-8") == render(), f"{DOC} is stale: run `{COMMAND}`"


def test_every_field_has_a_comment():
    """A section (a nested dataclass) may be documented by its class's docstring instead."""
    missing = [
        f"{f.key} ({f.owner})"
        for f in all_fields()
        if not f.comment.strip() and not (f.is_section and class_doc(type(f.default)).strip())
    ]
    assert not missing, (
        "config fields without a `#` comment (on their line or directly above) in "
        "src/egodepth/config/schema.py: " + ", ".join(missing)
    )


def test_a_known_field_is_documented():
    (lr,) = [f for f in all_fields() if f.key == "optim.lr"]
    assert lr.type == "float" and lr.default == 2e-4
    assert "learning rate" in lr.comment.lower()
    entry = [line for line in render().splitlines() if line.startswith("- **`optim.lr`**")]
    assert len(entry) == 1 and "default `0.0002`" in entry[0] and lr.comment in entry[0]


def test_sections_follow_configs_fields():
    keys = [s.prefix for s in config_reference.sections()]
    assert keys[0] == "" and keys.index("data") + 1 == keys.index("data.augment")
    assert [k for k in keys if "." not in k][1:] == [
        f.key for f in all_fields() if "." not in f.key and f.is_section
    ]
    assert render() == render()


def test_check_mode(tmp_path, capsys):
    path = tmp_path / "configuration.md"
    assert config_reference.main(["--check", str(path)]) == 1
    assert "missing" in capsys.readouterr().err
    path.write_text(render(), encoding="utf-8")
    assert config_reference.main(["--check", str(path)]) == 0
    path.write_text(render() + "edited\n", encoding="utf-8")
    assert config_reference.main(["--check", str(path)]) == 1
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1 and COMMAND in message
