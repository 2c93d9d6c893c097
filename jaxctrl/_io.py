"""Small I/O helpers every layer may use: optional imports with a one-line fix, atomic file
writes, and a clean stop on SIGINT / SIGTERM between chunks of a long run."""

from __future__ import annotations

import importlib
import os
import signal
import tempfile
import threading
from pathlib import Path

# Module -> the pip requirement that brings it (all are dependencies of jaxctrl itself; a
# missing one means a partial or broken install).
PACKAGES = {
    "xarray": "xarray>=2024.1",
    "zarr": "zarr>=2.18",
    "mujoco": "mujoco>=3.2",
    "mujoco.mjx": "mujoco-mjx>=3.2",
    "matplotlib": "matplotlib>=3.8",
    "tqdm": "tqdm>=4.66",
    "optax": "optax>=0.2",
    "scipy": "scipy>=1.11",
}


class MissingDependency(ImportError):
    """A package jaxctrl needs is not installed; the message is one line with the pip command."""


def missing_message(module: str, purpose: str | None = None) -> str | None:
    """The one-line message for a missing ``module`` (``None`` if it is not one of :data:`PACKAGES`)."""
    top = module if module in PACKAGES else module.split(".")[0]
    req = PACKAGES.get(top)
    if req is None:
        return None
    what = f"{purpose} needs" if purpose else "jaxctrl needs"
    return f"{what} {top}, which is not installed: pip install '{req}' (or reinstall: pip install jaxctrl)"


def require(module: str, purpose: str | None = None):
    """``importlib.import_module(module)``; if it (not something it imports) is missing, raise
    :class:`MissingDependency` with the pip command that adds it."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        name = exc.name or ""
        if not (module == name or module.startswith(name + ".")):
            raise  # the module is there but one of its own imports is not
        msg = missing_message(name if name in PACKAGES else module, purpose)
        if msg is None:
            raise
        raise MissingDependency(msg, name=name) from None


def write_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same directory and
    ``os.replace``: a reader (or a crash) sees the old file or the new one, never half of one."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


class Interrupted(KeyboardInterrupt):
    """A long run stopped cleanly on SIGINT / SIGTERM after its current chunk; what it wrote
    is complete and a rerun resumes. ``exit_code`` is ``128 + signal number`` (130, 143)."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = signum
        self.exit_code = 128 + int(signum)

    def __str__(self):
        return self.args[0]


class StopRequest:
    """Catches SIGINT and SIGTERM while a resumable loop runs (main thread only; elsewhere a
    no-op). ``signum`` is the first signal received, ``None`` before; after it the default
    handlers are back, so a second Ctrl-C stops at once (losing at most the chunk in flight)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, enabled: bool = True):
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.signum = None
        self._old = {}

    def _handler(self, signum, frame):
        self.signum = signum
        self._restore()

    def _restore(self):
        for s, h in self._old.items():
            try:
                signal.signal(s, h)
            except (ValueError, TypeError):
                pass
        self._old = {}

    def __enter__(self):
        if self.enabled:
            for s in self.SIGNALS:
                try:
                    self._old[s] = signal.signal(s, self._handler)
                except (ValueError, OSError):
                    pass
        return self

    def __exit__(self, *exc):
        self._restore()
        return False

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum is not None else ""
