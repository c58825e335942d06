"""Registries of named extensions: potential kinds (:mod:`pmform.core.kinds`), control laws
(:mod:`pmform.core.laws`) and obstacle shapes (:mod:`pmform.scenario.shapes`), and the
numeric scenario keys an extension brings.

A registry maps a name (the value of a scenario key such as ``potential.kind``) to an
entry; an unknown name is a ValueError naming the key, the value and the registered names,
never a fallback. Listeners hear of every change: the scenario schema keeps the entries'
keys in its tables and their names among the accepted values this way. This room
imports nothing of pmform.
"""

from __future__ import annotations

import importlib
import math
import pkgutil
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Generic, Protocol, TypeVar

__all__ = ["NumberKey", "Registry"]


@dataclass(frozen=True)
class NumberKey:
    """A numeric scenario key an extension brings: its default, the closed range
    ``[low, high]`` it accepts (``low`` excluded with ``open_low``), what is expected (shown
    in errors; made from the range when empty) and its meaning (``pmform keys``)."""

    default: float
    low: float
    high: float
    doc: str
    expected: str = ""
    open_low: bool = False

    def accepts(self, value: Any) -> bool:
        """Whether ``value`` is a number in the key's range."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        if math.isnan(value):
            return False
        above = self.low < value if self.open_low else self.low <= value
        return above and value <= self.high

    def expectation(self) -> str:
        """What an error message says is expected."""
        if self.expected:
            return self.expected
        bracket = "(" if self.open_low else "["
        return f"a number in {bracket}{self.low:g}, {self.high:g}]"


class Named(Protocol):
    """What a registry holds: a named entry with a one-line summary and its scenario keys
    (:class:`NumberKey`, or the scenario's own key type for a shape's tables)."""

    name: str
    summary: str
    keys: dict[str, Any]


T = TypeVar("T", bound=Named)


class Registry(Generic[T]):
    """Named entries for the scenario key ``key`` (e.g. ``"potential.kind"``).

    Examples
    --------
    >>> from dataclasses import dataclass, field
    >>> @dataclass(frozen=True)
    ... class Entry:
    ...     name: str
    ...     summary: str = ""
    ...     keys: dict = field(default_factory=dict)
    >>> shapes = Registry("demo.shape")
    >>> _ = shapes.register(Entry("round"))
    >>> shapes.names()
    ('round',)
    >>> shapes.get("square")
    Traceback (most recent call last):
    ...
    ValueError: demo.shape = 'square': expected one of 'round'
    """

    def __init__(self, key: str) -> None:
        self.key = key
        self._entries: dict[str, T] = {}
        self._listeners: list[Callable[[], None]] = []

    def register(self, entry: T, *, replace: bool = False) -> T:
        """Make ``entry`` selectable by its name; returns it.

        Raises
        ------
        ValueError
            If a different entry of that name is registered and ``replace`` is false.
        """
        if not entry.name or not isinstance(entry.name, str):
            raise ValueError(f"{self.key}: a name must be a non-empty string, "
                             f"got {entry.name!r}")
        old = self._entries.get(entry.name)
        if old is not None and old is not entry and not replace:
            raise ValueError(f"{self.key} {entry.name!r} is registered already")
        self._entries[entry.name] = entry
        self._changed()
        return entry

    def unregister(self, name: str) -> None:
        """Forget ``name`` (tests use it to leave the registry as they found it)."""
        if self._entries.pop(name, None) is not None:
            self._changed()

    def on_change(self, listener: Callable[[], None]) -> None:
        """Call ``listener()`` now and after every registration or removal."""
        self._listeners.append(listener)
        listener()

    def _changed(self) -> None:
        for listener in self._listeners:
            listener()

    def names(self) -> tuple[str, ...]:
        """The registered names, in registration order."""
        return tuple(self._entries)

    def get(self, name: str) -> T:
        """The entry called ``name``.

        Raises
        ------
        ValueError
            ``<key> = 'x': expected one of 'a', 'b'`` for an unknown name.
        """
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            raise ValueError(f"{self.key} = {name!r}: expected {self.expectation()}") from None

    def expectation(self) -> str:
        """``one of 'a', 'b'``: what the scenario key accepts."""
        return "one of " + ", ".join(repr(k) for k in self._entries)

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self._entries

    def __iter__(self) -> Iterator[T]:
        return iter(tuple(self._entries.values()))

    def register_package(self, package: str, path: Iterable[str], attribute: str,
                         entry_type: type, first: tuple[str, ...]) -> None:
        """Register the ``attribute`` of every module of ``package`` (found on ``path``)
        that is an ``entry_type``: the modules named in ``first`` in that order, the others
        by name. A package's ``__init__`` calls it last, with its ``__name__`` and
        ``__path__``."""
        others = sorted(m.name for m in pkgutil.iter_modules(path) if m.name not in first)
        for module in (*first, *others):
            found = getattr(importlib.import_module(f"{package}.{module}"), attribute, None)
            if isinstance(found, entry_type):
                self.register(found)
