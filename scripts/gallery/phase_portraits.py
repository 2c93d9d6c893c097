"""The lecture's phase portraits: node, focus, saddle, spiral and centre, and the damped pendulum.

Each linear panel is ``x' = B x`` with the lecture's matrix: node ``diag(lambda, mu)``,
``lambda < mu < 0`` (every path enters along the slow eigenvector); focus ``diag(lambda, lambda)``
(straight lines into the origin); saddle ``diag(lambda, mu)``, ``lambda < 0 < mu`` (one stable
direction, every other path leaves); spiral sink ``[[a, -b], [b, a]]``, ``b > 0 > a``; centre
``[[0, -b], [b, 0]]`` (the undamped oscillator's closed orbits). The last panel is the damped
pendulum ``theta'' = -g / l sin(theta) - b theta'`` of ``jaxctrl.plants.pendulum`` in
``(theta, omega)`` space: stable spirals at the bottom, saddles at the top. Streamlines,
trajectories come from ``jaxctrl.plot.phase_portrait``; the pendulum's equilibria are found and
classified by ``jaxctrl.analysis.fixed_points``, the linear ones are the origin (filled marker:
stable; open: not; X: saddle).

    python scripts/gallery/phase_portraits.py [--quick] [--out DIR]
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from _common import parse, plt, save

import jaxctrl as jc
from jaxctrl import analysis, plot

# (name, B, starts): starts None puts 12 on the frame; the saddle's start close to its stable
# axis (x2 = 0) to show paths that come in before they leave, the centre's on a few radii.
SADDLE_STARTS = [(sx, s) for sx in (-2.0, 2.0) for s in (-0.6, -0.15, -0.02, 0.02, 0.15, 0.6)]
CENTRE_STARTS = [(r, 0.0) for r in (0.4, 0.8, 1.2, 1.6, 1.95)]
CASES = (
    ("node", [[-2.0, 0.0], [0.0, -0.5]], None),
    ("focus", [[-1.0, 0.0], [0.0, -1.0]], None),
    ("saddle", [[-1.0, 0.0], [0.0, 1.0]], SADDLE_STARTS),
    ("spiral sink", [[-0.3, -1.0], [1.0, -0.3]], None),
    ("centre", [[0.0, -1.0], [1.0, 0.0]], CENTRE_STARTS),
)


def main(argv=None):
    args = parse(__doc__, argv)
    steps = 300 if args.quick else 2000
    density = 0.35 if args.quick else 0.6  # streamlines: matplotlib's drawing is most of the time
    fig, axes = plt.subplots(2, 3, figsize=(11.5, 7.8))
    rows = []
    for ax, (name, B, starts) in zip(axes.ravel(), CASES, strict=False):
        Bj = jnp.asarray(B)
        ev = np.linalg.eigvals(np.asarray(B))
        evs = ", ".join(f"{e.real:g}" if abs(e.imag) < 1e-12 else f"{e.real:g}{e.imag:+g}j" for e in ev)
        rows.append(f"{name}: {evs}")
        plot.phase_portrait(
            lambda x, Bj=Bj: Bj @ x,
            (-2, 2),
            (-2, 2),
            ax=ax,
            starts=starts,
            horizon=10.0,
            steps=steps,
            labels=("x1", "x2"),
            title=f"{name}: B = {np.asarray(B).tolist()}\neigenvalues {evs}",
            density=density,
            fixed=False,  # the one equilibrium of x' = B x is the origin, classified by its eigenvalues
        )
        stable = bool(np.all(ev.real < 0))
        ax.plot(0, 0, "o" if name != "saddle" else "X", ms=10, mec="k", mfc="k" if stable else "white", zorder=6)
    ax = axes.ravel()[-1]
    pend = jc.plants.pendulum(m=1.0, l=1.0, b=0.5)
    plot.phase_portrait(
        analysis.open_field(pend),
        (-2 * np.pi, 2 * np.pi),
        (-6, 6),
        ax=ax,
        horizon=12.0,
        steps=steps,
        labels=("theta (rad)", "omega (rad/s)"),
        title="damped pendulum (m = l = 1, b = 0.5)\nbottom: stable spiral; top (+-pi): saddle",
        density=density,
    )
    for a in axes.ravel()[:-1]:
        a.set_aspect("equal")
    path = save(fig, args.out, "phase_portraits")
    print("eigenvalues: " + "; ".join(rows))
    return [path]


if __name__ == "__main__":
    main()
