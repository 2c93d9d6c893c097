"""Arm rollout throughput: jaxctrl's mjx_arm loop vs a bare lax.scan(mjx.step), same PD law.

    python scripts/bench_arm.py --quick                 # small CPU smoke run (arm2, batch 32)
    python scripts/bench_arm.py                         # arm2 and panda, batch 32768, 1000 steps
    python scripts/bench_arm.py --models panda --batch 4096 --json bench_arm.json

The same as ``python -m jaxctrl.bench.arm``; see jaxctrl/bench/arm.py for what is measured.
"""

import sys

from jaxctrl.bench.arm import main

if __name__ == "__main__":
    sys.exit(main())
