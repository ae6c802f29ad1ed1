"""Named registries: the extension points of fibrejax.

A drag law, a tangential contact model, a mapping kernel, an outlet boundary
condition, a fibre shape or a job is one file that defines it plus one
registration::

    from fibrejax.coupling.drag import DRAG_LAWS

    @DRAG_LAWS.register("my_law")
    class MyLaw(DragLaw):
        ...

The config's allowed values for the matching key come from the registry
(``DRAG_LAWS.names()``), so a registered entry is usable from a TOML file at
once, and an unknown name is refused with the list of registered ones where the
scene is built (fibrejax.scene.names; the config itself imports no registry).

A registration in a user's own package reaches the command line as a plugin
(:mod:`fibrejax.plugins`: an entry point of the group ``fibrejax.plugins``, or a
module a scene file lists in ``[scene] plugins``; docs/architecture.md, "Plugins").
"""
from __future__ import annotations

from typing import Any, Callable, Generic, Iterator, TypeVar

T = TypeVar("T")


class UnknownName(KeyError):
    """A name that is not registered; the message lists the registered ones."""

    def __init__(self, kind: str, name, known):
        self.kind, self.name, self.known = kind, name, tuple(known)
        super().__init__(f"unknown {kind} {name!r}; registered: {', '.join(self.known)}")

    def __str__(self) -> str:  # KeyError would quote the message
        return self.args[0]


_BY_KIND: dict[str, "Registry"] = {}
"""Every registry made so far, by its kind (the latest of a kind: a reloaded module's)."""


def registry_of(kind: str) -> "Registry":
    """The registry of ``kind`` ("fibre shape", "job"); LookupError when the module that
    makes it has not been imported (the config names registries by kind and imports none:
    their names are looked up where they are checked, fibrejax.scene.names and the job
    picker, which import them)."""
    try:
        return _BY_KIND[kind]
    except KeyError:
        raise LookupError(f"no {kind} registry is imported here: import the module that "
                          f"makes it before asking for its names") from None


class Registry(Generic[T]):
    """A mapping name -> entry, filled by :meth:`register`, read by :meth:`get`.

    Args:
      kind: what the entries are, for messages ("drag law", "outlet condition").
    """

    def __init__(self, kind: str):
        self.kind = kind
        self._entries: dict[str, T] = {}
        _BY_KIND[kind] = self

    def register(self, name: str, entry: T | None = None) -> Callable[[T], T] | T:
        """Register ``entry`` under ``name``; without ``entry``, a decorator.

        Names are unique: registering a taken name raises ValueError.
        """
        if not isinstance(name, str) or not name:
            raise ValueError(f"{self.kind} names must be non-empty strings, got {name!r}")

        def add(obj: T) -> T:
            if name in self._entries and self._entries[name] is not obj:
                raise ValueError(f"{self.kind} {name!r} is already registered")
            self._entries[name] = obj
            return obj

        return add if entry is None else add(entry)

    def get(self, name: str) -> T:
        """The entry registered as ``name``; UnknownName (a KeyError) lists the known names."""
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            raise UnknownName(self.kind, name, self._entries) from None

    def names(self) -> tuple[str, ...]:
        """Registered names, in registration order."""
        return tuple(self._entries)

    def __contains__(self, name: Any) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}: {', '.join(self._entries)})"
