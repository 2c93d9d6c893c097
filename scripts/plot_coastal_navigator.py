"""The coastal navigator's path around the box, coloured by the active law.

    python scripts/plot_coastal_navigator.py [--out docs/img/coastal_navigator.png] [--set plant.v0=1.5 ...]

Runs the built-in task ``coastal_navigator`` once, replays the sequence over the recorded
measurements (``jaxctrl.controllers.hybrid.law_trace``) to get the law behind every command,
and draws the path in the plane with the box, and the clearance to the box over time.
"""

import argparse

import numpy as np

from jaxctrl import tasks
from jaxctrl.controllers import hybrid
from jaxctrl.plants import room

COLOURS = ("tab:blue", "tab:orange", "tab:red", "tab:green", "tab:purple")


def main(out: str, overrides):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Rectangle

    task = tasks.load("coastal_navigator", overrides)
    res = task.run(record="both")
    traj = res.trajectory
    n_sub = round((task.control_period or task.dt) / task.dt)
    ctrl = task.system.controller
    laws, _ = hybrid.law_trace(
        ctrl,
        task.params["controller"],
        task.reference,
        task.params["reference"],
        traj.y_meas[::n_sub],
        n_sub * task.dt,
    )
    law = np.repeat(np.asarray(laws), n_sub)
    names = ctrl.update.laws
    y, t = np.asarray(traj.y), np.asarray(traj.t)
    px, py = y[:, room.OUTPUTS.index("px")], y[:, room.OUTPUTS.index("py")]
    m = res.metrics

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.6), gridspec_kw={"width_ratios": [1.25, 1]})
    xmin, ymin, xmax, ymax = np.asarray(task.params["plant"]["box"], float)
    ax.add_patch(Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, color="0.75", zorder=0))
    pts = np.stack([px, py], axis=1)
    segs = np.stack([pts[:-1], pts[1:]], axis=1)
    colours = [COLOURS[k % len(COLOURS)] for k in law[:-1]]
    ax.add_collection(LineCollection(segs, colors=colours, linewidths=2.2))
    ax.plot(px[0], py[0], "ko", ms=5)
    ax.annotate("start", (px[0], py[0]), textcoords="offset points", xytext=(4, 6), fontsize=9)
    for k, name in enumerate(names):
        ax.plot([], [], color=COLOURS[k % len(COLOURS)], lw=2.2, label=name)
    ax.legend(loc="center", fontsize=9, title="active law", title_fontsize=9, frameon=False)
    ax.set_aspect("equal")
    pad = 1.0
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    v0 = float(task.params["plant"]["v0"])
    ax.set_title(f"coastal navigator, v0 = {v0:g} m/s, clockwise around the box")

    clearance = y[:, 0]
    bx.scatter(t, clearance, c=[COLOURS[k % len(COLOURS)] for k in law], s=2, lw=0)
    bx.axhline(float(np.asarray(task.params["reference"]["value"]).ravel()[0]), color="k", lw=0.8, ls="--")
    bx.set_xlabel("t (s)")
    bx.set_ylabel("clearance to the box (m)")
    bx.set_ylim(0.0, max(1.0, float(clearance.max()) + 0.1))
    bx.set_title(
        f"{int(m['law_switches'])} switches, shortest stay {float(m['law_min_dwell']):.2f} s, "
        f"min clearance {float(clearance.min()):.2f} m",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"wrote {out}: {int(m['law_switches'])} switches, clearance {clearance.min():.3f} to {clearance.max():.3f} m")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/img/coastal_navigator.png")
    ap.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", help="task override, as jaxctrl --set")
    args = ap.parse_args()
    main(args.out, args.set)
