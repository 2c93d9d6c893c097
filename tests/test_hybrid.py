"""Hybrid control laws (kind = "sequence") and the coastal navigator.

The switching rule is checked on a hand-computable example: an integrator ``x' = u`` driven up
at ``u = +1`` and down at ``u = -1`` by two laws with thresholds between the grid points of
``x`` (0.01 per controller period), so every switching instant is known in closed form. The
navigator (the box and range rays of ``unicycle_box``) is checked for a lap without collision
at several speeds (slow).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxctrl as jc
from jaxctrl import tasks
from jaxctrl.controllers import hybrid as H
from jaxctrl.plants import room

DT = 0.01  # physics step and controller period of the integrator examples, s


def updown(up_until=1.005, down_until=0.005, kp=None):
    """Integrator ``x' = u`` from 0: law "up" (``u = 1``, or P control to the reference with
    ``kp``) until ``x > up_until``; law "down" (``u = -1``) until ``x < down_until``. Each
    law's trigger is the other's termination, so the laws alternate."""
    up = H.turn(rate=1.0) if kp is None else jc.controllers.p(kp=kp)
    laws = [
        H.law(up, name="up", trigger=f"y[0] < {down_until}", until=f"y[0] > {up_until}"),
        H.law(H.turn(rate=-1.0), name="down", trigger=f"y[0] > {up_until}", until=f"y[0] < {down_until}"),
    ]
    system = jc.closed_loop(jc.plants.first_order(a=0.0, b=1.0, integrator="euler"), H.sequence(laws))
    return system


def run(system, horizon, ref=1.0, record="both", params=None):
    exp = jc.experiment(system, jc.signals.constant(ref), dt=DT, horizon=horizon)
    return exp, exp.run(params, record=record)


def reference_laws(y, up_until, down_until):
    """The switching rule of the module docstring, written out in Python for two laws whose
    triggers are the other's termination: the law active over each period."""
    law, out = 0 if y[0] < down_until else 1, []
    for yk in y:
        if law == 0 and yk > up_until:
            law = 1
        elif law == 1 and yk < down_until:
            law = 0
        out.append(law)
    return np.array(out)


def test_switching_follows_the_thresholds_exactly():
    # Up from 0 at 1 per s: x = 0.01 k at update k; x > 1.005 first at k = 101, where "down"
    # takes over (its trigger x > 1.005 holds), then x < 0.005 first at k = 202 (x = 0), ...
    exp, res = run(updown(), horizon=5.0)
    y = np.asarray(res.trajectory.y_meas[:, 0])
    u = np.asarray(res.trajectory.u_cmd[:, 0])
    switch_ticks = np.flatnonzero(np.diff(u)) + 1
    np.testing.assert_array_equal(switch_ticks, [101, 202, 303, 404])
    expected = np.where(reference_laws(y, 1.005, 0.005) == 0, 1.0, -1.0)
    np.testing.assert_array_equal(u, expected)
    np.testing.assert_allclose(y[[101, 202, 303, 404]], [1.01, 0.0, 1.01, 0.0], atol=1e-5)
    # The switch record: 4 switches; stays between switches of 101 periods; 4 per 5 s.
    m = res.metrics
    assert int(m["law_switches"]) == 4
    np.testing.assert_allclose(float(m["law_min_dwell"]), 1.01, rtol=1e-5)
    np.testing.assert_allclose(float(m["law_switch_rate"]), 4 / 5.0, rtol=1e-5)
    assert int(m["law"]) == 0  # "up" again after the switch at 4.04 s
    # The replayed laws match the commands, and end with the same switch count.
    laws, final = H.law_trace(
        exp.system.controller,
        exp.params["controller"],
        exp.reference,
        exp.params["reference"],
        res.trajectory.y_meas,
        DT,
    )
    np.testing.assert_array_equal(np.asarray(laws), reference_laws(y, 1.005, 0.005))
    assert int(final.switches) == 4


# (up until, down trigger, down until, up trigger) -> (switches in 3 s, shortest stay, s), from
# the closed form: x rises and falls by 0.01 per period, each switch on the first grid point
# past its threshold.
CASES = {
    "wide band": ((1.005, 1.005, 0.005, 0.005), 2, 1.01),  # switches at k = 101, 202
    "narrower": ((0.305, 0.305, 0.005, 0.005), 9, 0.31),  # k = 31, 62, ..., 279
    # Thresholds one step of x apart: after k = 51 the laws alternate every 2 periods, chatter.
    "chatter": ((0.505, 0.505, 0.495, 0.495), 125, 0.02),  # k = 51, 53, ..., 299
    # "up" ends at x > 0.505, but "down" may start only once x > 0.805: at k = 81, for good.
    "no successor yet": ((0.505, 0.805, -5.0, -5.0), 1, math.inf),
}
PATHS = ("controller.until.up.y0", "controller.trigger.down.y0", "controller.until.down.y0", "controller.trigger.up.y0")


def test_switch_metrics_and_vmapped_runs_equal_single_runs():
    exp, _ = run(updown(), horizon=3.0, record="metrics")

    def one(v):
        p = exp.params
        for i, path in enumerate(PATHS):
            p = exp.set(p, path, v[i])
        res = exp.run(p, record="both")
        m = res.metrics
        return res.trajectory.u_cmd[:, 0], m["law_switches"], m["law_min_dwell"], m["law_switch_rate"]

    table = jnp.asarray([c[0] for c in CASES.values()])
    batch = jax.jit(jax.vmap(one))(table)
    single = jax.jit(one)
    for i, (name, (_, n, dwell)) in enumerate(CASES.items()):
        u, ns, ds, _ = single(table[i])
        np.testing.assert_array_equal(np.asarray(batch[0][i]), np.asarray(u), err_msg=name)
        assert int(batch[1][i]) == int(ns) == n, (name, int(batch[1][i]), int(ns))
        np.testing.assert_allclose(float(batch[2][i]), float(ds), rtol=1e-6, err_msg=name)
        np.testing.assert_allclose(float(batch[2][i]), dwell, rtol=1e-5, err_msg=name)
        np.testing.assert_allclose(float(batch[3][i]), n / 3.0, rtol=1e-5, err_msg=name)
    u = np.asarray(batch[0][3])
    np.testing.assert_array_equal(np.flatnonzero(np.diff(u)) + 1, [81])


def test_gradient_through_the_sequence_matches_finite_differences(x64):
    # P control toward r = 1 until x > 0.8, then "down": d ISE / d kp of the P law. A step of
    # 1e-6 in kp moves no switching instant (the crossings are far from the thresholds).
    system = updown(up_until=0.8, down_until=0.3, kp=2.0)
    exp = jc.experiment(system, jc.signals.constant(1.0), dt=DT, horizon=1.5)

    def ise(kp):
        return exp.run(exp.set(exp.params, "controller.laws.up.kp", kp)).metrics["ise"]

    f, grad = jax.jit(ise), jax.jit(jax.grad(ise))
    for kp in (1.5, 2.0, 3.0):
        g = float(grad(kp))
        eps = 1e-6
        fd = (float(f(kp + eps)) - float(f(kp - eps))) / (2 * eps)
        assert np.isfinite(g) and g != 0.0
        np.testing.assert_allclose(g, fd, rtol=1e-5)


@pytest.mark.slow
def test_sweep_over_a_law_gain_equals_single_runs():
    exp, _ = run(updown(up_until=0.8, down_until=0.3, kp=2.0), horizon=2.0, record="metrics")
    ds = jc.sweep(exp, [{"path": "controller.laws.up.kp", "values": [1.0, 2.0, 4.0]}], progress=False)
    for i, kp in enumerate([1.0, 2.0, 4.0]):
        m = exp.run(exp.set(exp.params, "controller.laws.up.kp", kp), metric_samples=512).metrics
        np.testing.assert_allclose(float(ds.ise.values[i]), float(m["ise"]), rtol=1e-5)


def test_task_paths_and_bad_conditions():
    task = tasks.load("coastal_navigator")
    assert task.param_path("controller.laws.follow.k1") == ("controller", "laws", "follow", "k1")
    assert float(task.get(task.params, "controller.until.follow.range_diag")) == 1.5
    assert float(task.get(task.params, "controller.trigger.follow.range_side")) == 1.0
    assert float(task.get(task.params, "controller.laws.follow.v0")) == 1.0  # the plant's speed
    cfg = tasks.read_config(tasks.resolve("coastal_navigator"))
    bad = [
        (
            "trigger",
            "range_dig < 1.2",
            "controller.laws[0].trigger: unknown output 'range_dig' (did you mean 'range_diag'",
        ),
        ("until", "range_diag >> 1.5", "controller.laws[0].until: expected 'OUTPUT OP VALUE'"),
        ("until", {"signal": "range_diag", "op": "!=", "value": 1.0}, "controller.laws[0].until: op: expected one of"),
        ("inputs", ["wall_distance", "heading"], "controller.laws[0].inputs: unknown output 'heading'"),
        ("kind", "wall_folower", "controller.laws[0].kind: unknown kind 'wall_folower' (did you mean 'wall_follower'"),
        ("k3", 1.0, "controller.laws[0].k3: controller kind 'wall_follower' has no field 'k3'"),
        ("v0", 0.0, "controller.laws[0].v0: expected a non-zero speed"),
        ("inputs", 3.5, "controller.laws[0].inputs: expected a non-empty list of outputs, got 3.5"),
        (
            "until",
            "y[12] > 1.5",
            "controller.kind: 'sequence' does not fit plant 'unicycle_box', which has 9 outputs and 1 input: "
            "ValueError: laws[0].until: reads output y[12], but the plant's output has shape (9,)",
        ),
    ]
    for key, value, message in bad:
        c = {
            **cfg,
            "controller": {
                **cfg["controller"],
                "laws": [dict(cfg["controller"]["laws"][0])] + cfg["controller"]["laws"][1:],
            },
        }
        c["controller"]["laws"][0][key] = value
        with pytest.raises(jc.ConfigError) as exc:
            tasks.build(c, "nav.toml")
        assert str(exc.value).startswith(f"nav.toml: {message}"), str(exc.value)


def test_range_rays_and_clearance_against_geometry():
    # Robot at (0, 1.75) heading +x beside the box [-2, -1.25, 2, 1.25]: the side ray meets the
    # top face 0.5 below, the diagonal one at 0.5 sqrt(2), the front one nothing (max_range).
    plant = room.unicycle_box()
    y = dict(zip(room.OUTPUTS, np.asarray(plant.observe(plant.params, plant.init(plant.params))), strict=True))
    np.testing.assert_allclose(
        [y["range_side"], y["range_diag"], y["range_front"]], [0.5, 0.5 * math.sqrt(2), 3.0], rtol=1e-6
    )
    np.testing.assert_allclose([y["clearance"], y["wall_distance"], y["wall_heading"]], [0.5, 0.5, 0.0], atol=1e-6)
    # Turned by 0.2 rad away from the face: the two-ray estimate is exact for a straight wall.
    x = (jnp.ones(1) * 0.0, jnp.ones(1) * 1.75, jnp.ones(1) * 0.2)
    y = dict(zip(room.OUTPUTS, np.asarray(plant.observe(plant.params, x)), strict=True))
    np.testing.assert_allclose([y["wall_distance"], y["wall_heading"]], [0.5, 0.2], rtol=1e-5)
    np.testing.assert_allclose(y["range_side"], 0.5 / math.cos(0.2), rtol=1e-6)
    # Beyond the corner (3, 2): distance to the corner point (2, 1.25).
    x = (jnp.ones(1) * 3.0, jnp.ones(1) * 2.0, jnp.ones(1) * 0.0)
    y = dict(zip(room.OUTPUTS, np.asarray(plant.observe(plant.params, x)), strict=True))
    np.testing.assert_allclose(y["clearance"], math.hypot(1.0, 0.75), rtol=1e-6)


def _lap(speeds, horizon):
    task = tasks.load("coastal_navigator").replace(steps=int(round(horizon / DT)))

    def one(v):
        p = task.params
        for path in ("plant.v0", "controller.laws.follow.v0", "controller.laws.corner.v0"):
            p = task.set(p, path, v)
        res = task.run(p, record="both")
        return res.trajectory.y, res.metrics

    return jax.jit(jax.vmap(one))(jnp.asarray(speeds))


@pytest.mark.slow
def test_navigator_laps_the_box_without_collision_at_several_speeds():
    # Lap length about 2 (4 + 2.5) + 2 pi 0.5 m; 1.1 laps at the slowest speed.
    speeds = [0.5, 1.0, 1.5, 2.0, 2.5]
    ys, mets = _lap(speeds, horizon=1.1 * 16.2 / min(speeds))
    for i, v in enumerate(speeds):
        y = np.asarray(ys[i])
        angle = np.unwrap(np.arctan2(y[:, room.OUTPUTS.index("py")], y[:, room.OUTPUTS.index("px")]))
        laps = -(angle - angle[0]) / (2 * np.pi)  # clockwise
        assert laps[-1] >= 1.0, f"v0 = {v}: {laps[-1]:.2f} laps"
        clearance = y[:, 0]
        assert clearance.min() > 0.45 and clearance.max() < 0.85, (v, clearance.min(), clearance.max())
        # Three switches per corner, four corners per lap, no chatter.
        n = int(mets["law_switches"][i])
        assert 12 * math.floor(laps[-1]) <= n <= 12 * math.ceil(laps[-1]), (v, n, laps[-1])
        assert float(mets["law_min_dwell"][i]) > 0.1


@pytest.mark.slow
def test_navigator_gradient_and_sweep_of_the_follower_gain():
    task = tasks.load("coastal_navigator")

    def iae(k1):
        return task.run(task.set(task.params, "controller.laws.follow.k1", k1)).metrics["iae"]

    g = jax.grad(iae)(2.6)
    assert np.isfinite(float(g)) and float(g) != 0.0
    ds = jc.sweep(task, [{"path": "controller.laws.follow.k1", "values": [2.0, 2.6, 3.2]}], progress=False)
    for i, k1 in enumerate([2.0, 2.6, 3.2]):
        np.testing.assert_allclose(float(ds.iae.values[i]), float(iae(k1)), rtol=1e-3)
