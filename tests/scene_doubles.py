"""A stand-in for viser's scene API: scenes build and apply without a browser or a server."""

from __future__ import annotations

from typing import Any


class FakeHandle:
    """Records what a scene assigns, as a viser handle would receive it."""

    def __init__(self, kind: str, name: str, kwargs: dict[str, Any]) -> None:
        object.__setattr__(self, "assigned", {})
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "kwargs", kwargs)

    def __setattr__(self, key: str, value: Any) -> None:
        self.assigned[key] = value


class FakeSceneApi:
    """Stands in for ``viser.SceneApi``: every ``add_*`` makes a FakeHandle (``nodes`` by name)."""

    def __init__(self) -> None:
        self.nodes: dict[str, FakeHandle] = {}

    def __getattr__(self, kind: str) -> Any:
        if not kind.startswith("add_"):
            raise AttributeError(kind)

        def add(name: str, *args: Any, **kwargs: Any) -> FakeHandle:
            assert name not in self.nodes, f"{name} created twice"
            self.nodes[name] = FakeHandle(kind, name, kwargs)
            return self.nodes[name]

        return add
