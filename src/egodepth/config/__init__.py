"""The one configuration schema: dataclass defaults -> YAML preset -> key=value overrides.

`load_config("configs/bf_attention.yaml", ["optim.lr=1e-4"])` returns a typed `Config`;
OmegaConf checks every key and type against the dataclasses, so a typo in a YAML file or on
the command line is an error, not a silently ignored setting. The dataclasses, their
accepted values and the validation are `schema` (the comment beside each field is its
documentation: docs/configuration.md is generated from them, `python -m
egodepth.config_reference`); reading files and overrides, and `REMOVED` (options measured
in the learning study and not adopted), are `loading`. Every name is imported from here.
"""

from egodepth.config.loading import (
    REMOVED,
    REMOVED_AT,
    config_from_dict,
    load_config,
    preset_path,
    save_config,
)
from egodepth.config.schema import (
    MULTISCALES,
    POSE_INPUT_NORMS,
    PRESETS,
    ROTATIONS,
    SMOOTHNESS,
    VARIANTS,
    AugmentConfig,
    Config,
    DataConfig,
    LossConfig,
    ModelConfig,
    OptimConfig,
    TrainConfig,
)

__all__ = [
    "MULTISCALES",
    "POSE_INPUT_NORMS",
    "PRESETS",
    "REMOVED",
    "REMOVED_AT",
    "ROTATIONS",
    "SMOOTHNESS",
    "VARIANTS",
    "AugmentConfig",
    "Config",
    "DataConfig",
    "LossConfig",
    "ModelConfig",
    "OptimConfig",
    "TrainConfig",
    "config_from_dict",
    "load_config",
    "preset_path",
    "save_config",
]
