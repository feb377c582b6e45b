"""Subcommands of the `egodepth` CLI: each has add_arguments(parser) and run(args)."""

import argparse


def at_least(args, **least) -> None:
    """InputError naming the first of `args`' options below its least value, in the order
    given (an option left at None is not checked): `--batch-size 0: expected >= 1`."""
    from egodepth.errors import InputError

    for name, low in least.items():
        value = getattr(args, name)
        if value is not None and value < low:
            raise InputError(f"--{name.replace('_', '-')} {value}: expected >= {low}")


class ListOption(argparse.Action):
    """A list option (nargs "+") that also reads comma-separated values: `--sequences 09 10`,
    `--sequences 09,10` and `--sequences 09, 10` are the same list. The CLI's rule is that
    lists are comma-separated; the options that took space-separated words before keep them.

    item_type: each item's type (e.g. int), applied after the split.
    """

    def __init__(self, option_strings, dest, item_type=str, **kwargs):
        kwargs.setdefault("nargs", "+")
        super().__init__(option_strings, dest, **kwargs)
        self.item_type = item_type

    def __call__(self, parser, namespace, values, option_string=None):
        items = [v.strip() for word in values for v in str(word).split(",") if v.strip()]
        shown = " ".join(values)
        if not items:
            parser.error(f"argument {option_string}: expected at least one value, got {shown!r}")
        try:
            out = [self.item_type(v) for v in items]
        except (TypeError, ValueError):
            parser.error(f"argument {option_string}: expected comma- or space-separated "
                         f"values, got {shown!r}")
        setattr(namespace, self.dest, out)
