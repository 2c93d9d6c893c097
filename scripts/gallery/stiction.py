"""Static friction ("stiction"): P stalls short of the target, PI creeps on in stick-slip jumps.

Tasks stiction_p and stiction_pi: a joint (inertia 0.1 kg m^2, damping 1 N m s) with Coulomb
friction 0.3 N m while sliding and a breakaway torque of 0.5 N m at rest, stepped to 1 rad.
Under P (kp = 2) it stops for good where the torque ``kp e`` no longer breaks it free: anywhere
with ``|e| <= static / kp = 0.25 rad`` (the lecture's steady-state error from stiction). Under PI
(ki = 1) the integral keeps growing while the joint is stuck until the torque passes 0.5 N m; the
joint then jumps, overshoots, sticks again and the integral winds the other way: stick-slip
hunting around the target. The velocity is the finite difference of the recorded angle.

    python scripts/gallery/stiction.py [--quick] [--out DIR]
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from _common import parse, plt, save

from jaxctrl import tasks


def main(argv=None):
    args = parse(__doc__, argv)
    horizon = 15.0 if args.quick else 60.0
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(7.5, 7.4), sharex=True, height_ratios=(2, 1.2, 1.1))
    # stiction_p is stiction_pi with ki = 0: both laws are one vmapped rollout over controller.ki.
    task = tasks.load("stiction_pi", [f"sim.horizon={horizon}"])
    ki = float(task.get(task.params, "controller.ki"))

    def run(k):
        return task.run(task.set(task.params, "controller.ki", k), record="trajectory").trajectory

    traj = jax.jit(jax.vmap(run))(jnp.array([0.0, ki]))
    t = np.asarray(traj.t[0])
    rows = []
    for i, (law, color) in enumerate((("P", "tab:red"), (f"PI (ki = {ki:g})", "tab:blue"))):
        y, u = np.asarray(traj.y[i, :, 0]), np.asarray(traj.u[i, :, 0])
        v = np.gradient(y, task.dt)
        moving = np.abs(v) > 1e-4
        slips = int(np.count_nonzero(moving[1:] & ~moving[:-1]))  # starts of motion after a stop
        rows.append(f"{law}: final error {1 - y[-1]:+.3f} rad, {slips} slips after the first stop")
        ax1.plot(t, y, color=color, lw=1.8, label=f"{law}: final error {1 - y[-1]:+.3f} rad, {slips} slips")
        ax2.plot(t, u, color=color, lw=1.3, label=f"{law} torque")
        ax3.plot(t, v, color=color, lw=1.2)
    kp = float(task.get(task.params, "controller.kp"))
    static = float(task.get(task.params, "plant.static"))
    coulomb = float(task.get(task.params, "plant.coulomb"))
    ax1.axhline(1.0, color="k", ls="--", lw=1, label="target 1 rad")
    band = static / kp
    ax1.axhspan(1 - band, 1 + band, color="tab:red", alpha=0.08, label=f"P can stall: |e| <= static / kp = {band:g}")
    ax1.set_ylabel("angle (rad)")
    ax1.set_title(f"Joint with stiction (breakaway {static:g} N m, sliding {coulomb:g} N m), kp = {kp:g}")
    ax1.legend(fontsize=8, loc="lower right")
    ax1.grid(alpha=0.3)
    for s in (static, -static):
        ax2.axhline(s, color="0.4", ls=":", lw=1.1, label="breakaway +-0.5 N m" if s > 0 else None)
    ax2.set_ylabel("torque u (N m)")
    ax2.set_ylim(-1.0, 2.2)
    ax2.legend(fontsize=8, loc="upper right")
    ax2.grid(alpha=0.3)
    ax3.set_ylabel("velocity (rad/s)")
    ax3.set_xlabel("time (s)")
    ax3.grid(alpha=0.3)
    path = save(fig, args.out, "stiction")
    print("; ".join(rows))
    return [path]


if __name__ == "__main__":
    main()
