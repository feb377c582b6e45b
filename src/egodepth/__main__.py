"""`python -m egodepth` (used by `torchrun -m egodepth train ...`)."""

from egodepth.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
