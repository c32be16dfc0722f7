"""Co-simulation master, CNC, analysis and reporting for feed-drive virtual commissioning."""

import drivers.compiled as _compiled  # before any hot-path module: see drivers.compiled

__version__ = "0.1.0"

_compiled.install()
