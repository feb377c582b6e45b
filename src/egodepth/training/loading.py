"""Iterating a DataLoader so that a worker's InputError reaches the CLI as its one line."""

from __future__ import annotations

from egodepth.errors import InputError


def _batches(loader):
    """Iterate `loader`. An InputError raised in a DataLoader worker (a missing frame or
    depth file) comes back with the worker's traceback in its message; re-raise the one
    line it was, which is what the CLI prints."""
    it = iter(loader)
    try:
        while True:
            try:
                batch = next(it)
            except StopIteration:
                return
            except InputError as exc:
                lines = str(exc).strip().splitlines()
                if len(lines) > 1 and lines[0].startswith("Caught InputError"):
                    raise InputError(lines[-1].split(": ", 1)[-1]) from None
                raise
            yield batch
    finally:
        # An iterator that an exception left in a reference cycle has its workers shut
        # down by the garbage collector, which waits torch's 5 s status interval for each.
        shutdown = getattr(it, "_shutdown_workers", None)  # absent with num_workers=0
        if shutdown is not None:
            shutdown()
