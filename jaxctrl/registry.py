"""Kinds: the registry behind a task file's ``kind = ...``.

Every plant, controller, actuator / sensor element, reference and disturbance kind a task file
may name is an entry here, the built-in ones included: each package registers its own when it
is imported (the MJX arm and the model-based controllers as lazy ``"module:function"`` entries,
imported on first use, so that ``import jaxctrl`` never imports MuJoCo). A task may also name a
factory nobody registered, as ``kind = "package.module:factory"``.

    def tank(area=1.0, outflow=0.5, *, integrator="rk4"):    # fields area, outflow
        ...
        return jc.plants.ode_plant(...)

    jc.register_plant("tank", tank)                           # [plant] kind = "tank"

Element kinds are named in ``[[actuator.elements]]`` / ``[[sensor.elements]]`` tables, after the
fixed chain of ``[actuator]`` / ``[sensor]`` fields (``docs/nonidealities.md``).

**The call.** ``factory(**fields, **context)``: the table's fields (every key but ``kind``) as
keyword arguments, after validation by the schema, and each name of :data:`CONTEXT` that the
factory's signature names as a parameter (by name: a ``**kwargs`` receives no context). A
context name is never a field. The factory returns a :class:`~jaxctrl.Plant`, a
:class:`~jaxctrl.Controller`, an :class:`~jaxctrl.Element` or a :class:`~jaxctrl.Signal`; a
``ValueError`` or ``TypeError`` it raises becomes a :class:`ConfigError` naming the task file
and the section, and a :class:`ConfigError` it raises itself passes unchanged (start its
message with the context's ``where`` to name the file).

**The schema**: a mapping ``field -> spec`` with ``spec`` one of

* a description string: the value is a number or a list of numbers (a gain, per channel);
* a type: ``float`` (a number or a list of numbers), ``int``, ``bool``, ``str`` or ``object``
  (any TOML value, checked by the factory);
* a tuple of strings: the allowed choices;
* a pair ``(type or choices, "description")``;
* a :class:`Field`, which adds the unit, a derived default and the allowed values that the
  reference (``docs/schema.md``, ``jaxctrl schema``) shows.

Defaults are read from the factory's signature; a factory that passes its fields on to other
functions (``**kwargs``) names them in a ``forwards`` attribute (a tuple of callables), whose
signatures then give the defaults.

With ``schema=None`` the factory's own ``schema`` attribute (a mapping) is used if it has one,
else its signature: every parameter but ``kind`` and the context names is a field, typed by its
annotation (``float``, ``int``, ``bool``, ``str``) or its default (a bool, a string, numbers;
anything else, or no default, is ``object``), and a ``**kwargs`` lets unknown fields through.
Unknown fields are refused otherwise, with the allowed ones listed.
"""

from __future__ import annotations

import importlib
import inspect
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np


class ConfigError(ValueError):
    """A task file, an override or a kind's fields are invalid; the message names the file and key.

    The task layer's ``TaskError`` is this class, so that plants and controllers raise it
    without importing the task layer. A factory called from the Python API raises it too
    (:func:`bad_field`: ``"mass_spring_damper: m: expected > 0 (a mass), got -1.0"``); then
    ``field`` and ``detail`` hold the parameter and the text, so that a task file reports the
    same words under its own file and dotted key (``"task.toml: plant.m: expected > 0 ..."``).
    """

    field: str | None = None  # the factory's parameter the message is about, if one
    detail: str | None = None  # the message without its "owner: field: " prefix


def bad_field(owner: str, field: str, detail: str) -> ConfigError:
    """The :class:`ConfigError` ``"owner: field: detail"`` of a factory's parameter (raise it)."""
    exc = ConfigError(f"{owner}: {field}: {detail}")
    exc.field, exc.detail = field, detail
    return exc


def did_you_mean(name, options, *more) -> str:
    """`` (did you mean 'a' or 'b'?)`` for the options closest to ``name`` (``""`` if none).

    ``more`` are further option lists, tried in turn when ``options`` has nothing close.
    """
    import difflib

    if not isinstance(name, str):
        return ""
    for opts in (options, *more):
        near = difflib.get_close_matches(name, [str(o) for o in opts], n=3)
        if near:
            return f" (did you mean {' or '.join(map(repr, near))}?)"
    return ""


def _shown(v):
    try:
        a = np.asarray(v, float)
    except (TypeError, ValueError):
        return repr(v)
    return repr(a.item()) if a.ndim == 0 else repr(a.tolist())


def check_number(owner: str, field: str, v, *, low=None, strict=False, inf_ok=False, what: str = "") -> None:
    """Raise :func:`bad_field` unless ``v`` (a number or an array of numbers) is valid.

    NaN is never valid; infinities only with ``inf_ok``; ``low``: the bound, ``v > low``
    (``strict``) or ``v >= low``. ``what`` names the quantity in the message (``"a mass, kg"``).
    Traced values (inside ``jit`` / ``vmap`` / ``grad``) are not checked.
    """
    import jax

    if any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(v)):
        return
    note = f" ({what})" if what else ""
    try:
        a = np.asarray(v, float)
    except (TypeError, ValueError):
        raise bad_field(owner, field, f"expected a number{note}, got {v!r}") from None
    if np.any(np.isnan(a)) or (not inf_ok and np.any(np.isinf(a))):
        raise bad_field(owner, field, f"expected a finite number{note}, got {_shown(v)}")
    if low is not None and np.any(a <= low if strict else a < low):
        raise bad_field(owner, field, f"expected {'>' if strict else '>='} {low:g}{note}, got {_shown(v)}")


def positive(owner: str, field: str, v, what: str = "", *, inf_ok=False) -> None:
    """:func:`check_number` with ``v > 0`` (a mass, an inertia, a time constant, a length)."""
    check_number(owner, field, v, low=0.0, strict=True, inf_ok=inf_ok, what=what)


def nonnegative(owner: str, field: str, v, what: str = "", *, inf_ok=False) -> None:
    """:func:`check_number` with ``v >= 0`` (a damping, a delay, a hysteresis, a noise std)."""
    check_number(owner, field, v, low=0.0, inf_ok=inf_ok, what=what)


def finite(owner: str, field: str, v, what: str = "", *, inf_ok=False) -> None:
    """:func:`check_number` with no bound: a number, not NaN (nor infinite unless ``inf_ok``)."""
    check_number(owner, field, v, inf_ok=inf_ok, what=what)


def ordered(owner: str, field: str, lo, hi, names=("lo", "hi")) -> None:
    """Raise :func:`bad_field` unless ``lo < hi`` everywhere (a saturation range, output limits)."""
    import jax

    if any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((lo, hi))):
        return
    a, b = np.asarray(lo, float), np.asarray(hi, float)
    if np.any(~(a < b)):
        raise bad_field(owner, field, f"expected {names[0]} < {names[1]}, got {_shown(lo)} and {_shown(hi)}")


SECTIONS = ("plant", "controller", "element", "reference", "disturbance")

CONTEXT = {
    "dt": "physics step, s (for a sensor element: the controller period, at which it runs)",
    "control_period": "controller period, s (sim.control_period, default dt)",
    "sim": "the [sim] table, a dict",
    "integrator": "sim.integrator (given only when the task sets it)",
    "gradient": "sim.gradient, the surrogate of hard non-smooth elements ('exact' by default)",
    "gradient_width": "sim.gradient_width (default 0.1)",
    "task_dir": "the folder of the task file (a pathlib.Path), for relative file names",
    "where": "the task file's name, to begin error messages with",
    "plant": "the plant built from [plant] (controllers and elements)",
    "saturation": "actuator.saturation [lo, hi] or None (controllers)",
    "dead_time": "plant + actuator + sensor delay, s (controllers)",
    "bumpless": "[schedule] bumpless; false without a schedule (controllers)",
}
TYPES = (float, int, bool, str, object)


class Field(NamedTuple):
    """One field of a kind, as validation and the reference (``docs/schema.md``) read it.

    ``type``: one of :data:`TYPES` or a tuple of choices. ``doc``: what it means. ``unit``: its
    unit (SI; ``""`` for a dimensionless number or one in the units of the plant's signals, which
    ``doc`` then names). ``default``: the default as the reference shows it, for a default the
    factory's signature does not tell (a derived one, "the given delay"); ``""`` reads it from the
    signature. ``allowed``: the values allowed beyond the type (``"> 0"``); choices come from
    ``type``.
    """

    type: Any = float
    doc: str = ""
    unit: str = ""
    default: str = ""
    allowed: str = ""


def _field(kind, name, spec) -> Field:
    if isinstance(spec, Field):
        typ, doc = spec.type, spec.doc
    elif isinstance(spec, str):
        typ, doc = float, spec
    elif isinstance(spec, tuple) and len(spec) == 2 and not isinstance(spec[0], str) and isinstance(spec[1], str):
        typ, doc = spec
    else:
        typ, doc = spec, ""
    choices = isinstance(typ, tuple) and typ and all(isinstance(c, str) for c in typ)
    if not choices and typ not in TYPES:
        raise ValueError(
            f"kind {kind!r}: field {name!r}: expected a description, one of float, int, bool, str, object, "
            f"a tuple of choices or a (type, description) pair, got {spec!r}"
        )
    if name in CONTEXT or name == "kind":
        raise ValueError(f"kind {kind!r}: {name!r} is not a field name (it is the kind or a context name)")
    return spec if isinstance(spec, Field) else Field(typ, doc)


_ANNOTATION_TYPES = {"float": float, "int": int, "bool": bool, "str": str}


def _number(v):
    return isinstance(v, int | float) and not isinstance(v, bool)


def _numeric(v):
    """A number or a list of numbers (or of lists of numbers): what a params leaf may be."""
    if _number(v):
        return True
    seq = list | tuple
    return isinstance(v, seq) and all(_number(x) or (isinstance(x, seq) and all(map(_number, x))) for x in v)


def _inferred(p: inspect.Parameter) -> Field:
    ann = p.annotation
    name = ann if isinstance(ann, str) else getattr(ann, "__name__", None)
    if name in _ANNOTATION_TYPES:
        return Field(_ANNOTATION_TYPES[name])
    d = p.default
    if isinstance(d, bool):
        return Field(bool)
    if isinstance(d, str):
        return Field(str)
    if d is not p.empty and _numeric(d):
        return Field(float)
    return Field(object)


def _signature(factory):
    try:
        return inspect.signature(factory)
    except (TypeError, ValueError):  # a builtin or C callable without a signature
        return None


def signature_defaults(factory) -> dict[str, Any]:
    """``{parameter: default}`` of ``factory`` and of the callables in its ``forwards`` attribute
    (the first that names a parameter wins; ``inspect.Parameter.empty`` where none has a default).

    What the reference (``docs/schema.md``) shows as a field's default when its :class:`Field`
    does not state one.
    """
    out: dict[str, Any] = {}
    for f in (factory, *getattr(factory, "forwards", ())):
        sig = _signature(f)
        if sig is None:
            continue
        for n, p in sig.parameters.items():
            if p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
                continue
            if n not in out or (out[n] is p.empty and p.default is not p.empty):
                out[n] = p.default
    return out


def context_names(factory) -> tuple[str, ...]:
    """The :data:`CONTEXT` names ``factory`` declares (by name, not through ``**kwargs``)."""
    sig = _signature(factory)
    if sig is None:
        return ()
    ok = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return tuple(n for n, p in sig.parameters.items() if n in CONTEXT and p.kind in ok)


def _msg(where, key, text):
    key = key if str(key).isprintable() else repr(key)  # a key with a newline keeps the message one line
    return f"{where}: {key}: {text}" if where else f"{key}: {text}"


def check_value(where: str, key: str, typ, v) -> None:
    """Raise :class:`ConfigError` unless ``v`` is of the field type ``typ`` (``key``: the dotted name)."""
    if isinstance(typ, tuple):
        if v not in typ:
            raise ConfigError(_msg(where, key, f"expected one of {typ}, got {v!r}"))
    elif typ is bool:
        if not isinstance(v, bool):
            raise ConfigError(_msg(where, key, f"expected true or false, got {v!r}"))
    elif typ is int:
        if not isinstance(v, int) or isinstance(v, bool) or abs(v) >= 2**31:
            raise ConfigError(_msg(where, key, f"expected an integer (int32), got {v!r}"))
    elif typ is str:
        if not isinstance(v, str):
            raise ConfigError(_msg(where, key, f"expected a string, got {v!r}"))
    elif typ is float:
        if not _numeric(v):
            raise ConfigError(_msg(where, key, f"expected a number or a list of numbers, got {v!r}"))


def _import(module: str, search):
    """``importlib.import_module``, retried with each folder of ``search`` on ``sys.path``."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        top = module.split(".")[0]
        if exc.name != top:  # the module exists but something it imports does not
            raise
        for folder in search:
            d = str(Path(folder).resolve())
            if d in sys.path or not ((Path(d) / f"{top}.py").is_file() or (Path(d) / top).is_dir()):
                continue
            sys.path.insert(0, d)
            try:
                return importlib.import_module(module)
            finally:
                sys.path.remove(d)
        raise


def load(spec: str, *, where: str = "", key: str = "kind", search=()) -> Callable:
    """The callable named by ``"package.module:attr"`` (``attr`` may be dotted), imported now.

    The module is looked up on ``sys.path``, then in the folders of ``search`` (a task file's
    folder and the working directory). Errors are :class:`ConfigError` naming ``where`` and ``key``.
    """
    module, sep, attr = spec.partition(":")
    if not sep or not module or not attr or ":" in attr:
        raise ConfigError(_msg(where, key, f"expected 'package.module:factory', got {spec!r}"))
    try:
        obj = _import(module, search)
    except Exception as exc:  # ModuleNotFoundError, or whatever the module raised on import
        raise ConfigError(
            _msg(where, key, f"cannot import module {module!r} (kind = {spec!r}): {type(exc).__name__}: {exc}")
        ) from exc
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ConfigError(
                _msg(where, key, f"module {module!r} has no attribute {attr!r} (kind = {spec!r})")
            ) from None
    if not callable(obj):
        raise ConfigError(_msg(where, key, f"{spec!r} is not callable (a factory was expected)"))
    return obj


@dataclass(frozen=True)
class Kind:
    """A registered kind: its section, name, factory (a callable or ``"module:function"``) and schema."""

    section: str
    name: str
    factory: Callable | str
    schema: Mapping[str, Any] | None = None

    @property
    def builtin(self) -> bool:
        """Whether the factory is jaxctrl's own."""
        f = self.factory
        module = f.partition(":")[0] if isinstance(f, str) else getattr(f, "__module__", None) or ""
        return module == "jaxctrl" or module.startswith("jaxctrl.")

    def load(self, *, where: str = "", key: str = "kind", search=()) -> Callable:
        """The factory (imported now for a ``"module:function"`` entry)."""
        if isinstance(self.factory, str):
            return load(self.factory, where=where, key=key, search=search)
        return self.factory

    def fields(self, factory: Callable | None = None) -> tuple[dict[str, Field], bool]:
        """``({field: Field}, open)``; ``open``: unknown fields pass to a ``**kwargs`` factory."""
        factory = self.load() if factory is None else factory
        schema = self.schema if self.schema is not None else getattr(factory, "schema", None)
        if isinstance(schema, Mapping):
            return {n: _field(self.name, n, s) for n, s in schema.items()}, False
        sig = _signature(factory)
        if sig is None:
            return {}, True
        out, open_ = {}, False
        for n, p in sig.parameters.items():
            if p.kind is p.VAR_KEYWORD:
                open_ = True
            elif p.kind not in (p.VAR_POSITIONAL, p.POSITIONAL_ONLY) and n not in CONTEXT and n != "kind":
                out[n] = _inferred(p)
        return out, open_

    def build(self, table: Mapping, context: Mapping, *, where: str = "", label: str | None = None):
        """Validate ``table`` (a task-file table; ``kind`` is skipped) and call the factory.

        Args:
          table: the fields, as parsed from TOML.
          context: the :data:`CONTEXT` values the task provides; each is passed if the
            factory names it.
          where: the task file's name, to begin error messages with.
          label: the dotted name of the table in messages (default the section).
        """
        label = label or self.section
        search = [d for d in (context.get("task_dir"), Path.cwd()) if d is not None]
        factory = self.load(where=where, key=f"{label}.kind", search=search)
        try:
            fields, open_ = self.fields(factory)
        except ValueError as exc:  # a malformed schema attribute of a "module:factory"
            raise ConfigError(_msg(where, f"{label}.kind", str(exc))) from exc
        kwargs = {}
        for key, v in table.items():
            if key == "kind":
                continue
            if key in fields:
                check_value(where, f"{label}.{key}", fields[key].type, v)
            elif not open_ or key in CONTEXT:
                allowed = ", ".join(fields)
                hint = did_you_mean(key, fields)
                msg = f"{self.section} kind {self.name!r} has no field {key!r}{hint}; allowed: {allowed}"
                raise ConfigError(_msg(where, f"{label}.{key}", msg))
            kwargs[key] = v
        for name in context_names(factory):
            if name in context:
                kwargs[name] = context[name]
        return call(factory, where, label, kwargs=kwargs)


def call(factory: Callable, where: str, label: str, args=(), kwargs=None, catch=(ValueError, TypeError)):
    """``factory(*args, **kwargs)`` with its errors in the task's words.

    A :class:`ConfigError` of one of the factory's parameters is relabelled ``where: label.field``
    (the same words under the task's file and dotted key); another ``ConfigError`` passes
    unchanged; an exception of ``catch`` becomes ``ConfigError("where: [label]: ...")``.
    """
    try:
        return factory(*args, **(kwargs or {}))
    except ConfigError as exc:
        if exc.field is None:
            raise
        raise relabel(exc, where, label) from None
    except catch as exc:
        raise ConfigError(f"{where}: [{label}]: {exc}" if where else f"[{label}]: {exc}") from exc


def relabel(exc: ConfigError, where: str, label: str) -> ConfigError:
    """``exc`` of a factory's parameter (:func:`bad_field`) as ``"where: label.field: detail"``."""
    if exc.field is None:
        return exc
    out = ConfigError(_msg(where, f"{label}.{exc.field}", exc.detail))
    out.field, out.detail = exc.field, exc.detail
    return out


_KINDS: dict[str, dict[str, Kind]] = {s: {} for s in SECTIONS}


def _same(a, b) -> bool:
    """The same factory, or one redefined under the same name (a module or notebook run again)."""
    if a is b or a == b:
        return True
    name = lambda f: (getattr(f, "__module__", None), getattr(f, "__qualname__", None))  # noqa: E731
    return not isinstance(a, str) and not isinstance(b, str) and name(a) == name(b) and name(a)[1] is not None


def register(section: str, kind: str, factory: Callable | str, schema: Mapping | None = None, *, replace=False):
    """Register ``factory`` as ``kind`` of ``section`` (one of :data:`SECTIONS`); returns ``factory``.

    Args:
      kind: the name a task file gives as ``kind`` (no ``:``, which marks ``"module:factory"``).
      factory: a callable, or ``"package.module:function"`` imported on first use.
      schema: ``{field: spec}`` (see the module docstring), or None for the factory's ``schema``
        attribute or its signature.
      replace: allow replacing another factory registered under the same name.
    """
    if section not in SECTIONS:
        raise ValueError(f"unknown section {section!r}; expected one of {SECTIONS}")
    if not isinstance(kind, str) or not kind or ":" in kind or kind != kind.strip():
        raise ValueError(f"{section} kind must be a non-empty name without ':', got {kind!r}")
    if isinstance(factory, str):
        module, sep, attr = factory.partition(":")
        if not (module and sep and attr):
            msg = f"expected a callable or 'package.module:function', got {factory!r}"
            raise ValueError(f"{section} kind {kind!r}: {msg}")
    elif not callable(factory):
        raise ValueError(f"{section} kind {kind!r}: factory must be callable, got {factory!r}")
    if schema is not None:
        if not isinstance(schema, Mapping):
            raise ValueError(f"{section} kind {kind!r}: schema must be a mapping field -> spec or None, got {schema!r}")
        for name, spec in schema.items():
            _field(kind, name, spec)
    old = _KINDS[section].get(kind)
    if old is not None and not replace and not _same(old.factory, factory):
        raise ValueError(
            f"{section} kind {kind!r} is already registered ({_describe(old.factory)}); pass replace=True to replace it"
        )
    _KINDS[section][kind] = Kind(section, kind, factory, None if schema is None else dict(schema))
    return factory


def _describe(f):
    if isinstance(f, str):
        return f
    return f"{getattr(f, '__module__', '?')}:{getattr(f, '__qualname__', repr(f))}"


def register_plant(kind: str, factory: Callable | str, schema: Mapping | None = None, *, replace=False):
    """Register a plant kind: ``[plant] kind = KIND``; ``factory(**fields, **context) -> Plant``.

    Context a plant factory may declare: ``dt``, ``control_period``, ``sim``, ``integrator``,
    ``gradient``, ``gradient_width``, ``task_dir``, ``where``. Returns ``factory``.
    """
    return register("plant", kind, factory, schema, replace=replace)


def register_controller(kind: str, factory: Callable | str, schema: Mapping | None = None, *, replace=False):
    """Register a controller kind: ``[controller] kind = KIND``; ``factory(...) -> Controller``.

    Context as for plants, and ``plant`` (the built plant), ``saturation``, ``dead_time`` and
    ``bumpless``. Returns ``factory``.
    """
    return register("controller", kind, factory, schema, replace=replace)


def register_element(kind: str, factory: Callable | str, schema: Mapping | None = None, *, replace=False):
    """Register an actuator / sensor element kind, named in ``[[actuator.elements]]`` or ``[[sensor.elements]]``.

    ``factory(**fields, **context) -> Element``; its params join the chain's flat params
    (``actuator.FIELD``). Context as for plants (``dt`` is the controller period for a sensor
    element) and ``plant``. Returns ``factory``.
    """
    return register("element", kind, factory, schema, replace=replace)


def register_reference(kind: str, factory: Callable | str, schema: Mapping | None = None, *, replace=False):
    """Register a reference signal kind: ``[reference] kind = KIND``; ``factory(...) -> Signal``."""
    return register("reference", kind, factory, schema, replace=replace)


def register_disturbance(kind: str, factory: Callable | str, schema: Mapping | None = None, *, replace=False):
    """Register a disturbance signal kind: ``[disturbance] kind = KIND``; ``factory(...) -> Signal``."""
    return register("disturbance", kind, factory, schema, replace=replace)


def unregister(section: str, kind: str) -> None:
    """Remove a registered kind (no error if absent)."""
    _KINDS[section].pop(kind, None)


def kinds(section: str) -> dict[str, Kind]:
    """The registered kinds of ``section``, in registration order (a copy)."""
    return dict(_KINDS[section])


def lookup(section: str, kind: str) -> Kind | None:
    """The registered kind, an unregistered ``"module:factory"`` kind, or None."""
    if isinstance(kind, str) and ":" in kind:
        return Kind(section, kind, kind)
    return _KINDS[section].get(kind)


__all__ = [
    "CONTEXT",
    "SECTIONS",
    "ConfigError",
    "Field",
    "Kind",
    "bad_field",
    "check_number",
    "check_value",
    "context_names",
    "did_you_mean",
    "finite",
    "kinds",
    "load",
    "lookup",
    "nonnegative",
    "ordered",
    "positive",
    "register",
    "register_controller",
    "register_disturbance",
    "register_element",
    "register_plant",
    "register_reference",
    "relabel",
    "signature_defaults",
    "unregister",
]
