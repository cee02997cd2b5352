"""Named layouts of a rig's state vector and channel columns.

A tick kernel works on flat float arrays; a ``Layout`` gives each entry a name, so that code
reads ``S.z1`` instead of ``state[0]``. Its indices are plain ints: bound to module-level
names they are compile-time constants inside numba kernels.
"""

from __future__ import annotations

from collections.abc import Iterable


class Layout:
    """Names of the entries of a flat vector, in order.

    >>> S = Layout(["z", "v"]); S.z, S["v"], len(S)
    (0, 1, 2)

    Names may contain ``/`` (channel names): use ``layout["position/z1"]`` or the attribute
    with ``/`` replaced by ``_`` (``layout.position_z1``).
    """

    def __init__(self, names: Iterable[str]) -> None:
        self.names: tuple[str, ...] = tuple(names)
        self.index: dict[str, int] = {n: i for i, n in enumerate(self.names)}
        if len(self.index) != len(self.names):
            raise ValueError(f"duplicate names in layout {self.names}")
        self._attrs = {n.replace("/", "_"): i for n, i in self.index.items()}

    def __getitem__(self, name: str) -> int:
        return self.index[name]

    def __getattr__(self, name: str) -> int:
        try:
            return self.__dict__["_attrs"][name]
        except KeyError:
            raise AttributeError(name) from None

    def __len__(self) -> int:
        return len(self.names)

    def __contains__(self, name: object) -> bool:
        return name in self.index

    def indices(self, names: Iterable[str]) -> list[int]:
        """Indices of ``names``, in the order given."""
        return [self.index[n] for n in names]
