"""``python -m hompc.bench``: the same commands as ``python -m hompc bench``, and the fresh process of one case."""

import sys

from hompc.bench.cli import main

if __name__ == "__main__":
    sys.exit(main())
