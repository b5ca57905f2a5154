"""Emulated fleets cached on disk for one test session, keyed by their parameters (test helper).

The month-long acceptance fleets take minutes to simulate and run through the trip pipeline, and holding
every trip's 20 Hz frame and raw signals takes GBs. A fleet helper builds its trips once per test session
through :func:`cached_trips`: each trip's heavy parts go to pickles in a directory named after the fleet and
a hash of its parameters (``repr`` of the :class:`~pipelines.emulator.fleet.FleetConfig`), and the trip
objects keep :class:`Stored` handles that load a part only when a test touches it, so a process holds one
trip's frames at a time. The pickles are exactly the objects the builder produced: tests see the same data
as if it had been kept in memory.

The directory is ``$HAULWISE_TEST_FLEET_CACHE``: the main pytest process makes it in its base temporary
directory and removes it at the end of the session (``tests/isolation.py``); the isolated subprocesses
inherit it, so a fleet built by one of them is loaded, not rebuilt, by the next (a build holds a lock on its
folder, so two processes asking at once build it once).
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import pickle
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

CACHE_ENV = "HAULWISE_TEST_FLEET_CACHE"
T = TypeVar("T")


@dataclass(frozen=True)
class Stored(Generic[T]):
    """A pickled object on disk; :meth:`load` reads a fresh copy each time (nothing is kept in memory)."""

    path: Path

    def load(self) -> T:
        with open(self.path, "rb") as f:
            obj: T = pickle.load(f)
        return obj


def _write(obj: Any, path: Path) -> None:
    """Pickle ``obj`` to ``path`` atomically (a reader never sees half a file)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".")
    with os.fdopen(fd, "wb") as f:
        pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, path)


def cache_root() -> Path:
    """The session's fleet cache directory (``$HAULWISE_TEST_FLEET_CACHE``, else a new temporary one)."""
    root = os.environ.get(CACHE_ENV)
    if not root:
        root = tempfile.mkdtemp(prefix="haulwise-fleet-cache-")
        os.environ[CACHE_ENV] = root
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


def cached_trips(name: str, params: object, build: Callable[[Callable[[str, Any], Stored[Any]]], list[T]]) -> list[T]:
    """The trips of fleet ``name`` with ``params``: built once per session by ``build(store)``, then loaded.

    ``build`` receives ``store(part, obj) -> Stored``, which pickles one heavy part of a trip (``part`` is a
    file name unique within the fleet) and returns the handle to keep in the trip object instead of ``obj``.
    """
    key = hashlib.sha256(repr(params).encode()).hexdigest()[:16]
    folder = cache_root() / f"{name}-{key}"
    index = folder / "index.pickle"
    if index.exists():
        return Stored[list[T]](index).load()
    folder.mkdir(parents=True, exist_ok=True)

    def store(part: str, obj: Any) -> Stored[Any]:
        path = folder / f"{part}.pickle"
        _write(obj, path)
        return Stored(path)

    # the main process and an isolated subprocess running beside it may want the same fleet at once:
    # the first builds it under an exclusive lock, the other waits and loads what it built
    with open(folder / ".lock", "wb") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if index.exists():
            return Stored[list[T]](index).load()
        trips = build(store)
        _write(trips, index)
    return trips
