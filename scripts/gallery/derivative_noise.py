"""Derivative action on a noisy measurement, raw and filtered.

Tasks noise_derivative_pd / noise_derivative_pd_filtered: a joint (inertia 0.05 kg m^2, damping
0.1 N m s) under PD (kp = 20, kd = 2, derivative on the measurement) with a position sensor of
2 mrad rms white noise, sampled every h = 1 ms. The backward difference turns that noise into
``kd (n_k - n_{k-1}) / h``: at rest the torque jitters by about
``sigma sqrt((kp + kd / h)^2 + (kd / h)^2)`` rms. The first-order filter
``D_k = (Tf D_{k-1} + kd (s_k - s_{k-1})) / (Tf + h)`` with Tf = 20 ms cuts it to
``sigma sqrt((kp + b)^2 + b^2 (1 - a) / (1 + a))`` (``a = Tf / (Tf + h)``, ``b = kd / (Tf + h)``),
while the step response is almost unchanged. Both runs are one vmapped rollout over the filter.

    python scripts/gallery/derivative_noise.py [--quick] [--out DIR]
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from _common import parse, plt, save

from jaxctrl import tasks


def rms_at_rest(kp, kd, sigma, h, tf):
    """The torque's rms for white measurement noise of std ``sigma`` on a loop at rest."""
    a, b = tf / (tf + h), kd / (tf + h)
    return sigma * math.sqrt((kp + b) ** 2 + b**2 * (1 - a) / (1 + a))


def main(argv=None):
    args = parse(__doc__, argv)
    horizon = 1.5 if args.quick else 3.0
    task = tasks.load("noise_derivative_pd", [f"sim.horizon={horizon}"])
    filters = jnp.array([0.0, 0.02])  # the two tasks' controller.derivative_filter, s

    def run(tf):
        return task.run(task.set(task.params, "controller.derivative_filter", tf), record="trajectory").trajectory

    traj = jax.jit(jax.vmap(run))(filters)
    t = np.asarray(traj.t[0])
    kp, kd = (float(task.get(task.params, f"controller.{k}")) for k in ("kp", "kd"))
    sigma = float(task.get(task.params, "sensor.noise_std"))
    h = task.dt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 5.8), sharex=True, height_ratios=(1.3, 2))
    rest = t > horizon - 1.0  # the last second: the joint holds the target
    colors = ("tab:red", "tab:blue")
    rows = []
    for i, tf in enumerate(np.asarray(filters)):
        y, ym, u = (np.asarray(a[i, :, 0]) for a in (traj.y, traj.y_meas, traj.u))
        rms = float(np.std(u[rest]))
        pred = rms_at_rest(kp, kd, sigma, h, float(tf))
        name = "raw derivative" if tf == 0 else f"filtered, Tf = {tf * 1e3:g} ms"
        rows.append(f"{name}: {rms:.3f} N m (white-noise formula {pred:.3f})")
        ax1.plot(t, y, color=colors[i], lw=1.5, label=f"{name}: final {y[-1]:.3f} rad")
        ax2.plot(t, u, color=colors[i], lw=0.7, alpha=0.85, label=f"{name}: rms at rest {rms:.2f} N m")
        if i == 0:  # what the controller sees: a zoom on the last 0.1 s
            ins = ax1.inset_axes([0.33, 0.12, 0.3, 0.5])
            zoom = t > horizon - 0.1
            ins.plot(t[zoom], 1e3 * (ym[zoom] - 1.0), color="0.4", lw=0.8)
            ins.set_title(f"measured - target (mrad), {sigma * 1e3:g} mrad rms noise", fontsize=7)
            ins.tick_params(labelsize=7)
    ax1.axhline(1.0, color="k", ls="--", lw=1, label="target 1 rad")
    ax1.set_ylabel("angle (rad)")
    ax1.set_title(f"PD on a noisy joint (kp = {kp:g}, kd = {kd:g}, h = {h * 1e3:g} ms): the D term amplifies noise")
    ax1.legend(fontsize=8, loc="center right")
    ax1.grid(alpha=0.3)
    body = np.asarray(traj.u[0, :, 0])[rest]
    lim = 4 * float(np.std(body))
    ax2.set_ylim(-lim, 1.6 * lim)  # room for the legend
    ax2.set_ylabel("torque u (N m)")
    ax2.set_xlabel("time (s)")
    ax2.legend(fontsize=8, loc="upper right")
    ax2.grid(alpha=0.3)
    path = save(fig, args.out, "derivative_noise")
    print("torque rms in the last second: " + "; ".join(rows))
    return [path]


if __name__ == "__main__":
    main()
