"""Subcommands of the `egodepth` CLI: each has add_arguments(parser) and run(args)."""
