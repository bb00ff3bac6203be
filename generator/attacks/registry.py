"""Attack classes by name, imported only when one is looked up.

Each entry is ``"module:Class"``: a bare module name lives in this package, a dotted one anywhere (a third
party's attack). Listing the names (``sorted(ATTACKS)``, a command's ``--help``) imports no attack module;
looking one up imports its module once and checks that the class carries the name it is registered under.
Every list of attacks (command choices, evaluation plans, calibrated attacks, plot colours, conformance
cases) is derived from the registry, so adding an attack is its file plus one registry line.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, MutableMapping

from marlguard.streams.errors import UsageError

PACKAGE = "marlguard.generator.attacks"


class Registry(MutableMapping):
    """name -> attack class, in registration order; ``registry[name] = cls`` registers a class object."""

    def __init__(self, entries: dict[str, str]):
        self._paths = dict(entries)
        self._classes: dict[str, type] = {}

    def __getitem__(self, name: str) -> type:
        if name not in self._classes:
            module, _, attr = self._paths[name].partition(":")
            cls = getattr(importlib.import_module(module if "." in module else f"{PACKAGE}.{module}"), attr)
            if cls.name != name:
                raise UsageError(f"attack class {attr} is named {cls.name!r}, registered as {name!r}")
            self._classes[name] = cls
        return self._classes[name]

    def __setitem__(self, name: str, cls: type) -> None:
        if cls.name != name:
            raise UsageError(f"attack class {cls.__qualname__} is named {cls.name!r}, not {name!r}")
        self._paths[name] = f"{cls.__module__}:{cls.__qualname__}"
        self._classes[name] = cls

    def __delitem__(self, name: str) -> None:
        del self._paths[name]
        self._classes.pop(name, None)

    def __iter__(self) -> Iterator[str]:
        return iter(self._paths)

    def __len__(self) -> int:
        return len(self._paths)

    def class_names(self) -> dict[str, str]:
        """Class name -> registry name, without importing anything."""
        return {path.partition(":")[2]: name for name, path in self._paths.items()}

    def get_class(self, name: str) -> type:
        """The class of attack ``name``; a one-line error naming the known ones otherwise."""
        if name not in self._paths:
            raise UsageError(f"unknown attack {name!r}; known: {', '.join(self)}")
        return self[name]
