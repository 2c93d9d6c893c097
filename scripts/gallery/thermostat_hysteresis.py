"""The lecture's thermostat with and without hysteresis: chatter against a bounded limit cycle.

The room of the lecture exercise (tasks hvac_bang_bang_chatter / hvac_bang_bang_hysteresis):
the air conditioner is switched at 2 Hz, ON cools 2 F per period, OFF warms 2 F per period,
to a 70 F setpoint. Without hysteresis it switches on every period once it arrives; a +-2 F
band keeps the last state inside the band and switches only at its edges. The room starts at
89 F rather than the lecture's 90 F: the sampled temperature then moves on odd degrees and never
lands exactly on a threshold (70, 68 or 72 F), where float rounding would decide the switch.

    python scripts/gallery/thermostat_hysteresis.py [--quick] [--out DIR]
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from _common import parse, plt, save, switches

from jaxctrl import tasks


def main(argv=None):
    args = parse(__doc__, argv)
    horizon = 10.0 if args.quick else 30.0
    task = tasks.load("hvac_bang_bang_hysteresis", [f"sim.horizon={horizon}", "sim.x0=[89.0]"])
    bands = jnp.array([0.0, 2.0])  # hvac_bang_bang_chatter has hysteresis = 0, the other task 2 F

    # One rollout per band, vmapped over the band: one compiled program for both curves.
    def run(hb):
        return task.run(task.set(task.params, "controller.hysteresis", hb), record="trajectory").trajectory

    traj = jax.jit(jax.vmap(run))(bands)
    t = np.asarray(traj.t[0])
    temp, ac = np.asarray(traj.y[..., 0]), np.asarray(traj.u_cmd[..., 0])
    setpoint = float(task.get(task.params, "reference.value"))
    counts = [switches(a) for a in ac]

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 5.4), sharex=True, height_ratios=(2.2, 1))
    colors = ("tab:red", "tab:blue")
    for i, hb in enumerate(np.asarray(bands)):
        label = f"hysteresis +-{hb:g} F: {counts[i]} switches" if hb else f"no hysteresis: {counts[i]} switches"
        ax1.plot(t, temp[i], color=colors[i], lw=1.6, label=label)
        ax2.step(t, ac[i] + 1.5 * (1 - i), where="post", color=colors[i], lw=1.2)
    ax1.axhline(setpoint, color="k", ls="--", lw=1, label=f"setpoint {setpoint:g} F")
    ax1.axhspan(setpoint - 2.0, setpoint + 2.0, color="tab:blue", alpha=0.1, label="band 68-72 F")
    ax1.set_ylabel("temperature (F)")
    ax1.set_ylim(setpoint - 6, float(temp.max()) + 2)
    ax1.legend(fontsize=8, loc="upper right")
    ax1.grid(alpha=0.3)
    ax1.set_title("Bang-bang thermostat at 2 Hz (ON: -2 F per period, OFF: +2 F), from 89 F")
    ax2.set_yticks([0, 1, 1.5, 2.5], ["OFF", "ON", "OFF", "ON"])
    ax2.text(0.3, 2.15, "no hysteresis", va="center", fontsize=8, color=colors[0])
    ax2.text(0.3, 0.65, "+-2 F band", va="center", fontsize=8, color=colors[1])
    ax2.set_ylabel("air conditioner")
    ax2.set_xlabel("time (s)")
    ax2.grid(alpha=0.3)
    path = save(fig, args.out, "thermostat_hysteresis")
    print(f"switches in {horizon:g} s: no hysteresis {counts[0]}, +-2 F band {counts[1]}")
    tail = t > horizon / 2
    print(
        "temperature swing in the second half: "
        f"{np.ptp(temp[0][tail]):.2f} F without, {np.ptp(temp[1][tail]):.2f} F with the band"
    )
    return [path]


if __name__ == "__main__":
    main()
