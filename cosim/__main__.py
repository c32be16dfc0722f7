"""``python -m cosim``: the ``cosim`` command line (:mod:`cosim.cli`)."""

import sys

from cosim.cli import main

if __name__ == "__main__":  # pragma: no cover - guarded for spawned sweep workers
    sys.exit(main())
