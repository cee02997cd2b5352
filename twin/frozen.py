"""Immutable, hashable mappings: what makes ``twin.commands.Settings`` a cache key."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any


class FrozenMap(Mapping):
    """An immutable, hashable mapping (name -> number or nested FrozenMap), so that ``Settings``
    can key a rig's cache of derived data (c2d matrices, filter taps, matrix inverses)."""

    __slots__ = ("_data", "_hash")

    def __init__(self, data: Mapping[str, Any] | None = None) -> None:
        self._data = dict(data or {})
        self._hash: int | None = None

    def __getitem__(self, key: str) -> Any:
        return self._data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __hash__(self) -> int:
        if self._hash is None:
            self._hash = hash(frozenset(self._data.items()))
        return self._hash

    def __eq__(self, other: object) -> bool:
        # Mapping's __eq__ copies both sides into dicts, at every level: a rig's cache lookup
        # (``Rig.prepared``) compares whole Settings, tens of thousands of times in a sweep.
        if self is other:
            return True
        if isinstance(other, FrozenMap):
            return hash(self) == hash(other) and self._data == other._data
        return Mapping.__eq__(self, other)

    def __repr__(self) -> str:
        return f"FrozenMap({self._data!r})"


def freeze(mapping: Mapping[str, Any]) -> FrozenMap:
    """``mapping`` as a FrozenMap, nested mappings frozen too."""
    if isinstance(mapping, FrozenMap):
        return mapping
    return FrozenMap({k: freeze(v) if isinstance(v, Mapping) else v for k, v in mapping.items()})
