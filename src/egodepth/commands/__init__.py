"""Subcommands of the `egodepth` CLI: each has add_arguments(parser) and run(args)."""


def at_least(args, **least) -> None:
    """InputError naming the first of `args`' options below its least value, in the order
    given (an option left at None is not checked): `--batch-size 0: expected >= 1`."""
    from egodepth.errors import InputError

    for name, low in least.items():
        value = getattr(args, name)
        if value is not None and value < low:
            raise InputError(f"--{name.replace('_', '-')} {value}: expected >= {low}")
