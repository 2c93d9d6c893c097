"""Robot arms simulated with MuJoCo MJX: the ``mjx_arm`` plant kind.

An :class:`Arm` holds what is static about an arm (the compiled ``mujoco.MjModel``, which
outputs it reports, the end-effector site); :func:`mjx_arm` turns it into a :class:`Plant`
whose physical parameters are params leaves, so ``jax.vmap`` sweeps payloads, link masses,
joint damping, friction loss, armature and gravity like gains, and ``jax.grad`` differentiates
through them. ``plant.prepare`` builds the traced ``mjx.Model`` once per rollout and recomputes
every quantity MuJoCo's compiler derives from masses and inertias (``mj_setConst``: subtree
masses, ``body_invweight0``, ``dof_invweight0``, ``dof_M0``, ``actuator_acc0``, the mean
inertia), so a params sweep equals recompiling the model with C MuJoCo.

Params (``plant.*`` in task files; ``nq = nv`` joints for the hinge arms here):

    x0              (2 nq,)  initial [qpos (rad), qvel (rad/s)]; default: keyframe "home" or 0
    payload_mass    ()       kg, the mass of body "payload" (models that have one)
    payload_com     (3,)     m, its centre of mass in the payload body frame
    payload_radius  ()       m, the payload is a solid sphere of this radius (inertia 2/5 m r^2)
    link_mass       (nlink,) kg, the masses of the moving bodies; inertias scale with them
    damping         (nv,)    N m s/rad, joint viscous damping
    armature        (nv,)    kg m^2, reflected rotor inertia
    frictionloss    (nv,)    N m, dry friction (a constraint in MuJoCo; present only where the
                             model or the task sets it, because its rows cost speed)
    gravity         (3,)     m/s^2

State: :class:`ArmState` (qpos, qvel, act, qacc_warmstart, sensordata), the part of
``mjx.Data`` that carries from one step to the next. The input ``u`` is the actuator controls
``(nu,)`` (N m for the built-in torque motors, clamped to their limits by MuJoCo); the
disturbance ``(nu,)`` is a joint torque added as ``qfrc_applied`` on each actuated joint.
A plant step of ``dt`` runs ``dt / timestep`` MuJoCo steps (``dt`` must be a whole multiple).

Outputs ``y`` are the concatenation of ``outputs``, in order: ``"qpos"`` (nq), ``"qvel"`` (nv),
``"site_pos"`` (3, the site's world position, m), ``"site_x"`` / ``"site_y"`` / ``"site_z"``
(1 each), ``"sensors"`` (all sensor data) or a sensor's name. Metrics compare the first ``nr``
outputs with the reference, so put first what the reference describes. Sensor values are the
ones MuJoCo computes during a step (from the state at its start), as after ``mj_step`` in C.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxctrl import registry as _R
from jaxctrl._types import Plant
from jaxctrl.registry import ConfigError

MODELS = {
    "arm1": "arm1.xml",
    "arm2": "arm2.xml",
    "panda": "panda.xml",
    "panda_table": "panda_table.xml",
    "panda_table_smooth": "panda_table_smooth.xml",
}
PHYSICAL = (
    "payload_mass",
    "payload_com",
    "payload_radius",
    "link_mass",
    "damping",
    "armature",
    "frictionloss",
    "gravity",
)
SITE_OUTPUTS = {"site_pos": (0, 1, 2), "site_x": (0,), "site_y": (1,), "site_z": (2,)}
_MINVAL = 1e-15  # mujoco.mjMINVAL


def models_dir() -> Path:
    """The folder of the built-in MJCF models (``tasks/models``)."""
    return Path(__file__).resolve().parents[2] / "tasks" / "models"


def resolve_model(spec: str, task_dir: Path | None = None) -> Path:
    """An MJCF path from a built-in name (``"panda"``) or a path (relative to ``task_dir``)."""
    if spec in MODELS:
        return models_dir() / MODELS[spec]
    p = Path(spec)
    if not p.is_absolute() and task_dir is not None:
        p = Path(task_dir) / p
    if not p.is_file():
        raise ValueError(f"model {spec!r}: no such MJCF file ({p}) and not a built-in model {sorted(MODELS)}")
    return p


class ArmState(NamedTuple):
    """What carries between MJX steps (the rest of ``mjx.Data`` is recomputed every step)."""

    qpos: jnp.ndarray  # (nq,) joint positions, rad
    qvel: jnp.ndarray  # (nv,) joint velocities, rad/s
    act: jnp.ndarray  # (na,) actuator activations
    qacc_warmstart: jnp.ndarray  # (nv,) solver warm start
    sensordata: jnp.ndarray  # (nsensordata,) sensor values of the last step


def _rank_ok():
    # MJX relies on NumPy-style rank promotion; allow it inside its calls whatever the caller set.
    return jax.numpy_rank_promotion("allow")


def _import_mjx():
    """``mujoco.mjx``, imported once with its import-time prints kept off stdout: without the
    optional ``warp`` package it prints "Failed to import warp: ..." there, which would break
    ``jaxctrl ... --json | python -m json.tool``. Those two notices are dropped; any other
    output goes to stderr."""
    import contextlib
    import io
    import sys

    if "mujoco.mjx" in sys.modules:
        return sys.modules["mujoco.mjx"]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        from mujoco import mjx
    notices = ("Failed to import warp", "Failed to import mujoco_warp")
    rest = [ln for ln in buf.getvalue().splitlines() if not ln.startswith(notices)]
    if rest:
        print("\n".join(rest), file=sys.stderr)
    return mjx


class Arm:
    """An MJX arm: the static model, its output layout and the dynamics helpers.

    Args:
      mj_model: a compiled ``mujoco.MjModel`` (copied; not modified afterwards).
      name: a label (the model name or path).
      outputs: the output layout (see the module docstring).
      site: the end-effector site used by ``site_*`` outputs and task-space controllers.
      frictionloss: ``(nv,)`` dry friction to enable as params (``None``: keep the model's;
        friction-loss rows then exist only if the model has non-zero friction loss).
    """

    def __init__(self, mj_model, name="arm", outputs=("qpos", "qvel"), site="ee", frictionloss=None):
        import mujoco

        _import_mjx()

        m = copy.copy(mj_model)
        self.name = name
        self.nq, self.nv, self.nu, self.na = int(m.nq), int(m.nv), int(m.nu), int(m.na)
        if self.nq != self.nv:
            raise ValueError(f"{name}: mjx_arm needs hinge or slide joints only (nq = {m.nq}, nv = {m.nv})")
        self.timestep = float(m.opt.timestep)
        if frictionloss is not None:
            m.dof_frictionloss[:] = np.broadcast_to(np.asarray(frictionloss, float), (self.nv,))
        self.has_frictionloss = frictionloss is not None or bool(np.any(m.dof_frictionloss > 0))
        self.mj_model = m
        # Static structure.
        self.parent = np.asarray(m.body_parentid)
        self.links = tuple(int(i) for i in range(1, m.nbody) if m.body_dofnum[i] > 0)
        self.payload = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "payload")
        self.payload = None if self.payload < 0 else int(self.payload)
        self.site_name = site
        self.site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site) if site else -1
        self.site = None if self.site < 0 else int(self.site)
        self.site_body = None if self.site is None else int(m.site_bodyid[self.site])
        self.ctrlrange = np.where(m.actuator_ctrllimited[:, None].astype(bool), m.actuator_ctrlrange, [-np.inf, np.inf])
        self._dist_map = np.zeros((self.nu, self.nv))
        for i in range(self.nu):
            if m.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_JOINT:
                raise ValueError(f"{name}: actuator {i} does not act on a joint; mjx_arm needs joint actuators")
            self._dist_map[i, m.jnt_dofadr[m.actuator_trnid[i, 0]]] = 1.0
        self.joint_actuated = (
            self.nu == self.nv
            and np.array_equal(self._dist_map, np.eye(self.nv))
            and np.allclose(m.actuator_gear[:, 0], 1.0)
            and np.allclose(m.actuator_gear[:, 1:], 0.0)
        )
        self.sensor_slices = {}
        for i in range(m.nsensor):
            sname = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SENSOR, i)
            adr, dim = int(m.sensor_adr[i]), int(m.sensor_dim[i])
            if sname:
                self.sensor_slices[sname] = slice(adr, adr + dim)
        self.nsensordata = int(m.nsensordata)
        self.outputs, self.slices = self._layout(tuple(outputs))
        self.ny = sum(s.stop - s.start for s in self.slices.values())
        self.defaults = self._defaults()
        self._cache: dict[Any, Any] = {}

    # ---------------------------------------------------------------- layout and defaults
    def _layout(self, outputs):
        if not outputs:
            raise ValueError(f"{self.name}: outputs must name at least one signal")
        slices, k = {}, 0
        for name in outputs:
            if not isinstance(name, str):
                raise ValueError(f"{self.name}: outputs entries must be strings, got {name!r}")
            if name in slices:
                raise ValueError(f"{self.name}: output {name!r} listed twice")
            if name == "qpos":
                n = self.nq
            elif name == "qvel":
                n = self.nv
            elif name in SITE_OUTPUTS:
                if self.site is None:
                    raise ValueError(
                        f"{self.name}: output {name!r} needs a site; the model has no site {self.site_name!r}"
                    )
                n = len(SITE_OUTPUTS[name])
            elif name == "sensors":
                n = self.nsensordata
            elif name in self.sensor_slices:
                s = self.sensor_slices[name]
                n = s.stop - s.start
            else:
                allowed = ["qpos", "qvel", *SITE_OUTPUTS, "sensors", *self.sensor_slices]
                raise ValueError(f"{self.name}: unknown output {name!r}; expected one of {allowed}")
            slices[name] = slice(k, k + n)
            k += n
        return outputs, slices

    def _defaults(self):
        m = self.mj_model
        qpos0 = np.array(m.key_qpos[0]) if m.nkey else np.array(m.qpos0)
        d = {"x0": np.concatenate([qpos0, np.zeros(self.nv)])}
        if self.payload is not None:
            pm = float(m.body_mass[self.payload])
            inert = np.asarray(m.body_inertia[self.payload])
            if pm > 0:
                if not np.allclose(inert, inert[0], rtol=1e-9, atol=0):
                    raise ValueError(
                        f"{self.name}: body 'payload' must have an isotropic inertia (a solid sphere), got {inert}"
                    )
                radius = math.sqrt(inert[0] / (0.4 * pm))
            else:
                radius = 0.04
            d.update(
                payload_mass=np.array(pm),
                payload_com=np.array(m.body_ipos[self.payload]),
                payload_radius=np.array(radius),
            )
        d["link_mass"] = np.array(m.body_mass[list(self.links)])
        d["damping"] = np.array(m.dof_damping)
        d["armature"] = np.array(m.dof_armature)
        if self.has_frictionloss:
            d["frictionloss"] = np.array(m.dof_frictionloss)
        d["gravity"] = np.array(m.opt.gravity)
        return d

    def default_params(self, **overrides) -> dict:
        """Default plant params as arrays; ``overrides`` broadcast to each leaf's shape."""
        out = {}
        for k, v in self.defaults.items():
            if k in overrides and overrides[k] is not None:
                v = np.asarray(overrides[k], float)
                want = np.shape(self.defaults[k])
                try:
                    v = np.broadcast_to(v, want)
                except ValueError:
                    raise ValueError(
                        f"{self.name}: {k} must be a scalar or have shape {want}, got shape {v.shape}"
                    ) from None
            out[k] = jnp.asarray(v, jnp.result_type(float))
        unknown = set(overrides) - set(self.defaults)
        unknown = {k for k in unknown if overrides[k] is not None}
        if unknown:
            raise ValueError(
                f"{self.name}: unknown plant parameters {sorted(unknown)}; allowed: {sorted(self.defaults)}"
            )
        return out

    # ---------------------------------------------------------------- MJX models
    def base_model(self):
        """The ``mjx.Model`` of the compiled model (cached per float width)."""
        key = ("model", jax.config.jax_enable_x64)
        if key not in self._cache:
            from mujoco import mjx

            with _rank_ok(), jax.ensure_compile_time_eval():  # concrete even when first called in a trace
                mx = mjx.put_model(self.mj_model)
                if self.has_frictionloss:
                    mx = mx.tree_replace({"_impl.dof_hasfrictionloss": np.ones(self.nv, bool)})
            self._cache[key] = mx
        return self._cache[key]

    def data_template(self):
        key = ("data", jax.config.jax_enable_x64)
        if key not in self._cache:
            from mujoco import mjx

            with _rank_ok(), jax.ensure_compile_time_eval():
                self._cache[key] = mjx.make_data(self.base_model())
        return self._cache[key]

    def model(self, params: dict, derived: bool = True):
        """A traced ``mjx.Model`` with the physical params applied.

        Args:
          params: plant params (missing physical leaves keep the model's values).
          derived: also recompute what MuJoCo derives from them (``mj_setConst``); needed for
            constraint (contact, limit, friction) dynamics, not for M(q) and bias forces.
        """
        m = self.base_model()
        dt = m.body_mass.dtype
        p = {k: jnp.asarray(params[k], dt) for k in PHYSICAL if k in params}
        mass, inertia, ipos = m.body_mass, m.body_inertia, m.body_ipos
        if "link_mass" in p:
            links = np.array(self.links)
            mass0 = np.asarray(self.mj_model.body_mass[links])
            lm = jnp.broadcast_to(p["link_mass"], (len(links),))
            mass = mass.at[links].set(lm)
            inertia = inertia.at[links].set(inertia[links] * (lm / mass0)[:, None])
        if self.payload is not None and "payload_mass" in p:
            b = self.payload
            pm = p["payload_mass"]
            r = p.get("payload_radius", jnp.asarray(self.defaults["payload_radius"], dt))
            mass = mass.at[b].set(pm)
            inertia = inertia.at[b].set(jnp.broadcast_to(0.4 * pm * r * r, (3,)))
        if self.payload is not None and "payload_com" in p:
            ipos = ipos.at[self.payload].set(jnp.broadcast_to(p["payload_com"], (3,)))
        rep = {"body_mass": mass, "body_inertia": inertia, "body_ipos": ipos}
        for key, field in (("damping", "dof_damping"), ("armature", "dof_armature")):
            if key in p:
                rep[field] = jnp.broadcast_to(p[key], (self.nv,))
        if "frictionloss" in p and self.has_frictionloss:
            rep["dof_frictionloss"] = jnp.broadcast_to(p["frictionloss"], (self.nv,))
        m = m.replace(**rep)
        if "gravity" in p:
            m = m.tree_replace({"opt.gravity": jnp.broadcast_to(p["gravity"], (3,))})
        if derived:
            m = self._set_const(m)
        return m

    def _set_const(self, m):
        """MuJoCo's ``mj_setConst`` quantities that depend on masses, inertias and armature."""
        from mujoco import mjx

        mj = self.mj_model
        nbody = mj.nbody
        sub = m.body_mass
        for i in range(nbody - 1, 0, -1):
            sub = sub.at[self.parent[i]].add(sub[i])
        with _rank_ok():
            d = self.data_template().replace(qpos=m.qpos0)
            d = mjx.kinematics(m, d)
            d = mjx.com_pos(m, d)
            d = mjx.crb(m, d)
            d = mjx.transmission(m, d)
            M = mjx.full_m(m, d)
            minv = jnp.linalg.inv(M)
            rows = []
            for i in range(nbody):
                if i == 0 or mj.body_weldid[i] == 0:
                    rows.append(jnp.zeros(2, M.dtype))
                elif mj.body_simple[i] == 2:
                    rows.append(jnp.stack([1.0 / jnp.maximum(_MINVAL, m.body_mass[i]), jnp.zeros((), M.dtype)]))
                else:
                    jp_, jr_ = mjx.jac(m, d, d.xipos[i], i)
                    jac = jnp.concatenate([jp_.T, jr_.T])  # (6, nv)
                    a = jac @ minv @ jac.T
                    rows.append(jnp.stack([jnp.trace(a[:3, :3]) / 3, jnp.trace(a[3:, 3:]) / 3]))
            body_iw = jnp.stack(rows)
            dof_iw = jnp.zeros(self.nv, M.dtype)
            for j in range(mj.njnt):
                adr = int(mj.jnt_dofadr[j])
                t = int(mj.jnt_type[j])
                if mj.body_simple[mj.jnt_bodyid[j]] == 2:
                    dof_iw = dof_iw.at[adr].set(1.0 / jnp.maximum(_MINVAL, m.body_mass[mj.jnt_bodyid[j]]))
                elif t == 0:  # free
                    a = minv[adr : adr + 6, adr : adr + 6]
                    dof_iw = dof_iw.at[adr : adr + 3].set(jnp.trace(a[:3, :3]) / 3)
                    dof_iw = dof_iw.at[adr + 3 : adr + 6].set(jnp.trace(a[3:, 3:]) / 3)
                elif t == 1:  # ball
                    a = minv[adr : adr + 3, adr : adr + 3]
                    dof_iw = dof_iw.at[adr : adr + 3].set(jnp.trace(a) / 3)
                else:
                    dof_iw = dof_iw.at[adr].set(minv[adr, adr])
            moment = d._impl.actuator_moment  # (nu, nv)
            acc0 = jnp.linalg.norm(moment @ minv, axis=-1) if self.nu else m.actuator_acc0
            diag = jnp.diagonal(M)
        m = m.replace(
            body_subtreemass=sub,
            body_invweight0=body_iw,
            dof_invweight0=dof_iw,
            dof_M0=diag,
            actuator_acc0=acc0,
        )
        return m.tree_replace({"stat.meaninertia": jnp.mean(diag), "stat.meanmass": jnp.mean(m.body_mass[1:])})

    # ---------------------------------------------------------------- dynamics helpers
    def data(self, q, qd=None):
        """An ``mjx.Data`` at joint positions ``q`` (nq,) and velocities ``qd`` (nv,)."""
        d = self.data_template()
        qd = jnp.zeros_like(q) if qd is None else qd
        return d.replace(qpos=q, qvel=qd)

    def dynamics(self, m, q, qd):
        """``(M, h)``: mass matrix ``(nv, nv)`` (kg m^2, with armature) and the torques
        ``h = C(q, qd) qd + g(q) + damping qd`` ``(nv,)`` (N m) that ``M qdd + h = tau`` needs."""
        from mujoco import mjx

        with _rank_ok():
            d = self.data(q, qd)
            d = mjx.kinematics(m, d)
            d = mjx.com_pos(m, d)
            d = mjx.crb(m, d)
            M = mjx.full_m(m, d)
            d = mjx.com_vel(m, d)
            d = mjx.passive(m, d)
            d = mjx.rne(m, d)
        return M, d.qfrc_bias - d.qfrc_passive

    def gravity_torque(self, m, q):
        """``g(q)`` ``(nv,)``, N m: the joint torques that hold the arm still at ``q``."""
        from mujoco import mjx

        with _rank_ok():
            d = self.data(q)
            d = mjx.kinematics(m, d)
            d = mjx.com_pos(m, d)
            d = mjx.com_vel(m, d)
            d = mjx.rne(m, d)
        return d.qfrc_bias

    def site_frame(self, m, q, site=None):
        """Site pose and Jacobians at ``q``: ``pos (3,)`` m, ``rot (3, 3)`` (columns = site axes
        in world), ``jacp (3, nv)`` m/rad, ``jacr (3, nv)`` 1."""
        from mujoco import mjx

        site = self.site if site is None else site
        if site is None:
            raise ValueError(f"{self.name}: the model has no site {self.site_name!r}")
        with _rank_ok():
            d = self.data(q)
            d = mjx.kinematics(m, d)
            d = mjx.com_pos(m, d)
            pos = d.site_xpos[site]
            jp_, jr_ = mjx.jac(m, d, pos, int(self.mj_model.site_bodyid[site]))
        return pos, d.site_xmat[site].reshape(3, 3), jp_.T, jr_.T

    def split(self, y):
        """``(q, qd)`` from an output vector (the layout must contain qpos and qvel)."""
        return y[self.slices["qpos"]], y[self.slices["qvel"]]

    def substeps(self, dt: float) -> int:
        """MuJoCo steps per plant step of ``dt`` s; raises unless ``dt`` is a whole multiple."""
        ratio = dt / self.timestep
        n = int(round(ratio))
        if n < 1 or abs(ratio - n) > 1e-6 * max(1.0, ratio):
            raise ValueError(
                f"sim.dt = {dt} s must equal the model timestep {self.timestep} s ({self.name}) or be a "
                f"whole multiple of it (ratio {ratio:.6g})"
            )
        return n

    # ---------------------------------------------------------------- plant functions
    def _prepared(self, p):
        return p["_model"] if "_model" in p else self.model(p)

    def prepare(self, params, dt):
        self.substeps(dt)
        return {**params, "_model": self.model(params, derived=True)}

    def init(self, p) -> ArmState:
        x0 = p["x0"]
        dt = jnp.result_type(float)
        qpos, qvel = x0[: self.nq], x0[self.nq :]
        sens = jnp.zeros(self.nsensordata, dt)
        if self.nsensordata:
            from mujoco import mjx

            m = self._prepared(p)
            with _rank_ok():
                sens = mjx.forward(m, self.data(qpos, qvel)).sensordata
        return ArmState(qpos, qvel, jnp.zeros(self.na, dt), jnp.zeros(self.nv, dt), sens)

    def step(self, p, s: ArmState, u, dist, dt) -> ArmState:
        from mujoco import mjx

        n = self.substeps(dt)
        m = self._prepared(p)
        with _rank_ok():
            d = self.data_template().replace(
                qpos=s.qpos,
                qvel=s.qvel,
                act=s.act,
                qacc_warmstart=s.qacc_warmstart,
                ctrl=u,
                qfrc_applied=dist @ jnp.asarray(self._dist_map, dist.dtype),
            )
            if n == 1:
                d = mjx.step(m, d)
            else:
                d = jax.lax.fori_loop(0, n, lambda i, dd: mjx.step(m, dd), d)
        return ArmState(d.qpos, d.qvel, d.act, d.qacc_warmstart, d.sensordata)

    def observe(self, p, s: ArmState):
        parts = []
        site_pos = None
        for name in self.outputs:
            if name == "qpos":
                parts.append(s.qpos)
            elif name == "qvel":
                parts.append(s.qvel)
            elif name in SITE_OUTPUTS:
                if site_pos is None:
                    site_pos = self.site_position(self._prepared(p), s.qpos)
                parts.append(site_pos[np.array(SITE_OUTPUTS[name])])
            elif name == "sensors":
                parts.append(s.sensordata)
            else:
                parts.append(s.sensordata[self.sensor_slices[name]])
        return jnp.concatenate(parts)

    def site_position(self, m, q):
        """World position ``(3,)`` of the end-effector site at ``q`` (forward kinematics only)."""
        from mujoco import mjx

        with _rank_ok():
            d = mjx.kinematics(m, self.data(q))
        return d.site_xpos[self.site]

    def plant(self, **params) -> Plant:
        for key, (rule, what) in _PHYSICAL_RULES.items():
            if params.get(key) is not None:
                getattr(_R, rule)("mjx_arm", key, params[key], what)
        return Plant(
            init=self.init,
            step=self.step,
            observe=self.observe,
            params=self.default_params(**params),
            nu=self.nu,
            ny=self.ny,
            kind="mjx_arm",
            prepare=self.prepare,
            costly_observe=True,
        )


_PHYSICAL_RULES = {
    "payload_mass": ("nonnegative", "a mass, kg"),
    "payload_com": ("finite", "m"),
    "payload_radius": ("positive", "a length, m"),
    "link_mass": ("positive", "a mass, kg"),
    "damping": ("nonnegative", "a joint damping, N m s/rad"),
    "armature": ("nonnegative", "a rotor inertia, kg m^2"),
    "frictionloss": ("nonnegative", "a dry friction, N m"),
    "gravity": ("finite", "m/s^2"),
}


class MJCFError(ValueError):
    """MuJoCo could not compile an MJCF file; the message names the file and MuJoCo's reason."""


def load(model: str = "arm2", task_dir: Path | None = None):
    """Compile a built-in model name or an MJCF path with C MuJoCo (:class:`MJCFError` if it fails)."""
    import mujoco

    path = resolve_model(model, task_dir)
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:  # MuJoCo's compiler or XML parser: "XML Error: ..." / "Error: ..."
        reason = " ".join(str(exc).split())
        raise MJCFError(f"MuJoCo could not compile {path}: {reason}") from exc


def mjx_arm(
    model: Any = "arm2",
    *,
    outputs=("qpos", "qvel"),
    site: str = "ee",
    task_dir: Path | None = None,
    **params,
) -> Plant:
    """An MJX arm plant (see the module docstring for params, state and outputs).

    Args:
      model: a built-in name (``"arm1"``, ``"arm2"``, ``"panda"``, ``"panda_table"``), an MJCF
        path (relative to ``task_dir``) or a compiled ``mujoco.MjModel``.
      outputs: the output layout.
      site: end-effector site name.
      **params: physical parameter overrides (``payload_mass=1.0``, ``damping=0.5``, ...);
        scalars broadcast to every joint. ``frictionloss`` given here adds friction rows.

    Example::

        plant = jc.plants.mjx.mjx_arm("panda", payload_mass=1.0)
        arm = jc.plants.mjx.arm_of(plant)
    """
    import mujoco

    if isinstance(model, mujoco.MjModel):
        mj, name = model, "model"
    else:
        mj, name = load(str(model), task_dir), str(model)
    arm = Arm(mj, name=name, outputs=tuple(outputs), site=site, frictionloss=params.get("frictionloss"))
    return arm.plant(**params)


def arm_of(plant: Plant) -> Arm:
    """The :class:`Arm` behind an ``mjx_arm`` plant (raises for other plants)."""
    arm = getattr(plant.step, "__self__", None)
    if not isinstance(arm, Arm):
        raise ValueError(f"expected an mjx_arm plant, got a {plant.kind!r} plant")
    return arm


TASK_FIELDS = ("kind", "model", "outputs", "site", *PHYSICAL)


def from_task(*, sim, dt, task_dir, where, **table) -> Plant:
    """The ``mjx_arm`` task-file kind: ``[plant] kind = "mjx_arm"`` (fields: :data:`TASK_FIELDS`).

    Registered lazily (``"jaxctrl.plants.mjx:from_task"``); the registry has checked the field
    names and the physical values against :attr:`from_task.schema` before the call.
    """

    def err(key, msg):
        raise ConfigError(f"{where}: plant.{key}: {msg}")

    if "integrator" in sim:
        raise ConfigError(
            f"{where}: sim.integrator: mjx_arm plants use the model's integrator "
            "(<option integrator> in the MJCF); remove sim.integrator"
        )
    model = table.get("model", "arm2")
    if not isinstance(model, str):
        err("model", f"expected a built-in model name {sorted(MODELS)} or an MJCF path, got {model!r}")
    outputs = table.get("outputs", ["qpos", "qvel"])
    if not isinstance(outputs, list) or not all(isinstance(o, str) for o in outputs):
        err("outputs", f"expected a list of names, got {outputs!r}")
    site = table.get("site", "ee")
    if not isinstance(site, str):
        err("site", f"expected a site name, got {site!r}")
    try:
        mj = load(model, task_dir)
    except ValueError as exc:  # no such file, or MuJoCo's compiler error (MJCFError) naming the file
        err("model", str(exc))
    except Exception as exc:  # anything else from MuJoCo, or MuJoCo missing
        err("model", f"MuJoCo could not compile {model!r}: {type(exc).__name__}: {exc}")
    phys = {k: table[k] for k in PHYSICAL if k in table}

    def build():
        arm = Arm(mj, name=model, outputs=tuple(outputs), site=site, frictionloss=phys.get("frictionloss"))
        arm.substeps(dt)
        return arm.plant(**phys)

    return _R.call(build, where, "plant", catch=(ValueError,))


_MODEL = "the model's value"
_F = _R.Field
from_task.schema = {
    "model": _F(object, f"a built-in model {sorted(MODELS)} or an MJCF path (relative to the task file)"),
    "outputs": _F(
        object,
        "output layout y, in order: qpos (nq, rad), qvel (nv, rad/s), site_pos (3, m), site_x / site_y / site_z, "
        "sensors, or a sensor's name; the metrics compare the first outputs with the reference",
    ),
    "site": _F(object, "end-effector site name"),
    "payload_mass": _F(float, "mass of body 'payload' (models that have one)", "kg", _MODEL, ">= 0"),
    "payload_com": _F(float, "centre of mass of the payload in the payload body frame (3,)", "m", _MODEL),
    "payload_radius": _F(float, "the payload is a solid sphere of this radius (inertia 2/5 m r^2)", "m", _MODEL, "> 0"),
    "link_mass": _F(float, "masses of the moving bodies (nlink,); inertias scale with them", "kg", _MODEL, "> 0"),
    "damping": _F(float, "joint viscous damping (nv,); a scalar applies to every joint", "N m s/rad", _MODEL, ">= 0"),
    "armature": _F(float, "reflected rotor inertia (nv,)", "kg m^2", _MODEL, ">= 0"),
    "frictionloss": _F(float, "joint dry friction (nv,), a MuJoCo constraint row", "N m", _MODEL, ">= 0"),
    "gravity": _F(float, "gravity vector (3,)", "m/s^2", _MODEL),
}
from_task.forwards = (mjx_arm,)  # its defaults, for the reference
