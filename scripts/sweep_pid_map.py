"""PID gain map of the mass-damper, from the API: sweep, inspect, compare with Routh-Hurwitz, plot.

    python scripts/sweep_pid_map.py [OUT_DIR]
"""

import sys

import numpy as np

import jaxctrl as jc
from jaxctrl import tasks
from jaxctrl.plot import stability_map


def main(out="runs/sweep_pid_map"):
    task = tasks.load("sweep_pid_mass_damper")  # kp x ki, log x log, from the task's [sweep]
    ds = jc.sweep(task, out=out)  # rerunning resumes; a different task into out is refused
    print(ds)

    # The lecture's condition for M s^3 + (b + Kd) s^2 + Kp s + Ki: Ki < (b + Kd) Kp / M.
    p = task.params
    m, b, kd = (float(p[s][k]) for s, k in (("plant", "m"), ("plant", "b"), ("controller", "kd")))
    kp, ki = np.meshgrid(ds["controller.kp"], ds["controller.ki"], indexing="ij")
    lecture = ki < (b + kd) * kp / m
    print(f"simulated stable: {float(ds.stable.mean()):.3f} of the map; agrees with Routh-Hurwitz on "
          f"{float((ds.stable.values == lecture).mean()):.3f} of the cells (boundary cells included)")

    # Masked metrics: unstable cells are NaN, so ordinary reductions just work.
    best = ds.ise.where(ds.stable).argmin(...)
    print("lowest ISE:", {k: float(ds[k][v]) for k, v in best.items()}, float(ds.ise.min()))

    stability_map(ds, path=f"{out}/stability_map.png")
    stability_map(ds, metric="settling_time", path=f"{out}/settling_time.png")
    print(f"wrote {out}/stability_map.png, {out}/settling_time.png")


if __name__ == "__main__":
    main(*sys.argv[1:])
