"""A Sobol sample of PID gains, each judged over plant variations (robust, worst case).

Three gains are sampled jointly (4096 Sobol points, log-uniform), and at every sample the loop
runs for 3 masses x 2 dampings; `reduce = "max"` keeps the worst case, so a sample counts as
stable only if all six plants are.

    python scripts/sweep_sampled_robust.py [OUT_DIR]
"""

import sys

import jaxctrl as jc
from jaxctrl import tasks
from jaxctrl.plot import stability_map

AXES = [
    {"path": "controller.kp", "log": [1.0, 100.0]},  # no n: sampled
    {"path": "controller.ki", "log": [0.5, 1000.0]},
    {"path": "controller.kd", "log": [0.1, 10.0]},
    {"path": "plant.m", "values": [0.5, 1.0, 2.0], "reduce": "max"},  # scenarios, reduced
    {"path": "plant.b", "values": [0.25, 1.0], "reduce": "max"},
]


def main(out="runs/sweep_sampled_robust"):
    task = tasks.load("sweep_pid_mass_damper")
    ds = jc.sweep(task, AXES, samples=4096, method="sobol", seed=0, out=out, force=True)
    robust = ds.where(ds.stable, drop=True)
    print(f"{int(ds.stable.sum())} of {ds.sizes['sample']} samples stable for every plant")
    i = int(robust.ise.argmin(dim="sample"))
    print("most robust ISE:", {k: float(robust[k][i]) for k in ("controller.kp", "controller.ki", "controller.kd")},
          "worst-case ISE", float(robust.ise[i]))
    stability_map(ds, x="controller.kp", y="controller.ki", path=f"{out}/samples.png")
    print(f"wrote {out}/samples.png")


if __name__ == "__main__":
    main(*sys.argv[1:])
