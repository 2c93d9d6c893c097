"""Draw the MPC figures of docs/mpc.md from the two built-in MPC tasks.

    python scripts/mpc_figures.py [--out docs/img]

* ``mpc_double_integrator.png``: tasks/mpc_double_integrator.toml with the model's mass swept
  (``controller.model.m``, the plant has 1 kg): one vmapped program over the model error.
* ``mpc_pendulum_swingup.png``: tasks/mppi_pendulum_swingup.toml for six sampling seeds
  (``controller.seed``), vmapped.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from jaxctrl import tasks  # noqa: E402


def double_integrator(out: Path, masses=(0.8, 1.0, 1.2, 1.6)):
    task = tasks.load("mpc_double_integrator")

    def run(m):
        return task.run(task.set(task.params, "controller.model.m", m), record="trajectory").trajectory

    traj = jax.jit(jax.vmap(run))(jnp.asarray(masses))
    t = np.asarray(traj.t[0])
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 5.2), sharex=True, height_ratios=(2.0, 1))
    for i, m in enumerate(masses):
        lw = 2.2 if m == 1.2 else 1.2
        ax1.plot(t, np.asarray(traj.y[i, :, 0]), lw=lw, label=f"model m = {m:g} kg")
        ax2.plot(t, np.asarray(traj.u[i, :, 0]), lw=lw)
    ax1.plot(t, np.asarray(traj.r[0, :, 0]), "k--", lw=1, alpha=0.7, label="reference")
    ax1.set_ylabel("position (m)")
    ax1.set_title("MPC (Adam shooting) on a 1 kg double integrator: |u| <= 1 N, |du/dt| <= 20 N/s")
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    for b in (-1.0, 1.0):
        ax2.axhline(b, color="k", lw=0.8, ls=":")
    ax2.set_ylabel("force u (N)")
    ax2.set_xlabel("time (s)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "mpc_double_integrator.png", dpi=110)
    plt.close(fig)


def pendulum(out: Path, seeds=6):
    task = tasks.load("mppi_pendulum_swingup")

    def run(seed):
        p = {**task.params, "controller": {**task.params["controller"], "seed": seed}}
        return task.run(p, record="trajectory").trajectory

    traj = jax.jit(jax.vmap(run))(jnp.arange(seeds, dtype=jnp.int32))
    t = np.asarray(traj.t[0])
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 5.2), sharex=True, height_ratios=(2.0, 1))
    for i in range(seeds):
        ax1.plot(t, np.asarray(traj.y[i, :, 0]), lw=1.2, label=f"seed {i}")
        ax2.plot(t, np.asarray(traj.u[i, :, 0]), lw=0.8)
    for a in (-np.pi, np.pi):
        ax1.axhline(a, color="k", lw=0.8, ls="--")
    ax1.set_ylabel("angle (rad), 0 = hanging")
    ax1.set_title("MPPI swing-up of a pendulum limited to |u| <= 3 N m (m g l = 9.81 N m)")
    ax1.legend(fontsize=8, ncol=3)
    ax1.grid(alpha=0.3)
    for b in (-3.0, 3.0):
        ax2.axhline(b, color="k", lw=0.8, ls=":")
    ax2.set_ylabel("torque u (N m)")
    ax2.set_xlabel("time (s)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "mpc_pendulum_swingup.png", dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/img", help="folder of the PNGs (default docs/img)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    double_integrator(out)
    pendulum(out)


if __name__ == "__main__":
    main()
