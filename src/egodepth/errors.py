"""The one exception type the CLI turns into a one-line message and exit code 2."""


class InputError(Exception):
    """Bad user input: a missing or malformed file, an impossible option.

    The message names the file (or option) and what was expected, in one line.
    """
