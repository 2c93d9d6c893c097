"""Sweep throughput against a bare hand-written lax.scan (the same code as `jaxctrl bench`).

    python scripts/bench_sweep.py --quick                 # CPU check, 2^14 points
    python scripts/bench_sweep.py --batch 4194304 --json bench.json   # on a GPU host
"""

import sys

from jaxctrl.commands.bench import main

if __name__ == "__main__":
    sys.exit(main())
