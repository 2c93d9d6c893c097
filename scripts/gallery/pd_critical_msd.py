"""The lecture's PD design: the mass-spring-damper made critically damped at 200 rad/s.

The plant ``m x'' + b x' + k x = u`` with ``m = 1``, ``k = 1e4``, ``b = 10`` (w0 = 100 rad/s,
zeta = 0.05) under ``u = kp (r - x) - kd (d/dt)``: the closed loop is
``x'' + (b + kd) x' + (k + kp) x = ...``, so ``w_n = 200`` and ``zeta = 1`` need
``kp = w_n^2 m - k = 3e4`` and ``kd = 2 zeta w_n m - b = 390``. Differentiating the measurement
(``u = kp (r - x) - kd x'``) gives exactly that second-order loop, ``x(t) = x_f (1 - (1 + w_n t)
e^{-w_n t})`` with ``x_f = kp / (k + kp) = 0.75`` (the spring keeps a static offset); differentiating
the error adds the zero ``s = -kp / kd`` and a kick of ``kd r / h`` at the step, and overshoots.
Built from the functional API (``jc.plants.mass_spring_damper``, ``jc.controllers.pd``).

    python scripts/gallery/pd_critical_msd.py [--quick] [--out DIR]
"""

from __future__ import annotations

import jax
import numpy as np
from _common import parse, plt, save

import jaxctrl as jc

M, B, K = 1.0, 10.0, 1e4  # the lecture's plant
W_N, ZETA = 200.0, 1.0  # the design
KP = W_N**2 * M - K  # 3e4
KD = 2 * ZETA * W_N * M - B  # 390
DT = 1e-4


def main(argv=None):
    args = parse(__doc__, argv)
    steps = 300 if args.quick else 600  # 30 ms / 60 ms: many time constants 1 / w_n = 5 ms
    plant = jc.plants.mass_spring_damper(m=M, b=B, k=K)
    runs = {}
    for on in ("measurement", "error"):
        system = jc.closed_loop(plant, jc.controllers.pd(kp=KP, kd=KD, derivative_on=on))
        exp = jc.experiment(system, jc.signals.step(1.0), dt=DT, steps=steps)
        runs[on] = jax.jit(lambda p, exp=exp: exp.run(p, record="trajectory").trajectory)(exp.params)

    t = np.asarray(runs["measurement"].t)
    xf = KP / (K + KP)
    closed = xf * (1 - (1 + W_N * t) * np.exp(-W_N * t))
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 5.8), sharex=True, height_ratios=(2, 1.2))
    stats = {}
    for on, color in (("measurement", "tab:blue"), ("error", "tab:red")):
        tr = runs[on]
        x, u = np.asarray(tr.y[:, 0]), np.asarray(tr.u[:, 0])
        over = 100 * max(x.max() - xf, 0.0) / xf
        stats[on] = (over, u[0], u.max())
        ax1.plot(t * 1e3, x, color=color, lw=1.8, label=f"D on the {on}: overshoot {over:.1f} % of the final value")
        ax2.plot(t * 1e3, u, color=color, lw=1.3, label=f"D on the {on}: u(0) = {u[0]:.3g} N")
    ax1.plot(t * 1e3, closed, "k:", lw=1.4, label="closed form, critically damped")
    ax1.axhline(xf, color="0.4", ls="--", lw=0.9, label=f"final value kp / (k + kp) = {xf:g}")
    ax1.axhline(1.0, color="0.6", ls="-.", lw=0.9, label="reference r = 1")
    ax1.set_ylabel("position x (m)")
    design = f"kp = {KP:g}, kd = {KD:g} (w_n = {W_N:g} rad/s, zeta = {ZETA:g})"
    ax1.set_title(f"PD on m = 1, k = 1e4, b = 10: {design}", fontsize=10)
    ax1.legend(fontsize=8, loc="lower right")
    ax1.grid(alpha=0.3)
    # The kick is one control period of kd r / h: clip the axis to the rest of the signals.
    body = np.concatenate([np.asarray(runs["measurement"].u[:, 0]), np.asarray(runs["error"].u[2:, 0])])
    lo, hi = body.min(), body.max()
    ax2.set_ylim(lo - 0.1 * (hi - lo), hi + 0.25 * (hi - lo))
    ax2.annotate(
        f"kick: kd r / h = {KD / DT:.3g} N for one step (off scale)",
        (0.0, hi + 0.2 * (hi - lo)),
        xytext=(6.0, hi + 0.1 * (hi - lo)),
        fontsize=8,
        color="tab:red",
        arrowprops=dict(arrowstyle="->", color="tab:red"),
    )
    ax2.set_ylabel("force u (N)")
    ax2.set_xlabel("time (ms)")
    ax2.legend(fontsize=8, loc="lower right")
    ax2.grid(alpha=0.3)
    path = save(fig, args.out, "pd_critical_msd")
    err = np.abs(np.asarray(runs["measurement"].y[:, 0]) - closed).max()
    print(
        f"kp = {KP:g}, kd = {KD:g}; overshoot: D on measurement {stats['measurement'][0]:.2f} % "
        f"(max |x - continuous closed form| = {err:.1e} m at h = {DT:g} s), D on error {stats['error'][0]:.1f} %"
    )
    print(f"u at the step: {stats['measurement'][1]:.4g} N on measurement, {stats['error'][1]:.4g} N on error")
    return [path]


if __name__ == "__main__":
    main()
