"""The one exception type the CLI turns into a one-line message and exit code 2, and the
helper that shortens another exception to fit in that line."""


class InputError(Exception):
    """Bad user input: a missing or malformed file, an impossible option.

    The message names the file (or option) and what was expected, in one line.
    """


def exception_detail(exc: Exception) -> str:
    """The first informative line of an exception (load_state_dict puts it second), for the
    parenthesis of an InputError raised in its place."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    if not lines:
        return type(exc).__name__
    line = lines[1] if len(lines) > 1 and lines[0].startswith("Error(s) in") else lines[0]
    return line if len(line) <= 200 else line[:197] + "..."
