"""A user's own blocks, named by test task files as ``kind = "userblocks:FACTORY"``.

Importable as ``userblocks`` because pytest puts ``tests/`` (the folder of the rootdir
``conftest.py``, no ``__init__.py``) on ``sys.path``.
"""

import jax.numpy as jnp

import jaxctrl as jc

CALLS = []  # the context each factory saw, newest last


def tank(area=1.0, outflow=0.5, *, dt, integrator="rk4"):
    """A tank ``area h' = u + d - outflow h``: the first-order plant ``a = -outflow / area``, ``b = 1 / area``."""
    CALLS.append({"factory": "tank", "dt": dt, "integrator": integrator})
    plant = jc.plants.first_order(a=-outflow / area, b=1.0 / area, integrator=integrator)
    return plant._replace(kind="tank")


def proportional(gain=1.0, *, plant, control_period):
    """``u = gain (r - y)`` on the first output; records the plant and period it was built for."""
    CALLS.append({"factory": "proportional", "plant": plant.kind, "control_period": control_period})

    def init(p, y0):
        return ()

    def update(p, s, ref, y, h):
        return p["gain"] * (ref.value[:1] - y[:1]), s

    return jc.Controller(init, update, {"gain": jnp.asarray(gain, jnp.result_type(float))}, "proportional")


def gearbox(ratio=2.0):
    """An actuator element multiplying the command by ``ratio`` (params ``{"ratio": ...}``)."""

    def apply(p, s, x, dt):
        return p["ratio"] * x, s

    return jc.Element(lambda p, x0: (), apply, {"ratio": jnp.asarray(ratio, jnp.result_type(float))}, "gearbox")


def typed(mode="a", *, where):
    """A plant with a declared schema (``typed.schema``) that raises a ConfigError of its own."""
    if mode == "bad":
        raise jc.ConfigError(f"{where}: plant.mode: 'bad' is not allowed here")
    return jc.plants.first_order()


typed.schema = {"mode": (("a", "b", "bad"), "a choice"), "level": "a number"}

NOT_CALLABLE = 3.0
