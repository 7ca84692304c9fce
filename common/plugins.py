"""Algorithms by name: the one registry the planner and the controller both build on.

A `Registry` maps names to entries (a search kernel, a controller factory). Its package's
modules register themselves at import; `load` imports every module of the package once (except
those named in `skip`: the entry point and the Zenoh node), so adding an algorithm is one new
file plus its tests, and nothing else changes. As Nav2's pluginlib, minus the XML.
"""

from __future__ import annotations

import importlib
import pkgutil
import threading
from typing import Generic, TypeVar

T = TypeVar("T")


class UnknownName(KeyError):
    """A name no module registered; ``str(err)`` lists those that are."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "unknown name"


class Registry(Generic[T]):
    """Entries of one kind by name, filled by the modules of `package` as they are imported."""

    def __init__(self, kind: str, package: str,
                 skip: frozenset[str] = frozenset({"__main__", "node"})) -> None:
        self.kind = kind
        """What an entry is, for messages ("planner", "controller")."""
        self.package = package
        self.skip = skip
        self._entries: dict[str, T] = {}
        self._loaded = False
        self._lock = threading.RLock()

    def add(self, name: str, entry: T) -> None:
        """Register `entry` as `name`; a second, different entry under one name is an error."""
        if not name or not name.isidentifier():
            raise ValueError(f"{self.kind} name {name!r}: expected a short identifier")
        with self._lock:
            if name in self._entries and self._entries[name] != entry:
                raise ValueError(f"{self.kind} {name!r} is registered twice")
            self._entries[name] = entry

    def remove(self, name: str) -> None:
        """Unregister `name` (tests that register a throw-away entry)."""
        with self._lock:
            self._entries.pop(name, None)

    def load(self) -> None:
        """Import every module of the package once, so each registers what it holds."""
        with self._lock:
            if self._loaded:
                return
            self._loaded = True
            package = importlib.import_module(self.package)
            for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda i: i.name):
                if info.name not in self.skip and not info.name.startswith("_"):
                    importlib.import_module(f"{self.package}.{info.name}")

    def names(self) -> tuple[str, ...]:
        self.load()
        return tuple(sorted(self._entries))

    def get(self, name: str) -> T:
        """The entry registered as `name`; `UnknownName` naming the registered ones otherwise."""
        self.load()
        try:
            return self._entries[name]
        except KeyError:
            raise UnknownName(f"unknown {self.kind} {name!r} (registered: "
                              f"{', '.join(sorted(self._entries))})") from None

    def entries(self) -> dict[str, T]:
        self.load()
        return dict(self._entries)
