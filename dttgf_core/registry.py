"""A small name -> factory registry shared by sub-solvers and decoders."""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

from dttgf_core.errors import UnknownNameError

T = TypeVar("T")


class Registry(Generic[T]):
    """Maps names to factories; unknown names raise an error listing the valid ones."""

    def __init__(self, field: str) -> None:
        self._field = field
        self._factories: dict[str, Callable[..., T]] = {}
        self._params: dict[str, type | None] = {}
        self._kinds: dict[str, str | None] = {}
        self._stops: dict[str, str | None] = {}

    def register(self, name: str, *, params_class: type | None = None,
                 kind: str | None = None,
                 stops: str | None = None) -> Callable[[Callable[..., T]], Callable[..., T]]:
        """Register ``factory(**params)`` under ``name``.

        ``params_class`` (the plug-in's frozen params dataclass) and ``kind`` are
        kept beside the factory so that callers can validate parameters and list
        plug-ins without instantiating them (:meth:`params_class`, :meth:`kind`).
        ``stops`` says in a sentence what ends the plug-in's search, for listings and
        ``--help`` (a time limit is a budget to use; a user must know which plug-ins
        end earlier).
        """

        def deco(factory: Callable[..., T]) -> Callable[..., T]:
            if name in self._factories:
                raise ValueError(f"{self._field} {name!r} registered twice")
            self._factories[name] = factory
            self._params[name] = params_class
            self._kinds[name] = kind
            self._stops[name] = stops
            return factory

        return deco

    def create(self, name: str, **params: object) -> T:
        """Instantiate ``name`` with keyword parameters of its params dataclass."""
        try:
            factory = self._factories[name]
        except KeyError:
            raise UnknownNameError(self._field, name, list(self._factories)) from None
        return factory(**params)

    def factory(self, name: str) -> Callable[..., T]:
        if name not in self._factories:
            raise UnknownNameError(self._field, name, list(self._factories))
        return self._factories[name]

    def params_class(self, name: str) -> type | None:
        """The params dataclass ``name`` was registered with (None: it takes none)."""
        self.factory(name)
        return self._params[name]

    def kind(self, name: str) -> str | None:
        self.factory(name)
        return self._kinds[name]

    def stops(self, name: str) -> str | None:
        self.factory(name)
        return self._stops[name]

    def names(self) -> list[str]:
        return sorted(self._factories)

    def __contains__(self, name: object) -> bool:
        return name in self._factories
