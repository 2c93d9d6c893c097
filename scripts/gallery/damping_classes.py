"""The damping classes of one second-order loop: undamped, under-, critically and over-damped.

A unit mass under PD with the derivative on the measurement, ``x'' = kp (r - x) - kd x'``, is the
lecture's damped spring ``x'' + 2 zeta w_n x' + w_n^2 x = w_n^2 r`` with ``w_n = sqrt(kp)`` and
``zeta = kd / (2 sqrt(kp))``. Holding ``kp`` (``w_n = 2 rad/s``) and moving ``kd`` walks the
poles ``-zeta w_n +- w_n sqrt(zeta^2 - 1)`` from the imaginary axis (undamped: it oscillates
forever) through a complex pair (underdamped: overshoot ``exp(-pi zeta / sqrt(1 - zeta^2))``) to a
double real pole (critical: the fastest without overshoot) and two real poles (overdamped: slow).
All four responses are one vmapped rollout over ``controller.kd``. The loop is sampled every
``dt`` with a hold, whose lag of about ``dt / 2`` acts as a little negative damping: the undamped
loop's swing grows slowly, so its first peak exceeds the continuous 100 %.

    python scripts/gallery/damping_classes.py [--quick] [--out DIR]
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from _common import parse, plt, save

import jaxctrl as jc

W_N = 2.0  # rad/s
ZETAS = (0.0, 0.2, 1.0, 2.5)
NAMES = ("undamped", "underdamped", "critically damped", "overdamped")


def overshoot_closed_form(zeta):
    return 100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2)) if zeta < 1 else 0.0


def main(argv=None):
    args = parse(__doc__, argv)
    dt = 0.01 if args.quick else 0.002
    system = jc.closed_loop(
        jc.plants.double_integrator(m=1.0), jc.controllers.pd(kp=W_N**2, derivative_on="measurement")
    )
    exp = jc.experiment(system, jc.signals.step(1.0), dt=dt, horizon=8.0)

    def run(kd):
        return exp.run(exp.set(exp.params, "controller.kd", kd), record="trajectory").trajectory

    kds = 2 * jnp.asarray(ZETAS) * W_N
    traj = jax.jit(jax.vmap(run))(kds)
    t, x = np.asarray(traj.t[0]), np.asarray(traj.y[..., 0])

    fig, (ax, ins) = plt.subplots(1, 2, figsize=(10.5, 4.8), width_ratios=(2.3, 1))
    colors = ("tab:purple", "tab:red", "tab:blue", "tab:green")
    lines = []
    for i, (zeta, name) in enumerate(zip(ZETAS, NAMES, strict=True)):
        over = 100 * max(x[i].max() - 1.0, 0.0)
        ref = overshoot_closed_form(zeta)
        lines.append(f"zeta {zeta:g}: {over:.1f} % (closed form {ref:.1f} %)")
        label = f"zeta = {zeta:g} ({name}), kd = {2 * zeta * W_N:g}: overshoot {over:.1f} %"
        ax.plot(t, x[i], color=colors[i], lw=1.8, label=label)
        # The closed-loop poles, roots of s^2 + kd s + kp.
        poles = np.roots([1.0, 2 * zeta * W_N, W_N**2])
        ins.plot(poles.real, poles.imag, "x", color=colors[i], ms=8, mew=2, label=f"zeta = {zeta:g}")
    ax.axhline(1.0, color="k", ls="--", lw=1, label="reference r = 1")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position x (m)")
    ax.set_ylim(-0.05, 3.0)
    ax.set_title(f"Step responses of x'' = kp (r - x) - kd x', kp = {W_N**2:g} (w_n = {W_N:g} rad/s)", fontsize=10)
    ax.legend(fontsize=8, loc="upper center")
    ax.grid(alpha=0.3)
    ins.annotate("double pole", (-W_N, 0.0), xytext=(-W_N - 1.5, -0.6), fontsize=8, color="tab:blue")
    ins.axvline(0, color="k", lw=0.6)
    ins.axhline(0, color="k", lw=0.6)
    ins.set_xlim(-10.5, 1.0)
    ins.set_ylim(-3.0, 3.0)
    ins.set_xlabel("Re s (1/s)")
    ins.set_ylabel("Im s (rad/s)")
    ins.set_title("closed-loop poles", fontsize=10)
    ins.legend(fontsize=8, loc="upper left")
    ins.grid(alpha=0.3)
    path = save(fig, args.out, "damping_classes")
    print("overshoot: " + "; ".join(lines))
    return [path]


if __name__ == "__main__":
    main()
