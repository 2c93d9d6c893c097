"""A unicycle beside a box in the plane, seen through range sensors (the coastal navigator's world).

============================  ================================  =================================
kind                          state ``x0``                      output ``y`` (:data:`OUTPUTS`)
============================  ================================  =================================
unicycle_box                  ``[px, py, theta]``               clearance, wall estimate, three
                                                                ranges, the pose (9 values)
============================  ================================  =================================

The box is axis-aligned, ``box = [xmin, ymin, xmax, ymax]`` (m). Three range rays leave the
robot's centre at body angles 0 (``range_front``), -45 deg (``range_diag``, ahead on the
right) and -90 deg (``range_side``, on the right): a robot that keeps the box on its right
orbits it clockwise. A ray that meets no face within ``max_range`` reads ``max_range``.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from jaxctrl import registry as _R
from jaxctrl._types import Plant
from jaxctrl.plants.analytic import ode_plant

# The outputs of unicycle_box, in order (a sequence controller names them in its conditions).
OUTPUTS = (
    "clearance",  # m, distance from the robot's centre to the box (negative inside it): exact geometry
    "wall_distance",  # m, distance to the wall on the right, from the side and diagonal rays
    "wall_heading",  # rad, heading relative to that wall (> 0: turned away from it)
    "range_front",  # m, ray at body angle 0
    "range_diag",  # m, ray at body angle -45 deg
    "range_side",  # m, ray at body angle -90 deg
    "px",  # m, position
    "py",  # m
    "theta",  # rad, heading from the x axis, counter-clockwise
)
RAY_ANGLES = (0.0, -math.pi / 4, -math.pi / 2)  # body angles of range_front, range_diag, range_side
_TINY = 1e-12


def _f(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


def ray_box(ox, oy, dx, dy, box, max_range):
    """Range along the ray ``o + s d`` (``|d| = 1``) to an axis-aligned box, by the slab method.

    Args:
      ox, oy: origin, m (arrays of one shape).
      dx, dy: unit direction.
      box: (4,) ``[xmin, ymin, xmax, ymax]``, m.
      max_range: the reading when the ray meets no face within it, m.

    Returns:
      The range, ``min(s_hit, max_range)``; 0 where the origin is inside the box. Piecewise
      smooth in the origin, the direction and the box (the gradient of a reading that sees
      nothing is 0).
    """
    lo, hi = (box[0], box[1]), (box[2], box[3])
    near, far = [], []
    for o, d, a, b in ((ox, dx, lo[0], hi[0]), (oy, dy, lo[1], hi[1])):
        inv = 1.0 / jnp.where(jnp.abs(d) > _TINY, d, _TINY)
        t1, t2 = (a - o) * inv, (b - o) * inv
        near.append(jnp.minimum(t1, t2))
        far.append(jnp.maximum(t1, t2))
    t_near, t_far = jnp.maximum(near[0], near[1]), jnp.minimum(far[0], far[1])
    inside = (t_near < 0) & (t_far > 0)
    hit = (t_near >= 0) & (t_near <= t_far)
    s = jnp.where(hit, jnp.minimum(t_near, max_range), max_range)
    return jnp.where(inside, 0.0, s)


def box_distance(px, py, box):
    """Signed distance from ``(px, py)`` to the box boundary, m (negative inside); exact."""
    cx, cy = 0.5 * (box[0] + box[2]), 0.5 * (box[1] + box[3])
    qx = jnp.abs(px - cx) - 0.5 * (box[2] - box[0])
    qy = jnp.abs(py - cy) - 0.5 * (box[3] - box[1])
    ox, oy = jnp.maximum(qx, 0.0), jnp.maximum(qy, 0.0)
    n2 = ox * ox + oy * oy
    outside = jnp.sqrt(jnp.where(n2 > 0, n2, 1.0))  # safe: a finite gradient on the faces' lines
    return jnp.where(n2 > 0, outside, 0.0) + jnp.minimum(jnp.maximum(qx, qy), 0.0)


def wall_estimate(r_diag, r_side):
    """Distance and relative heading of a straight wall on the right, from two rays.

    The side ray (-90 deg) and the diagonal ray (-45 deg) hit the wall at two points; the wall
    is the line through them. Returns ``(distance, heading)``, m and rad; ``heading > 0`` when
    the robot points away from the wall. Exact for a straight wall that both rays hit.
    """
    c = math.sqrt(0.5)
    wx = r_diag * c  # the diagonal hit minus the side hit, in the body frame
    wy = r_side - r_diag * c
    norm = jnp.sqrt(wx * wx + wy * wy + _TINY)
    return r_side * wx / norm, jnp.arctan2(-wy, wx)


def unicycle_box(v0=1.0, box=(-2.0, -1.25, 2.0, 1.25), max_range=3.0, x0=(0.0, 1.75, 0.0), integrator="rk4") -> Plant:
    """A constant-speed unicycle in the plane with a box and three range rays.

    ::

        px' = v0 cos(theta)        py' = v0 sin(theta)        theta' = u + d

    Input: turn rate ``u`` (rad/s). Output (9,), :data:`OUTPUTS`: the exact ``clearance`` to the
    box (what the navigator should hold, and the collision monitor: ``< 0`` inside the box), the
    two-ray estimate of the wall on the right (``wall_distance``, ``wall_heading``: what a wall
    follower reads, as on the ``unicycle`` plant), the three ranges and the pose.

    Args:
      v0: forward speed, m/s.
      box: ``[xmin, ymin, xmax, ymax]``, m (a params leaf: the box may be swept).
      max_range: the rays' reach, m (> 0).
      x0: initial ``[px, py, theta]`` (m, m, rad).
      integrator: ``"rk4"`` (default) or ``"euler"``.
    """
    _R.finite("unicycle_box", "v0", v0, "speed, m/s")
    _R.finite("unicycle_box", "box", box, "[xmin, ymin, xmax, ymax], m")
    if np.shape(box) != (4,):
        raise _R.bad_field("unicycle_box", "box", f"expected [xmin, ymin, xmax, ymax] (4 numbers), got {box!r}")
    _R.ordered("unicycle_box", "box", box[0], box[2], ("xmin", "xmax"))
    _R.ordered("unicycle_box", "box", box[1], box[3], ("ymin", "ymax"))
    _R.positive("unicycle_box", "max_range", max_range, "the rays' reach, m")
    _R.finite("unicycle_box", "x0", x0, "initial [px, py, theta]")

    def f(p, x, u, d):
        th = x[2]
        return p["v0"] * jnp.cos(th), p["v0"] * jnp.sin(th), u[0:1] + d[0:1]

    def observe(p, x):
        px, py, th = x
        box_, reach = p["box"], p["max_range"]
        ang = th + jnp.asarray(RAY_ANGLES, th.dtype)  # (3,): the three rays in one cast
        ranges = ray_box(px, py, jnp.cos(ang), jnp.sin(ang), box_, reach)
        dist, head = wall_estimate(ranges[1:2], ranges[2:3])
        return jnp.concatenate([box_distance(px, py, box_), dist, head, ranges, px, py, th])

    params = {"v0": _f(v0), "box": _f(box), "max_range": _f(max_range), "x0": _f(x0) * jnp.ones(3)}
    plant = ode_plant(
        f, observe, params, nu=1, ny=len(OUTPUTS), kind="unicycle_box", integrator=integrator, components=True
    )
    plant.observe.outputs = OUTPUTS  # output names, read by jaxctrl.controllers.hybrid
    return plant


_R.register_plant(
    "unicycle_box",
    unicycle_box,
    {
        "v0": "constant forward speed, m/s: px' = v0 cos(theta), py' = v0 sin(theta), theta' = u + d",
        "box": "the box [xmin, ymin, xmax, ymax], m",
        "max_range": "reach of the range rays, m (a ray that meets nothing reads max_range)",
    },
)
