"""An MLP policy against a PID on the same plant and loss, both tuned by ``jaxctrl tune``.

    python scripts/mlp_vs_pid.py [--steps N] [--out DIR] [--png FILE] [--json FILE]

Tunes the tasks ``mlp_vs_pid`` (kind "mlp", ``[tune] params = ["controller.weights"]``) and
``mlp_vs_pid_pid`` (kp, ki, kd) with the code of ``jaxctrl tune`` (each writes its tuned.json,
history and figures under ``--out``), then draws the comparison: the responses to the three
steps of the loss's scenarios (0.5, 1 and 1.5 m), the forces (saturating at +-4 N) and the
loss per iteration. Prints the final losses per scenario and the exact step metrics.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import numpy as np

from jaxctrl import tasks
from jaxctrl.commands.tune import tune_task

ROOT = Path(__file__).resolve().parents[1]
TASKS = {"MLP policy": "mlp_vs_pid", "PID": "mlp_vs_pid_pid"}
STEPS = (0.5, 1.0, 1.5)


def responses(task, params):
    """Trajectories of the three steps: ``t (steps,)``, ``y``, ``u`` each ``(3, steps)``."""

    def one(value):
        p = task.set(params, "reference.value", value)
        tr = task.run(p, record="trajectory").trajectory
        return tr.y[:, 0], tr.u[:, 0]

    y, u = jax.jit(jax.vmap(one))(np.asarray(STEPS, np.float32))
    t = np.arange(task.steps) * task.dt
    return t, np.asarray(y), np.asarray(u)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, help="tuning iterations of both (default: the tasks' tune.steps)")
    ap.add_argument("--out", default="runs/mlp_vs_pid", help="tuning outputs (tuned.json ...), one folder per task")
    ap.add_argument("--png", default=str(ROOT / "docs" / "img" / "mlp_vs_pid.png"))
    ap.add_argument("--json", help="write the summary here")
    args = ap.parse_args(argv)

    rows, runs = {}, {}
    for label, name in TASKS.items():
        task = tasks.load(name)
        res, report = tune_task(task, out=Path(args.out) / name, steps=args.steps, force=True)
        runs[label] = (res.history["loss"][res.best_start], responses(task, res.params))
        rows[label] = {
            "task": name,
            "tuned_numbers": int(res.info["n_numbers"]),
            "initial_loss": report["initial_loss"],
            "loss": report["loss"],
            "scenario_loss": dict(zip(map(str, STEPS), report["scenario_loss_after"], strict=True)),
            "iterations": report["settings"]["steps"],
            "wall_time_s": report["run"]["wall_time_s"],
            "metrics_1m": {k: report["metrics_after"][k] for k in ("iae", "overshoot", "settling_time", "rise_time")},
        }
        if label == "PID":
            rows[label]["gains"] = report["best"]
    for label, r in rows.items():
        per = ", ".join(f"{k} m: {v:.4f}" for k, v in r["scenario_loss"].items())
        m = r["metrics_1m"]
        print(
            f"{label:<11} {r['tuned_numbers']:>3} numbers  loss {r['initial_loss']:.4f} -> {r['loss']:.4f} "
            f"({per});  1 m step: IAE {m['iae']:.4f}, overshoot {m['overshoot']:.2f} %, "
            f"settling {m['settling_time']:.2f} s  [{r['wall_time_s']:.1f} s]"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    plot(runs, rows, args.png)
    print(f"wrote {args.png}")


def plot(runs, rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    colors = ("tab:blue", "tab:orange", "tab:green")
    for label, (loss, (t, y, u)) in runs.items():
        style = "-" if label != "PID" else "--"
        for i, v in enumerate(STEPS):
            ax[0].plot(t, y[i], style, color=colors[i], lw=1.4, label=f"{label}, {v} m" if i in (0, 2) else None)
            ax[0].axhline(v, color="0.8", lw=0.6, zorder=0)
            ax[1].plot(t, u[i], style, color=colors[i], lw=1.2)
        ax[2].semilogy(np.arange(1, loss.size + 1), loss, style, color="k", label=f"{label}: {rows[label]['loss']:.4f}")
    ax[0].set(xlabel="t (s)", ylabel="x (m)", title="steps of 0.5, 1, 1.5 m (MLP solid, PID dashed)")
    ax[0].legend(fontsize=7, loc="lower right")
    ax[1].axhline(4.0, color="0.6", lw=0.6, ls=":")
    ax[1].axhline(-4.0, color="0.6", lw=0.6, ls=":")
    ax[1].set(xlabel="t (s)", ylabel="u (N)", title="force (limits +-4 N)", xlim=(0, 2.5))
    ax[2].set(xlabel="iteration", ylabel="loss (mean IAE + 1e-3 effort)", title="tuning: loss per iteration")
    ax[2].legend(fontsize=8)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
