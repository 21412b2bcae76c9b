"""Per-step cost benchmark: ``python benchmarks/bench.py [--quick] [--json] [--out DIR]``.

The same as ``tddob bench`` (the harness lives in :mod:`tddob.cli.bench` so that the
installed command has it); results go to ``benchmarks/out/`` (not committed).
"""

from __future__ import annotations

import sys

from tddob.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
