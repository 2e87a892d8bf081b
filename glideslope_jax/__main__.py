"""``python -m glideslope_jax``: the ``glideslope`` command line."""

import sys

from ._cli import main

if __name__ == "__main__":
    sys.exit(main())
