"""Every machine's benchmark, on the compiled hot path and on the Python source, in one run.

Runs ``bench_ballscrew.py``, ``bench_rackpinion.py --no-sweep`` and ``bench_pressbrake.py``
each twice in fresh interpreters, with ``FEEDDRIVE_COMPILED=1`` (the modules
``cosim build-compiled`` built, :mod:`drivers.compiled`) and ``FEEDDRIVE_COMPILED=0`` (the
Python source), and prints their tables one after the other. Without a build of the current
sources it says so and runs the Python source only.

Run from the repository root::

    .venv/bin/python benchmarks/bench_all.py [--seconds 5]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from drivers import compiled


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per row")
    args = ap.parse_args()
    built = (compiled.build_dir() / compiled.MANIFEST).is_file()
    modes = ["1", "0"] if built else ["0"]
    if not built:
        print(f"no compiled build of these sources in {compiled.build_dir()} "
              "(cosim build-compiled): the Python source only")
    scripts = [["bench_ballscrew.py", "--seconds", f"{args.seconds:g}"],
               ["bench_rackpinion.py", "--no-sweep", "--seconds", f"{args.seconds:g}"],
               ["bench_pressbrake.py"]]
    failed = 0
    for script in scripts:
        for mode in modes:
            env = {**os.environ, compiled.ENV: mode}
            proc = subprocess.run([sys.executable, str(HERE / script[0]), *script[1:]],
                                  env=env, capture_output=True, text=True, check=False)
            print(proc.stdout.rstrip())
            if proc.returncode:
                failed += 1
                print(proc.stderr[-2000:], file=sys.stderr)
            print()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
