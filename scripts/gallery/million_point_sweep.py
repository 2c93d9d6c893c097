"""A sweep of a million gain pairs, timed: the Kp x Ki map of PID on the mass-damper at 1000 x 1000.

The loop of tasks/sweep_pid_mass_damper.toml (``M x'' + b x' = u``, M = 1, b = 0.5, Kd = 1.5;
unit step, 20 s at 10 ms, RK4: 2000 steps per point) on a 1000 x 1000 log grid of Kp in
[1, 100] and Ki in [0.5, 1000]: one million closed-loop rollouts in one ``jc.sweep`` call,
chunked vmaps over every local device, keeping the class, the stability verdict and the ISE of
each point. The figure is ``jaxctrl.plot.stability_map`` of the result (classes, ISE contours,
the Routh-Hurwitz boundary ``Ki = (b + Kd) Kp / M``, the best point); its title gives the wall
time and the throughput on the machine it ran on. ``--quick`` runs a 40 x 40 grid.

    python scripts/gallery/million_point_sweep.py [--quick] [--out DIR]
"""

from __future__ import annotations

import os
from pathlib import Path

import jax
import numpy as np
from _common import parse, plt, save
from _png import compact

import jaxctrl as jc
from jaxctrl import tasks
from jaxctrl.bench import cpu_name
from jaxctrl.plot import stability_map


def machine() -> str:
    """The CPU's model name and core count, or the accelerator JAX runs on."""
    dev = jax.devices()[0]
    if dev.platform != "cpu":
        return f"{len(jax.devices())} x {dev.device_kind}"
    return cpu_name()


def main(argv=None) -> list[Path]:
    args = parse(__doc__, argv)
    n = 40 if args.quick else 1000
    task = tasks.load("sweep_pid_mass_damper")
    axes = [
        {"path": "controller.kp", "log": [1.0, 100.0], "n": n},
        {"path": "controller.ki", "log": [0.5, 1000.0], "n": n},
    ]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")  # other jobs on this machine
    ds = jc.sweep(task, axes, variables=["ise"], progress=False)
    run = ds.attrs["run"]
    where = machine()
    m, b, kd = (float(task.params[s][k]) for s, k in (("plant", "m"), ("plant", "b"), ("controller", "kd")))
    kp, ki = np.meshgrid(ds["controller.kp"].values, ds["controller.ki"].values, indexing="ij")
    agree = float(np.mean(ds.stable.values == (ki < (b + kd) * kp / m)))
    cpu = where.replace("Intel(R) Xeon(R) Processor", "Intel Xeon")
    title = (
        f"PID on M x'' + b x' = u, Kp x Ki: {n} x {n} = {n * n:,} rollouts of {task.steps} steps in one jc.sweep\n"
        f"{run['wall_s']:.1f} s wall ({run['compile_s']:.1f} s of it compiling), {run['points_per_s']:,.0f} points/s "
        f"on {cpu}, load average {load:.1f}\n"
        f"JAX {jax.__version__}, float32; stable {100 * float(ds.stable.mean()):.1f} %; "
        "same verdict as Routh-Hurwitz, Ki < (b + Kd) Kp / M, "
        f"on {100 * agree:.2f} %"
    )
    fig = stability_map(ds, task=task, title=title)
    for ax in fig.axes:
        ax.set_xlabel("controller.kp (N/m)")
        ax.set_ylabel("controller.ki (N/(m s))")
    path = compact(save(fig, args.out, "million_point_sweep"))
    plt.close(fig)
    print(
        f"{n * n:,} points x {task.steps} steps: {run['wall_s']:.2f} s wall, {run['compile_s']:.2f} s compile, "
        f"{run['points_per_s']:,.0f} points/s ({run['point_steps_per_s']:.3g} point-steps/s) on {where}, "
        f"load average {load:.1f}"
    )
    print(f"stable {100 * float(ds.stable.mean()):.2f} %; Routh-Hurwitz agreement {100 * agree:.2f} %")
    return [path]


if __name__ == "__main__":
    main()
