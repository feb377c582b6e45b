"""Building a `Config`: dataclass defaults -> YAML preset -> key=value overrides.

`load_config("configs/bf_attention.yaml", ["optim.lr=1e-4"])` returns a typed `Config`;
OmegaConf checks every key and type against the dataclasses of `egodepth.config.schema`,
so a typo in a YAML file or on the command line is an error, not a silently ignored
setting. `REMOVED` names the options measured in the learning study and not adopted (a
stored value that behaves as today's code still loads), docs/learning.md the commit to
rerun them from.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib import resources
from pathlib import Path

from egodepth.config.schema import PRESETS, Config, _validate
from egodepth.errors import InputError

# Options measured in the learning study and not adopted, removed from the library, with the
# value that behaves as today's code: a checkpoint, config.yaml or override that holds that
# value still loads (the key is dropped); any other value is refused, naming the commit
# where the option still lives (docs/learning.md opens with what each one measured).
REMOVED_AT = "58b403b"
REMOVED: dict[str, object] = {
    "model.pose_width": None, "model.pose_zero_init": False, "model.disp_init_level": None,
    "model.disp_activation": "linear", "model.pose_batch_norm": False,
    "model.pose_zero_reference": "none", "model.pose_reversed_rotation": False,
    "model.pose_mirror_cx": None, "model.pose_sideways": "free",
    "model.pose_contrast_floor": 0.01, "model.pose_coordinates": False,
    "model.pose_pass_translation": "first", "model.pose_input": "stacked",
    "loss.bf_translation_weight": 1.0, "loss.bf_input": "mirror",
    "loss.disparity_anchor_mean": "arithmetic", "loss.disparity_ceiling_quantile": 0.99,
    "loss.logit_barrier_level": 12.0, "loss.lateral_weight": 0.0,
    "loss.turn_consistency": 0.0, "loss.turn_consistency_deg": 1.5,
    "loss.true_depth": False, "loss.true_occlusion": False, "loss.true_residual_drop": 0.0,
    "loss.true_depth_blur": 0, "data.augment.max_stride": 1, "data.augment.reverse": False,
    "data.augment.reverse_probability": 0.5, "data.augment.gap_jitter": 0.0,
    "data.augment.relight": 0.0, "data.augment.mover_probability": 0.0,
    "train.ema_decay": 0.0,
}


def _yaml_value(v) -> str:
    if v is None:
        return "null"
    return str(v).lower() if isinstance(v, bool) else str(v)


def _without_removed(tree, where: str, spelled: str | None = None):
    """`tree` (a DictConfig or dict of config sections) less the REMOVED keys that hold
    today's behaviour; InputError for one that does not, starting with `where` and then
    `spelled` (the override as typed) or KEY=VALUE."""
    from omegaconf import DictConfig, OmegaConf

    plain = OmegaConf.to_container(tree) if isinstance(tree, DictConfig) else tree
    if not isinstance(plain, dict):
        return tree
    found = False
    for key, same in REMOVED.items():
        *sections, name = key.split(".")
        parent = plain
        for part in sections:
            parent = parent.get(part) if isinstance(parent, dict) else None
        if not isinstance(parent, dict) or name not in parent:
            continue
        value = parent.pop(name)
        found = True
        if value != same:
            setting = spelled or f"{key}={_yaml_value(value)}"
            raise InputError(
                f"{where}{setting}: removed from egodepth (measured and not adopted; only "
                f"{_yaml_value(same)}, today's behaviour, still loads); it lives at commit "
                f"{REMOVED_AT}, see docs/learning.md"
            )
    if not found:
        return tree
    return OmegaConf.create(plain) if isinstance(tree, DictConfig) else plain


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _yaml_problem(exc: Exception, *, with_line: bool) -> str:
    """What PyYAML objects to, in one line (its str() spans several)."""
    problem = getattr(exc, "problem", None) or _first_line(exc)
    mark = getattr(exc, "problem_mark", None)
    return f"{problem} at line {mark.line + 1}" if with_line and mark is not None else problem


def _read_yaml(path: Path):
    """The DictConfig of a YAML preset; InputError naming `path` for anything else."""
    import yaml
    from omegaconf import OmegaConf

    if not path.is_file():
        raise InputError(f"{path}: config file not found")
    try:
        data = path.read_bytes()
        text = data.decode("utf-8")
    except OSError as exc:
        raise InputError(f"{path}: not readable ({exc.strerror})") from None
    except UnicodeDecodeError:
        if data.startswith(b"PK\x03\x04") or data[:1] == b"\x80":  # what torch.save writes
            raise InputError(f"{path}: a checkpoint, not a YAML config (expected a preset name "
                             "or a YAML file, e.g. a run folder's config.yaml)") from None
        raise InputError(f"{path}: not UTF-8 text (expected a YAML config)") from None
    try:
        # safe_load for the top-level type only: OmegaConf asserts or raises OSError on a
        # scalar; OmegaConf's own loader then reads the values (it takes 1e-4 as a float)
        tree = yaml.safe_load(text)
        if tree is not None and not isinstance(tree, dict):
            raise InputError(
                f"{path}: expected a YAML mapping of config sections (variant, model, loss, "
                f"data, optim, train), got a {'list' if isinstance(tree, list) else 'scalar'}"
            )
        return OmegaConf.create(text)
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML ({_yaml_problem(exc, with_line=True)})") from None


def _parse_override(override: str):
    import yaml
    from omegaconf import OmegaConf

    if "=" not in override:
        raise InputError(f"override {override!r}: expected key=value")
    try:
        return OmegaConf.from_dotlist([override])
    except yaml.YAMLError as exc:  # the value is parsed as YAML: `optim.lr=[1,`
        problem = _yaml_problem(exc, with_line=False)
        raise InputError(f"override {override}: not a valid value ({problem})") from None


def _schema_error(exc: Exception, where: str, *, key: bool = True) -> InputError:
    name = getattr(exc, "full_key", None) if key else None
    return InputError(f"{where}{name + ': ' if name else ''}{_first_line(exc)}")


def _merge(base, other, where: str, *, key: bool = True):
    """OmegaConf.merge, with schema errors (unknown key, wrong type) as InputError that
    starts with `where` and, if `key`, the offending key."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        return OmegaConf.merge(base, other)
    except (OmegaConfBaseException, TypeError) as exc:
        raise _schema_error(exc, where, key=key) from None


def _to_config(merged, prefix: str, origin: Callable[[str], str | None]) -> Config:
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:  # interpolations such as ${x} resolve only here
        return OmegaConf.to_object(merged)
    except OmegaConfBaseException as exc:
        by = origin(str(getattr(exc, "full_key", "")))
        if by is None:
            raise _schema_error(exc, prefix) from None
        raise InputError(f"{by}: {_first_line(exc)}") from None


def preset_path(name_or_path: str) -> Path:
    """A YAML path as given, or the packaged preset `name` (with or without .yaml)."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    if p.is_dir():
        raise InputError(f"{name_or_path}: a folder; expected a YAML config file or one of "
                         f"{', '.join(PRESETS)}")
    stem = p.name[:-5] if p.name.endswith(".yaml") else p.name
    packaged = Path(str(resources.files("egodepth") / "configs" / f"{stem}.yaml"))
    if p.parent == Path(".") and packaged.is_file():
        return packaged
    raise InputError(
        f"{name_or_path}: config file not found (expected a YAML path or one of "
        f"{', '.join(PRESETS)})"
    )


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> Config:
    """Defaults, then the YAML file at `path` (if any), then `key=value` overrides.

    An error names its source: `override optim.lr=abc: ...` for an override (merged one at
    a time for that), `PATH: ...` for the file.
    """
    from omegaconf import OmegaConf

    overrides = list(overrides or [])
    merged = OmegaConf.structured(Config)
    prefix = ""
    if path is not None:
        path = Path(path)
        prefix = f"{path}: "
        merged = _merge(merged, _without_removed(_read_yaml(path), prefix), prefix)
    for override in overrides:
        # the override's text holds its key, so the message need not repeat it
        where = f"override {override}: "
        parsed = _without_removed(_parse_override(override), "override ", override)
        merged = _merge(merged, parsed, where, key=False)

    def origin(key: str) -> str | None:
        """The override that set `key` last, if any."""
        for override in reversed(overrides):
            if override.split("=", 1)[0].strip() == key:
                return f"override {override}"
        return None

    return _validate(_to_config(merged, prefix, origin), prefix, origin)


def config_from_dict(d: dict) -> Config:
    """Rebuild a Config from `Config.to_dict()` output (as stored in checkpoints).

    InputError (without a file name; the caller adds it) if `d` does not fit the schema.
    """
    from omegaconf import OmegaConf

    if not isinstance(d, dict):
        raise InputError(f"config: expected a mapping, got a {type(d).__name__}")
    merged = _merge(OmegaConf.structured(Config), _without_removed(d, "config: "), "config: ")
    return _validate(_to_config(merged, "config: ", lambda key: None), "config: ")


def save_config(cfg: Config, path: str | Path) -> None:
    from omegaconf import OmegaConf

    Path(path).write_text(OmegaConf.to_yaml(OmegaConf.structured(cfg)))
