"""The lecture's wall follower: the path of a unicycle for a few damping ratios.

Task wall_follower: a unicycle at v0 = 1 m/s starts 2 m from the wall ``y = 0``, parallel to it,
and should hold 1 m. The law ``omega = -k1 theta - (k2 / v0) (y - y_set)`` makes the distance
error a damped spring ``e'' + k1 e' + k2 e = 0`` for small headings: ``w_n = sqrt(k2)``,
``zeta = k1 / (2 sqrt(k2))``, critically damped at ``k1 = 2 sqrt(k2)``; the lecture sets ``k1``
a bit below that (the task's 1.8 with k2 = 1). One vmapped rollout over ``controller.k1``. The
plant reports distance and heading; the position along the wall is the integral of
``v0 cos(theta)`` (trapezoid rule on the physics grid).

    python scripts/gallery/wall_follower.py [--quick] [--out DIR]
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from _common import parse, plt, save

from jaxctrl import tasks

K1S = (0.6, 1.8, 2.0, 3.5)  # with k2 = 1: zeta = 0.3, 0.9 (the task), 1, 1.75


def main(argv=None):
    args = parse(__doc__, argv)
    overrides = ["sim.dt=0.05"] if args.quick else []
    task = tasks.load("wall_follower", overrides)
    k2 = float(task.get(task.params, "controller.k2"))
    v0 = float(task.get(task.params, "plant.v0"))
    y_set = float(task.get(task.params, "reference.value"))

    def run(k1):
        return task.run(task.set(task.params, "controller.k1", k1), record="trajectory").trajectory

    traj = jax.jit(jax.vmap(run))(jnp.asarray(K1S))
    t = np.asarray(traj.t[0])
    dist, heading = np.asarray(traj.y[..., 0]), np.asarray(traj.y[..., 1])
    vx = v0 * np.cos(heading)
    x = np.concatenate([np.zeros((len(K1S), 1)), np.cumsum(0.5 * (vx[:, 1:] + vx[:, :-1]) * task.dt, axis=1)], 1)

    fig, ax = plt.subplots(figsize=(9.0, 4.6))
    colors = ("tab:red", "tab:orange", "tab:blue", "tab:green")
    rows = []
    e0 = dist[0, 0] - y_set
    for i, k1 in enumerate(K1S):
        zeta = k1 / (2 * np.sqrt(k2))
        over = 100 * max(y_set - dist[i].min(), 0.0) / e0
        lin = 100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2)) if zeta < 1 else 0.0
        out = np.nonzero(np.abs(dist[i] - y_set) > 0.02 * e0)[0]
        settle = x[i, min(out[-1] + 1, len(t) - 1)] if out.size else 0.0
        rows.append(f"k1 {k1:g}: {over:.1f} % (linear {lin:.1f} %), within 2 % from x = {settle:.1f} m")
        label = f"k1 = {k1:g}, zeta = {zeta:.2g}: overshoot {over:.1f} %, within 2 cm from x = {settle:.1f} m"
        if k1 == float(task.config["controller"]["k1"]):
            label += " (task)"
        ax.plot(x[i], dist[i], color=colors[i], lw=1.8, label=label)
    ax.axhline(y_set, color="k", ls="--", lw=1, label=f"desired distance {y_set:g} m")
    ax.axhspan(-0.3, 0.0, color="0.6", alpha=0.5)
    ax.text(0.3, -0.18, "wall", fontsize=9, va="center")
    ax.set_ylim(-0.3, 2.4)
    ax.set_xlim(0, x.max())
    ax.set_xlabel("position along the wall x (m)")
    ax.set_ylabel("distance from the wall y (m)")
    ax.set_title(f"Wall follower, v0 = {v0:g} m/s, k2 = {k2:g}: e'' + k1 e' + k2 e = 0, critical at k1 = 2")
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    path = save(fig, args.out, "wall_follower")
    print("the 1 m step in distance: " + "; ".join(rows))
    return [path]


if __name__ == "__main__":
    main()
