"""P against PI under a constant load: cruise control up a 5 % hill.

Tasks cruise_slope_p and cruise_slope_pi: a 1000 kg car, drag 50 N s/m, on a slope of 0.05 rad,
from 20 m/s to a set speed of 25 m/s, traction force ``u = kp e (+ ki int e)``. At rest the
P law must supply the hill and the drag from the error alone, so the speed settles short of the
setpoint at ``v = (kp r - m g sin(slope)) / (kp + drag)``; the integral of PI finds that force
itself and the offset goes to zero (the lecture's steady-state error and its cure).

    python scripts/gallery/p_vs_pi_load.py [--quick] [--out DIR]
"""

from __future__ import annotations

import math

import jax
import numpy as np
from _common import parse, plt, save

from jaxctrl import tasks


def main(argv=None):
    args = parse(__doc__, argv)
    horizon = 20.0 if args.quick else 60.0
    runs = {}
    for name in ("cruise_slope_p", "cruise_slope_pi"):
        task = tasks.load(name, [f"sim.horizon={horizon}"])
        res = jax.jit(lambda p, task=task: task.run(p, record="trajectory"))(task.params)
        runs[name] = (task, res)
    task = runs["cruise_slope_p"][0]
    g = {k: float(task.get(task.params, f"plant.{k}")) for k in ("m", "drag", "slope", "g")}
    kp = float(task.get(task.params, "controller.kp"))
    r = float(task.get(task.params, "reference.value"))
    hill = g["m"] * g["g"] * math.sin(g["slope"])
    v_p = (kp * r - hill) / (kp + g["drag"])  # the P law's equilibrium: kp (r - v) = drag v + hill

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 5.6), sharex=True, height_ratios=(2, 1.2))
    finals = {}
    for (name, (tk, res)), color in zip(runs.items(), ("tab:red", "tab:blue"), strict=True):
        tr = res.trajectory
        t, v, u = np.asarray(tr.t), np.asarray(tr.y[:, 0]), np.asarray(tr.u[:, 0])
        law = "P" if name.endswith("_p") else "PI"
        gains = f"kp = {kp:g}" + (f", ki = {float(tk.get(tk.params, 'controller.ki')):g}" if law == "PI" else "")
        finals[law] = v[-1]
        ax1.plot(t, v, color=color, lw=1.8, label=f"{law} ({gains}): final {v[-1]:.2f} m/s, offset {r - v[-1]:.2f} m/s")
        ax2.plot(t, u, color=color, lw=1.4, label=f"{law} force")
    ax1.axhline(r, color="k", ls="--", lw=1, label=f"set speed {r:g} m/s")
    ax1.axhline(v_p, color="tab:red", ls=":", lw=1.2, label=f"P equilibrium (closed form) {v_p:.2f} m/s")
    ax1.set_ylabel("speed (m/s)")
    ax1.set_title("Cruise control up a 0.05 rad (5 %) hill: P keeps an offset, PI removes it")
    ax1.legend(fontsize=8, loc="lower right")
    ax1.grid(alpha=0.3)
    need = hill + g["drag"] * r
    ax2.axhline(need, color="k", ls=":", lw=1.1, label=f"hill + drag at {r:g} m/s: {need:.0f} N")
    ax2.set_ylabel("traction force (N)")
    ax2.set_xlabel("time (s)")
    ax2.legend(fontsize=8, loc="upper right")
    ax2.grid(alpha=0.3)
    path = save(fig, args.out, "p_vs_pi_load")
    print(f"final speed: P {finals['P']:.3f} m/s (closed form {v_p:.3f}), PI {finals['PI']:.3f} m/s; set {r:g} m/s")
    return [path]


if __name__ == "__main__":
    main()
